//! Operands scaled by powers of two lane by lane, the twins of `scalar::loaded::load_scaled`
//! (each operand's exponent, factor, whether it is finite and the scaling exact), and the
//! range of a block's entries against the safe range the particle kernel takes unscaled.

use crate::scalar::real::Real;
use crate::simd::lanes::*;

/// The range of the entries folded in, lane by lane, to tell whether every one is zero or
/// of a magnitude in `[lo, hi]` (no NaN; `driver::paths::safe_range` over a block's operands).
///
/// With AVX-512 and a full vector of lanes it folds the magnitudes' bit patterns with
/// integer maxima and minima, no compares (the patterns of nonnegative floats are ordered
/// as their values, a NaN's is above infinity's, and a zero's, less one, wraps to the
/// largest): three instructions per entry, none on the compare port that the float
/// version's four compares queued on. Then `hi` and `lo` hold the largest magnitude's
/// pattern and the smallest nonzero one's less one. Elsewhere they hold the values (NaN
/// passed over, zeros taken as 1) and `nan` the lanes that had one.
///
/// Entries that must be positive (masses) are folded by [`Range::add_positive`]: a lane
/// with one that is not positive and in range is out of range, so that a block hands it
/// back and the per-impact path, which checks the masses itself, says what is wrong.
#[derive(Clone, Copy)]
pub(crate) struct Range<T, const L: usize> {
    hi: [T; L],
    lo: [T; L],
    /// The smallest pattern of the positive entries (−1's: none folded yet).
    lo_pos: [T; L],
    nan: Mask<L>,
    /// Elsewhere: the lanes with an entry folded by `add_positive` that is not positive.
    bad: Mask<L>,
}

/// `Range`'s two folds of bit patterns, `(max(hi, |x|), min(lo, |x| − 1))` (all unsigned),
/// on one vector of 64- or 32-bit entries.
#[cfg(target_arch = "x86_64")]
macro_rules! range_bits {
    (64, $hi:expr, $lo:expr, $x:expr) => {
        range_bits!(
            $hi,
            $lo,
            $x,
            _mm512_set1_epi64,
            _mm512_sub_epi64,
            _mm512_max_epu64,
            _mm512_min_epu64,
            i64::MAX
        )
    };
    (32, $hi:expr, $lo:expr, $x:expr) => {
        range_bits!(
            $hi,
            $lo,
            $x,
            _mm512_set1_epi32,
            _mm512_sub_epi32,
            _mm512_max_epu32,
            _mm512_min_epu32,
            i32::MAX
        )
    };
    ($hi:expr, $lo:expr, $x:expr, $set1:ident, $sub:ident, $max:ident, $min:ident, $mask:expr) => {{
        use std::arch::x86_64::*;
        let (hi, lo) = ($hi, $lo);
        let (mut h, mut w) = (
            _mm512_loadu_si512(hi.as_ptr().cast()),
            _mm512_loadu_si512(lo.as_ptr().cast()),
        );
        let (mask, one) = ($set1($mask), $set1(1));
        for x in $x {
            let a = _mm512_and_si512(_mm512_loadu_si512(x.as_ptr().cast()), mask);
            h = $max(h, a);
            w = $min(w, $sub(a, one));
        }
        _mm512_storeu_si512(hi.as_mut_ptr().cast(), h);
        _mm512_storeu_si512(lo.as_mut_ptr().cast(), w);
    }};
}

impl<T: Real, const L: usize> Range<T, L> {
    /// Bit patterns (see the type) in this build and lane count.
    #[inline(always)]
    fn bits() -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            use std::any::TypeId;
            (TypeId::of::<T>() == TypeId::of::<f64>() && L == 8)
                || (TypeId::of::<T>() == TypeId::of::<f32>() && L == 16)
        }
        #[cfg(not(target_arch = "x86_64"))]
        false
    }

    /// Nothing folded in yet: in range.
    #[inline(always)]
    pub fn new() -> Self {
        let mut r = Self {
            hi: [T::ZERO; L],
            lo: [T::ONE; L],
            lo_pos: [T::ONE; L],
            nan: Mask(0),
            bad: Mask(0),
        };
        if Self::bits() {
            // `lo` is the pattern of 1 less one: the pattern of 1's predecessor; `lo_pos`
            // that of −1, with its sign bit above every positive entry's.
            r.lo = [T::ONE - T::EPSILON / (T::ONE + T::ONE); L];
            r.lo_pos = [-T::ONE; L];
        }
        r
    }

    /// Fold in entries `x` that must be positive: a lane with one that is not positive (a
    /// zero, negative, NaN) or not in the range is not [`Range::within`] it.
    ///
    /// With bit patterns, two instructions per entry: the patterns as they are (a negative
    /// one's, with its sign bit, is above every magnitude's), into `hi` and into `lo_pos`.
    #[inline(always)]
    #[allow(unused_unsafe)]
    pub fn add_positive(&mut self, x: &[[T; L]]) {
        #[cfg(target_arch = "x86_64")]
        {
            use std::any::TypeId;
            use std::arch::x86_64::*;
            macro_rules! fold {
                ($max:ident, $min:ident) => {{
                    // SAFETY: `T` and `L` fill one vector of the fold's width (`bits`).
                    unsafe {
                        let (hi, lo) = (&mut self.hi, &mut self.lo_pos);
                        let mut h = _mm512_loadu_si512(hi.as_ptr().cast());
                        let mut w = _mm512_loadu_si512(lo.as_ptr().cast());
                        for xi in x {
                            let a = _mm512_loadu_si512(xi.as_ptr().cast());
                            h = $max(h, a);
                            w = $min(w, a);
                        }
                        _mm512_storeu_si512(hi.as_mut_ptr().cast(), h);
                        _mm512_storeu_si512(lo.as_mut_ptr().cast(), w);
                    }
                    return;
                }};
            }
            if TypeId::of::<T>() == TypeId::of::<f64>() && L == 8 {
                fold!(_mm512_max_epu64, _mm512_min_epu64);
            }
            if TypeId::of::<T>() == TypeId::of::<f32>() && L == 16 {
                fold!(_mm512_max_epu32, _mm512_min_epu32);
            }
        }
        for xi in x {
            self.add(std::slice::from_ref(xi));
            self.bad = self.bad | !gt(*xi, [T::ZERO; L]);
        }
    }

    /// Fold in the entries `x`.
    #[inline(always)]
    #[allow(unused_unsafe)]
    pub fn add(&mut self, x: &[[T; L]]) {
        #[cfg(target_arch = "x86_64")]
        {
            use std::any::TypeId;
            if TypeId::of::<T>() == TypeId::of::<f64>() && L == 8 {
                // SAFETY: `T` is `f64` and `L` is 8: each array is one vector of 8 × 64 bits.
                unsafe { range_bits!(64, &mut self.hi, &mut self.lo, x) };
                return;
            }
            if TypeId::of::<T>() == TypeId::of::<f32>() && L == 16 {
                // SAFETY: as above, 16 × 32 bits.
                unsafe { range_bits!(32, &mut self.hi, &mut self.lo, x) };
                return;
            }
        }
        for xi in x {
            self.nan = self.nan | !eq(*xi, *xi);
            self.hi = max_of(self.hi, *xi);
            self.lo = min_nonzero(self.lo, *xi);
        }
    }

    /// The lanes whose entries are all zero or of magnitude in `[bottom, top]` (positive
    /// normal numbers), none NaN.
    #[inline(always)]
    #[allow(unused_unsafe)]
    pub fn within(&self, bottom: T, top: T) -> Mask<L> {
        #[cfg(target_arch = "x86_64")]
        {
            use std::any::TypeId;
            use std::arch::x86_64::*;
            let (hi, lo) = (self.hi.as_ptr().cast(), self.lo.as_ptr().cast());
            let lo_pos = self.lo_pos.as_ptr().cast();
            // `hi ≤ top`, `lo ≥ bottom − 1`, `lo_pos ≥ bottom` on the patterns (all
            // unsigned).
            macro_rules! test {
                ($i:ty, $set1:ident, $le:ident, $ge:ident) => {{
                    let (b, t) = ([bottom; 1], [top; 1]);
                    // SAFETY: `T` has the width of `$i` and `L` fills one vector: each array
                    // is one vector; `b` and `t` are one `T` each.
                    let k = unsafe {
                        let b: $i = std::ptr::read(b.as_ptr().cast());
                        let t: $i = std::ptr::read(t.as_ptr().cast());
                        $le(_mm512_loadu_si512(hi), $set1(t))
                            & $ge(_mm512_loadu_si512(lo), $set1(b - 1))
                            & $ge(_mm512_loadu_si512(lo_pos), $set1(b))
                    };
                    return Mask(k as u64);
                }};
            }
            if TypeId::of::<T>() == TypeId::of::<f64>() && L == 8 {
                test!(
                    i64,
                    _mm512_set1_epi64,
                    _mm512_cmple_epu64_mask,
                    _mm512_cmpge_epu64_mask
                );
            }
            if TypeId::of::<T>() == TypeId::of::<f32>() && L == 16 {
                test!(
                    i32,
                    _mm512_set1_epi32,
                    _mm512_cmple_epu32_mask,
                    _mm512_cmpge_epu32_mask
                );
            }
        }
        !self.nan & !self.bad & !gt(self.hi, [top; L]) & ge(self.lo, [bottom; L])
    }
}

/// One operand's scaling in the lanes (`loaded::load_scaled`): its exponent `e` and factor
/// `2^e`, its largest magnitude, whether all its entries were finite, and whether the
/// scaling is one exact multiply.
pub(crate) struct Scaled<T, const L: usize> {
    pub e: [i32; L],
    pub f: [T; L],
    pub mx: [T; L],
    pub finite: [bool; L],
    pub exact: [bool; L],
}

/// `x ← 2^e x` per lane with `e` bringing the largest magnitude into [1, 2)
/// (`loaded::load_scaled`); a lane needing more than one multiply is not `exact`.
#[inline(always)]
pub(crate) fn scale_in<T: Real, const L: usize>(x: &mut [[T; L]]) -> Scaled<T, L> {
    let s = scan(x);
    for xi in x.iter_mut() {
        *xi = mul(*xi, s.f);
    }
    s
}

/// [`scale_in`] from `x` into `dst`, `x` left as it is (no copy of `x` to scale in place).
#[inline(always)]
pub(crate) fn scale_into<T: Real, const L: usize>(
    x: &[[T; L]],
    dst: &mut [[T; L]],
) -> Scaled<T, L> {
    let s = scan(x);
    for (d, xi) in dst[..x.len()].iter_mut().zip(x) {
        *d = mul(*xi, s.f);
    }
    s
}

/// `max |xᵢ|` per lane (NaN passed over), as `linalg::max_abs`: four chains (the maximum
/// is exact whatever the order).
#[inline(always)]
pub(crate) fn max_abs<T: Real, const L: usize>(x: &[[T; L]]) -> [T; L] {
    let z = [T::ZERO; L];
    let (mut m0, mut m1, mut m2, mut m3) = (z, z, z, z);
    let mut c = x.chunks_exact(4);
    for q in &mut c {
        m0 = max_of(m0, q[0]);
        m1 = max_of(m1, q[1]);
        m2 = max_of(m2, q[2]);
        m3 = max_of(m3, q[3]);
    }
    for q in c.remainder() {
        m0 = max_of(m0, *q);
    }
    max_of(max_of(m0, m1), max_of(m2, m3))
}

/// The scaling of [`scale_in`], not applied.
#[inline(always)]
pub(crate) fn scan<T: Real, const L: usize>(x: &[[T; L]]) -> Scaled<T, L> {
    let mx = max_abs(x);
    // `Σ (x − x)` is 0 or NaN (an entry not finite) whatever the order: two chains.
    let z = [T::ZERO; L];
    let (mut p0, mut p1) = (z, z);
    let mut c = x.chunks_exact(2);
    for q in &mut c {
        p0 = add(p0, sub(q[0], q[0]));
        p1 = add(p1, sub(q[1], q[1]));
    }
    for q in c.remainder() {
        p0 = add(p0, sub(*q, *q));
    }
    let probe = add(p0, p1);
    let finite: [bool; L] = lanes!(l => probe[l] == T::ZERO);
    let (e, f, exact) = exponents(mx);
    // Scaled down, an entry below the normal numbers would lose digits: such a lane is not
    // `exact` (the per-impact path decides it, exactly).
    let inf = [T::from_f64(f64::INFINITY); L];
    let (mut n0, mut n1) = (inf, inf);
    let mut c = x.chunks_exact(2);
    for q in &mut c {
        n0 = min_nonzero(n0, q[0]);
        n1 = min_nonzero(n1, q[1]);
    }
    for q in c.remainder() {
        n0 = min_nonzero(n0, *q);
    }
    let mn = min_nonzero(n0, n1);
    let keeps: [bool; L] = lanes!(l => (e[l] >= 0) | (mn[l].exponent() + e[l] >= T::MIN_EXP));
    let exact = lanes!(l => exact.get(l) & keeps[l]);
    Scaled {
        e,
        f,
        mx,
        finite,
        exact,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::isa::at;

    /// `Range::within` against the scalar test (`driver::safe_range`'s) on entries at and
    /// next to the ends of the range, zeros, subnormals, infinities and NaN, several folds;
    /// folded by `add_positive`, also that they are positive.
    macro_rules! check_range {
        ($t:ty, $l:literal) => {{
            let e = <$t as Real>::SAFE_EXP;
            let (bottom, top) = ((2.0 as $t).powi(-e), (2.0 as $t).powi(e));
            let next = |x: $t, d: i32| <$t>::from_bits((x.to_bits() as i64 + d as i64) as _);
            let mut x: Vec<$t> = vec![0.0, -0.0, 1.0, -3.5, bottom, top, -bottom, -top];
            x.extend([
                next(bottom, -1),
                next(top, 1),
                -next(top, -1),
                next(bottom, 1),
            ]);
            x.extend([<$t>::INFINITY, -<$t>::INFINITY, <$t>::NAN, -<$t>::NAN]);
            x.extend([<$t>::MAX, <$t>::MIN_POSITIVE, <$t>::from_bits(1), 1e-3, 7e5]);
            let ok = |a: $t| (a.abs() >= bottom && a.abs() <= top) || a == 0.0;
            for i in 0..400usize {
                let rows: Vec<[$t; $l]> = (0..(i % 4))
                    .map(|t| {
                        std::array::from_fn(|l| {
                            let j = (i * 31 + t * 17 + l * 7 + (i * l) / 5) % (x.len() * 3);
                            if j < x.len() {
                                x[j]
                            } else {
                                0.25 + j as $t
                            }
                        })
                    })
                    .collect();
                // The first half folded as any entries, the rest (every other time) as
                // entries that must be positive.
                let half = rows.len() / 2;
                let positive = i % 2 == 1;
                let mut r = Range::<$t, $l>::new();
                r.add(&rows[..half]);
                if positive {
                    r.add_positive(&rows[half..]);
                } else {
                    r.add(&rows[half..]);
                }
                let got = r.within(bottom, top);
                for l in 0..$l {
                    let want = rows.iter().enumerate().all(|(t, row)| {
                        let x = row[l];
                        ok(x) && !(positive && t >= half && !(x > 0.0))
                    });
                    assert_eq!(
                        got.get(l),
                        want,
                        "{:?}, positive from {half}: {positive}",
                        rows.iter().map(|r| r[l]).collect::<Vec<_>>()
                    );
                }
            }
        }};
    }

    #[test]
    fn range_is_the_scalar_safe_range() {
        at::<f64, 8>(|| check_range!(f64, 8));
        at::<f64, 16>(|| check_range!(f64, 16));
        at::<f32, 16>(|| check_range!(f32, 16));
        at::<f64, 4>(|| check_range!(f64, 4));
    }
}
