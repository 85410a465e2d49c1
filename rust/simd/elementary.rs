//! `ln`, `exp` and the cosine and sine of `2πu` in lanes, for drawing random variates: fdlibm's
//! reductions and polynomials (Sun Microsystems, 1993), written with plain multiplies and adds
//! (no fused multiply-add) and integer work done in floats, so that every level, and the
//! portable one without FMA hardware, gives the same bits. Each is within about an ulp of the
//! correctly rounded value over the arguments the samplers pass.

// fdlibm's constants as it publishes them (each rounds to the double it names).
#![allow(clippy::excessive_precision)]

use super::pack::{Bits, Pack};

/// `1.5 · 2⁵²`: `x + ROUND − ROUND` is `x` rounded to an integer (|x| < 2⁵¹), and the low bits
/// of `x + ROUND` are that integer plus 2⁵¹.
const ROUND: f64 = 6_755_399_441_055_744.0;
const MANTISSA: u64 = (1 << 52) - 1;
const LN2_HI: f64 = 6.931_471_803_691_238_164_90e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;

/// `x` rounded to the nearest integer (ties to even), for |x| < 2⁵¹.
#[inline(always)]
fn round<const L: usize>(x: Pack<L>) -> Pack<L> {
    let r = Pack::splat(ROUND);
    (x + r) - r
}

/// `2^k` for integers `k` (as floats) in −1022 ..= 1023.
#[inline(always)]
fn pow2<const L: usize>(k: Pack<L>) -> Pack<L> {
    // k + 1023 + 2⁵² holds the biased exponent in its low bits.
    let biased = (k + Pack::splat(1023.0 + 4_503_599_627_370_496.0)).to_bits();
    ((biased & Bits::splat(MANTISSA)) << 52).to_float()
}

/// The natural logarithm of positive normal `x` (fdlibm's `e_log.c`).
#[inline(always)]
pub fn ln<const L: usize>(x: Pack<L>) -> Pack<L> {
    const LG: [f64; 7] = [
        6.666_666_666_666_735_130e-1,
        3.999_999_999_940_941_908e-1,
        2.857_142_874_366_239_149e-1,
        2.222_219_843_214_978_396e-1,
        1.818_357_216_161_805_012e-1,
        1.531_383_769_920_937_332e-1,
        1.479_819_860_511_658_591e-1,
    ];
    let s = Pack::splat;
    let b = x.to_bits();
    // x = 2^e · m, m in [1, 2); m above √2 halved, e raised.
    let m = ((b & Bits::splat(MANTISSA)) | Bits::splat(0x3ff0 << 48)).to_float();
    let biased = ((b >> 52) | Bits::splat(0x4330 << 48)).to_float() - s(4_503_599_627_370_496.0);
    let high = m.gt(s(std::f64::consts::SQRT_2));
    let m = high.select(m * s(0.5), m);
    let k = biased - s(1023.0) + high.select(s(1.0), s(0.0));
    let f = m - s(1.0);
    let hfsq = s(0.5) * f * f;
    let t = f / (s(2.0) + f);
    let z = t * t;
    let w = z * z;
    let t1 = w * (s(LG[1]) + w * (s(LG[3]) + w * s(LG[5])));
    let t2 = z * (s(LG[0]) + w * (s(LG[2]) + w * (s(LG[4]) + w * s(LG[6]))));
    let r = t2 + t1;
    k * s(LN2_HI) - ((hfsq - (t * (hfsq + r) + k * s(LN2_LO))) - f)
}

/// `e^x` (fdlibm's `e_exp.c`): 0 below about −745, infinity above about 709.8.
#[inline(always)]
pub fn exp<const L: usize>(x: Pack<L>) -> Pack<L> {
    const P: [f64; 5] = [
        1.666_666_666_666_660_190_37e-1,
        -2.777_777_777_701_559_338_42e-3,
        6.613_756_321_437_934_361_17e-5,
        -1.653_390_220_546_525_153_90e-6,
        4.138_136_797_057_238_460_39e-8,
    ];
    let s = Pack::splat;
    let x = x.max(s(-746.0)).min(s(710.0));
    let k = round(x * s(std::f64::consts::LOG2_E));
    let hi = x - k * s(LN2_HI);
    let lo = k * s(LN2_LO);
    let r = hi - lo;
    let t = r * r;
    let c = r - t * (s(P[0]) + t * (s(P[1]) + t * (s(P[2]) + t * (s(P[3]) + t * s(P[4])))));
    let y = s(1.0) - ((lo - (r * c) / (s(2.0) - c)) - hi);
    // 2^k in two factors, each a normal number however small or large the result.
    let k1 = round(k * s(0.5));
    y * pow2(k1) * pow2(k - k1)
}

/// `(cos 2πu, sin 2πu)` for `u` in `[0, 1)`: the quarter turn `round(4u)` exactly, the rest
/// an angle within ±π/4 (fdlibm's `k_cos.c` and `k_sin.c`).
#[inline(always)]
pub fn cos_sin_2pi<const L: usize>(u: Pack<L>) -> (Pack<L>, Pack<L>) {
    const S: [f64; 6] = [
        -1.666_666_666_666_663_243_48e-1,
        8.333_333_333_322_489_461_24e-3,
        -1.984_126_982_985_794_931_34e-4,
        2.755_731_370_707_006_767_89e-6,
        -2.505_076_025_340_686_341_95e-8,
        1.589_690_995_211_550_102_21e-10,
    ];
    const C: [f64; 6] = [
        4.166_666_666_666_660_190_37e-2,
        -1.388_888_888_887_410_957_49e-3,
        2.480_158_728_947_672_941_78e-5,
        -2.755_731_435_139_066_330_35e-7,
        2.087_572_321_298_174_827_90e-9,
        -1.135_964_755_778_819_482_65e-11,
    ];
    let s = Pack::splat;
    let x = s(4.0) * u;
    let t = x + s(ROUND);
    let q = t.to_bits();
    let a = (x - (t - s(ROUND))) * s(std::f64::consts::FRAC_PI_2);
    let z = a * a;
    let r = s(S[1]) + z * (s(S[2]) + z * (s(S[3]) + z * (s(S[4]) + z * s(S[5]))));
    let sin = a + z * a * (s(S[0]) + z * r);
    let r =
        z * (s(C[0]) + z * (s(C[1]) + z * (s(C[2]) + z * (s(C[3]) + z * (s(C[4]) + z * s(C[5]))))));
    let hz = s(0.5) * z;
    let w = s(1.0) - hz;
    let cos = w + (((s(1.0) - w) - hz) + z * r);
    // Quarter turns q: (cos, sin) of qπ/2 + a.
    let odd = (q & Bits::splat(1)).nonzero();
    let (c, sn) = (odd.select(sin, cos), odd.select(cos, sin));
    let cos_sign = (q.wrapping_add(Bits::splat(1)) & Bits::splat(2)) << 62;
    let sin_sign = (q & Bits::splat(2)) << 62;
    (
        (c.to_bits() ^ cos_sign).to_float(),
        (sn.to_bits() ^ sin_sign).to_float(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::isa::at;

    /// Distance in ulps of `got` from `want`.
    fn ulps(got: f64, want: f64) -> f64 {
        ((got - want) / (want.abs().max(f64::MIN_POSITIVE) * f64::EPSILON)).abs()
    }

    fn points() -> Vec<f64> {
        let mut x: Vec<f64> = (0..20_000).map(|i| (i as f64 + 0.5) / 20_000.0).collect();
        x.extend([
            1.0,
            0.5,
            0.25,
            0.75,
            f64::EPSILON / 2.0,
            1.0 - f64::EPSILON / 2.0,
        ]);
        x.extend((0..4096).map(|i| (i as f64) * 2f64.powi(-12)));
        x
    }

    /// `f` over `x`, `L` points at a time; inlined, with `f`, into the caller's level.
    #[inline(always)]
    fn each<const L: usize>(x: &[f64], f: impl Fn(Pack<L>) -> Pack<L>) -> Vec<f64> {
        x.chunks(L)
            .flat_map(|c| {
                let mut p = Pack::splat(0.5);
                p.0[..c.len()].copy_from_slice(c);
                f(p).0[..c.len()].to_vec()
            })
            .collect()
    }

    #[inline(always)]
    fn cos<const L: usize>(u: Pack<L>) -> Pack<L> {
        cos_sin_2pi(u).0
    }

    #[inline(always)]
    fn sin<const L: usize>(u: Pack<L>) -> Pack<L> {
        cos_sin_2pi(u).1
    }

    /// The bits of `ln`, `exp`, and the cosine and sine of `2πx`, at `L` lanes.
    #[inline(always)]
    fn all_at<const L: usize>(x: &[f64]) -> Vec<u64> {
        [
            each::<L>(x, ln),
            each::<L>(x, exp),
            each::<L>(x, cos),
            each::<L>(x, sin),
        ]
        .concat()
        .into_iter()
        .map(f64::to_bits)
        .collect()
    }

    #[test]
    fn within_an_ulp_or_two_of_the_library() {
        let x = points();
        let l = each::<2>(&x, ln);
        for (&xi, &g) in x.iter().zip(&l) {
            if xi > 0.0 && xi != 1.0 {
                assert!(ulps(g, xi.ln()) <= 1.0, "ln {xi}: {g} vs {}", xi.ln());
            }
        }
        assert_eq!(each::<2>(&[1.0], ln)[0], 0.0);
        let y: Vec<f64> = x.iter().map(|&t| 1400.0 * t - 720.0).collect();
        let e = each::<2>(&y, exp);
        for (&yi, &g) in y.iter().zip(&e) {
            let want = yi.exp();
            if want > 1e-300 && want.is_finite() {
                assert!(ulps(g, want) <= 1.0, "exp {yi}: {g} vs {want}");
            }
        }
        assert_eq!(
            each::<2>(&[-800.0, 800.0, 0.0], exp),
            [0.0, f64::INFINITY, 1.0]
        );
        for &u in &x {
            if u >= 1.0 {
                continue;
            }
            let (c, sn) = cos_sin_2pi(Pack::<2>::splat(u));
            // The library's cosine and sine of the same reduced angle, turned by q quarters.
            let q = (4.0 * u).round_ties_even();
            let a = (4.0 * u - q) * std::f64::consts::FRAC_PI_2;
            let (ca, sa) = (a.cos(), a.sin());
            let (wc, ws) = match q as i64 % 4 {
                0 => (ca, sa),
                1 => (-sa, ca),
                2 => (-ca, -sa),
                _ => (sa, -ca),
            };
            assert!((c[0] - wc).abs() <= 2.3e-16, "cos 2π{u}: {} vs {wc}", c[0]);
            assert!(
                (sn[0] - ws).abs() <= 2.3e-16,
                "sin 2π{u}: {} vs {ws}",
                sn[0]
            );
            let t = std::f64::consts::TAU * u;
            assert!((c[0] - t.cos()).abs() <= 1e-15 && (sn[0] - t.sin()).abs() <= 1e-15);
        }
        let (c, sn) = cos_sin_2pi(Pack([0.0, 0.25]));
        assert_eq!((c.0, sn.0), ([1.0, 0.0], [0.0, 1.0]));
    }

    #[test]
    fn every_level_gives_the_bits_of_two_lanes() {
        let x = points();
        let two = all_at::<2>(&x);
        at::<f64, 4>(
            #[inline(always)]
            || assert_eq!(all_at::<4>(&x), two),
        );
        at::<f64, 8>(
            #[inline(always)]
            || assert_eq!(all_at::<8>(&x), two),
        );
    }
}
