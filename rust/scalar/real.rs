//! The scalar types the kernels are generic over: `f32`, `f64` and the double-double
//! (`dd.rs`, built on this trait) of the precision mode.
//!
//! Beside ordinary arithmetic the kernels need error-free transformations (for the
//! compensated dot product that keeps grazing impacts accurate) and exact power-of-two
//! scaling (so that no input magnitude overflows an intermediate).

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

pub trait Real:
    'static
    + Copy
    + Default
    + Send
    + Sync
    + Debug
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
    + 'static
{
    const ZERO: Self;
    const ONE: Self;
    /// Unit roundoff times two (the gap from 1 to the next number).
    const EPSILON: Self;
    /// A little under the largest binary exponent (1000 for f64, 120 for f32): safe ranges
    /// are fractions of it (`2^±MAX_EXP/2` for sums of squares, `/5` for inputs used unscaled).
    const MAX_EXP: i32;
    /// Inputs whose entries are zero or of magnitude in `[2^-SAFE_EXP, 2^SAFE_EXP]` may be
    /// used unscaled: no product of a few of them over- or underflows.
    const SAFE_EXP: i32 = Self::MAX_EXP / 5;
    /// The exponent of the smallest positive normal number: an entry scaled below
    /// `2^MIN_EXP` loses digits.
    const MIN_EXP: i32;

    fn from_f64(x: f64) -> Self;
    fn to_f64(self) -> f64;
    fn sqrt(self) -> Self;
    fn abs(self) -> Self;
    fn is_finite(self) -> bool;
    /// `a*b` exactly as `p + err` (Dekker/FMA TwoProduct).
    fn two_prod(a: Self, b: Self) -> (Self, Self);
    /// `a+b` exactly as `s + err` (Knuth TwoSum).
    #[inline(always)]
    fn two_sum(a: Self, b: Self) -> (Self, Self) {
        let s = a + b;
        let bb = s - a;
        (s, (a - (s - bb)) + (b - bb))
    }
    /// The binary exponent `e` with `2^e <= |x| < 2^(e+1)` for finite nonzero `x`; 0 for 0.
    fn exponent(self) -> i32;
    /// `self * 2^e`, exact unless the result over- or underflows.
    fn ldexp(self, e: i32) -> Self;
    /// `2^e` for `|e| ≤ MAX_EXP` (`1.ldexp(e)`, without its branches).
    #[inline(always)]
    fn pow2(e: i32) -> Self {
        Self::ONE.ldexp(e)
    }

    #[inline(always)]
    fn max(self, other: Self) -> Self {
        if other > self {
            other
        } else {
            self
        }
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        if other < self {
            other
        } else {
            self
        }
    }
}

macro_rules! impl_real {
    ($t:ty, $bits:ty, $mant:expr, $bias:expr, $expmask:expr, $maxexp:expr, $minexp:expr) => {
        impl Real for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            const EPSILON: Self = <$t>::EPSILON;
            const MAX_EXP: i32 = $maxexp;
            const MIN_EXP: i32 = $minexp;

            #[inline(always)]
            fn from_f64(x: f64) -> Self {
                x as $t
            }
            #[inline(always)]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline(always)]
            fn abs(self) -> Self {
                <$t>::abs(self)
            }
            #[inline(always)]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
            #[inline(always)]
            fn two_prod(a: Self, b: Self) -> (Self, Self) {
                // The fused multiply-add's error, exact wherever it is representable: one
                // instruction where the code is compiled with FMA (the AVX2 and AVX-512
                // kernels), else the C library's `fma` (correctly rounded, with the CPU's
                // FMA where it has one). Dekker's splitting, FMA-free, overflows near the
                // ends of the range: the same bits at every level need the one definition.
                let p = a * b;
                (p, a.mul_add(b, -p))
            }
            #[inline(always)]
            fn max(self, other: Self) -> Self {
                <$t>::max(self, other)
            }
            #[inline(always)]
            fn min(self, other: Self) -> Self {
                <$t>::min(self, other)
            }
            #[inline(always)]
            fn exponent(self) -> i32 {
                let field = |x: $t| ((x.abs().to_bits() >> $mant) & $expmask) as i32;
                let e = field(self);
                // A subnormal's, from its normalised copy (computed always, selected: no
                // branches, so that lane-by-lane callers vectorise).
                let sub = field(self * ((1u64 << 60) as $t)) - 60;
                let zero = self == 0.0;
                if e != 0 {
                    e - $bias
                } else if zero {
                    0
                } else {
                    sub - $bias
                }
            }
            #[inline(always)]
            fn pow2(e: i32) -> Self {
                pow2::<$t>(e)
            }
            #[inline(always)]
            fn ldexp(self, e: i32) -> Self {
                // Split so that each factor is a normal power of two.
                let mut x = self;
                let mut e = e;
                let step = $bias - 1;
                while e > step {
                    x *= pow2::<$t>(step);
                    e -= step;
                }
                while e < -step {
                    x *= pow2::<$t>(-step);
                    e += step;
                }
                x * pow2::<$t>(e)
            }
        }
    };
}

#[inline(always)]
fn pow2<T: Pow2>(e: i32) -> T {
    T::pow2(e)
}

trait Pow2 {
    fn pow2(e: i32) -> Self;
}
impl Pow2 for f64 {
    #[inline(always)]
    fn pow2(e: i32) -> f64 {
        f64::from_bits(((e + 1023) as u64) << 52)
    }
}
impl Pow2 for f32 {
    #[inline(always)]
    fn pow2(e: i32) -> f32 {
        f32::from_bits(((e + 127) as u32) << 23)
    }
}

impl_real!(f64, u64, 52, 1023, 0x7ff, 1000, -1022);
impl_real!(f32, u32, 23, 127, 0xff, 120, -126);

/// Whether every entry is finite: `Σ (xᵢ − xᵢ)` is 0 then, NaN if an entry is infinite or
/// NaN. The test of every result before it is returned as solved (`Status::Overflow`
/// otherwise); [`crate::simd::lanes::all_finite`] is its twin across lanes.
#[inline(always)]
#[allow(clippy::eq_op)]
pub fn all_finite<T: Real>(x: &[T]) -> bool {
    x.iter().fold(T::ZERO, |s, &xi| s + (xi - xi)) == T::ZERO
}

/// Dot product, with four interleaved accumulators (shorter dependency chains; a fixed
/// order, so the result is deterministic).
#[inline(always)]
pub fn dot<T: Real>(a: &[T], b: &[T]) -> T {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    // The sums start from −0: `−0 + x` is `x` for every `x` (`+0 + x` is not for `x = −0`),
    // so the compiler drops the first additions. (A sum of no terms, or of −0 alone, is −0.)
    let mut s = [-T::ZERO; 4];
    let mut ca = a.chunks_exact(4);
    let mut cb = b.chunks_exact(4);
    for (x, y) in (&mut ca).zip(&mut cb) {
        s[0] += x[0] * y[0];
        s[1] += x[1] * y[1];
        s[2] += x[2] * y[2];
        s[3] += x[3] * y[3];
    }
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        s[0] += *x * *y;
    }
    (s[0] + s[1]) + (s[2] + s[3])
}

/// `Σ aᵢ bᵢ cᵢ`, with four interleaved accumulators like [`dot`].
#[inline(always)]
pub fn dot3<T: Real>(a: &[T], b: &[T], c: &[T]) -> T {
    let n = a.len().min(b.len()).min(c.len());
    let mut s = [-T::ZERO; 4]; // as in `dot`
    for i in 0..n {
        s[i & 3] += a[i] * b[i] * c[i];
    }
    (s[0] + s[1]) + (s[2] + s[3])
}

/// Compensated dot product (Ogita, Rump & Oishi 2005, Dot2): as accurate as if computed in
/// twice the working precision, then rounded. Keeps `n·v` — and with it `μ` and `Δv` —
/// accurate for grazing impacts, where the terms cancel almost completely. Two interleaved
/// error-free chains, joined error-free at the end. Each chain starts from its first
/// product and that product's error (adding them to zero would change nothing but, at most,
/// the sign of a zero result: an `n·v` of zero is not approaching either way).
#[inline(always)]
pub fn dot2<T: Real>(a: &[T], b: &[T]) -> T {
    let n = a.len().min(b.len());
    let first = |i: usize| {
        if i < n {
            T::two_prod(a[i], b[i])
        } else {
            (T::ZERO, T::ZERO)
        }
    };
    let ((mut s0, mut c0), (mut s1, mut c1)) = (first(0), first(1));
    let mut i = 2;
    while i + 1 < n {
        let (p, ep) = T::two_prod(a[i], b[i]);
        let (t, es) = T::two_sum(s0, p);
        s0 = t;
        c0 += ep + es;
        let (p, ep) = T::two_prod(a[i + 1], b[i + 1]);
        let (t, es) = T::two_sum(s1, p);
        s1 = t;
        c1 += ep + es;
        i += 2;
    }
    if i < n {
        let (p, ep) = T::two_prod(a[i], b[i]);
        let (t, es) = T::two_sum(s0, p);
        s0 = t;
        c0 += ep + es;
    }
    let (s, e) = T::two_sum(s0, s1);
    s + ((c0 + c1) + e)
}

/// `x ← x · 2^e` for every entry, exact unless an entry over- or underflows.
#[inline(always)]
pub fn scale<T: Real>(x: &mut [T], e: i32) {
    if e == 0 {
        return;
    }
    if e.abs() < T::MAX_EXP {
        let f = T::ONE.ldexp(e);
        for xi in x.iter_mut() {
            *xi *= f;
        }
    } else {
        for xi in x.iter_mut() {
            *xi = xi.ldexp(e);
        }
    }
}

/// The relative size below which a pivot or a projected norm counts as zero (a rank lost):
/// `64 ε`, for every method.
#[inline(always)]
pub(crate) fn rank_tol<C: Real>() -> C {
    C::from_f64(64.0) * C::EPSILON
}

/// `Method::Auto`'s rule: an impact solved in the working precision whose condition estimate
/// says half its digits may be lost (`cond > 1/√ε`) is solved again in twice the precision.
/// Rare on ordinary scenes; it keeps the default right on the hard ones.
#[inline(always)]
pub(crate) fn needs_escalation<C: Real>(cond: C) -> bool {
    cond * C::EPSILON.sqrt() > C::ONE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exponent_and_ldexp_are_exact() {
        for &x in &[1.0f64, 1.5, 3.0, 1e-300, 1e300, 5e-324, 2.0f64.powi(-1074)] {
            let e = x.exponent();
            let y = x.ldexp(-e);
            assert!((1.0..2.0).contains(&y), "{x} -> {e}, {y}");
            assert_eq!(y.ldexp(e), x);
        }
        assert_eq!(0.0f64.exponent(), 0);
        assert_eq!(1.0f64.ldexp(-1000).ldexp(2000), 1.0f64.ldexp(1000));
        assert_eq!(1.0f64.ldexp(-1074), f64::from_bits(1));
        assert_eq!(3.0f32.exponent(), 1);
        assert_eq!(1.0f32.ldexp(-149), f32::from_bits(1));
    }

    #[test]
    fn dot2_survives_cancellation() {
        // 1e16 + 1 - 1e16 in f64 loses the 1; Dot2 keeps it.
        let a = [1e16, 1.0, -1e16];
        let b = [1.0, 1.0, 1.0];
        assert_eq!(dot(&a, &b), 0.0);
        assert_eq!(dot2(&a, &b), 1.0);
    }
}
