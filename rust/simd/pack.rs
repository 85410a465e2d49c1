//! `L` values of `f64` as one value (`Pack`), with the scalar operators lane by lane, and
//! per-lane conditions (`Lanes`): code that follows one scalar formula per lane reads like
//! the scalar formula, the compiler makes each operation a vector instruction at the level
//! it is compiled for ([`crate::simd::isa::vectorize`]), and every lane gets the scalar bits
//! (the same IEEE operations, fused multiply-adds where the scalar code has them).

use std::ops::{
    Add, AddAssign, BitAnd, BitOr, BitXor, Div, Index, IndexMut, Mul, Neg, Not, Shl, Shr, Sub,
};

/// One `f64` per lane.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(transparent)]
pub struct Pack<const L: usize>(pub [f64; L]);

/// One `u64` per lane (wrapping arithmetic).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Bits<const L: usize>(pub [u64; L]);

/// One condition per lane, as a comparison's vector makes it: all bits set or none.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Lanes<const L: usize>([u64; L]);

macro_rules! each {
    (|$l:ident| $e:expr) => {{
        let mut o = [Default::default(); L];
        for $l in 0..L {
            o[$l] = $e;
        }
        o
    }};
}

macro_rules! binary {
    ($trait:ident, $f:ident, $op:tt) => {
        impl<const L: usize> $trait for Pack<L> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                Pack(each!(|l| self.0[l] $op o.0[l]))
            }
        }
    };
}
binary!(Add, add, +);
binary!(Sub, sub, -);
binary!(Mul, mul, *);
binary!(Div, div, /);

impl<const L: usize> AddAssign for Pack<L> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

impl<const L: usize> Neg for Pack<L> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Pack(each!(|l| -self.0[l]))
    }
}

impl<const L: usize> Index<usize> for Pack<L> {
    type Output = f64;
    #[inline(always)]
    fn index(&self, l: usize) -> &f64 {
        &self.0[l]
    }
}

impl<const L: usize> IndexMut<usize> for Pack<L> {
    #[inline(always)]
    fn index_mut(&mut self, l: usize) -> &mut f64 {
        &mut self.0[l]
    }
}

macro_rules! compare {
    ($($f:ident $op:tt),*) => {
        $(
            #[inline(always)]
            pub fn $f(self, o: Self) -> Lanes<L> {
                Lanes(each!(|l| bits(self.0[l] $op o.0[l])))
            }
        )*
    };
}

impl<const L: usize> Pack<L> {
    #[inline(always)]
    pub fn splat(x: f64) -> Self {
        Pack([x; L])
    }
    /// Packs as the arrays of their lanes.
    #[inline(always)]
    pub fn arrays(x: &[Self]) -> &[[f64; L]] {
        // SAFETY: `Pack<L>` is `[f64; L]` (`repr(transparent)`).
        unsafe { std::slice::from_raw_parts(x.as_ptr().cast(), x.len()) }
    }
    /// `self · a + b` with one rounding ([`f64::mul_add`]).
    #[inline(always)]
    pub fn mul_add(self, a: Self, b: Self) -> Self {
        Pack(each!(|l| self.0[l].mul_add(a.0[l], b.0[l])))
    }
    #[inline(always)]
    pub fn sqrt(self) -> Self {
        Pack(each!(|l| self.0[l].sqrt()))
    }
    #[inline(always)]
    pub fn abs(self) -> Self {
        Pack(each!(|l| self.0[l].abs()))
    }
    #[inline(always)]
    pub fn copysign(self, sign: Self) -> Self {
        Pack(each!(|l| self.0[l].copysign(sign.0[l])))
    }
    /// [`f64::max`] lane by lane.
    #[inline(always)]
    pub fn max(self, o: Self) -> Self {
        Pack(each!(|l| self.0[l].max(o.0[l])))
    }
    /// [`f64::min`] lane by lane.
    #[inline(always)]
    pub fn min(self, o: Self) -> Self {
        Pack(each!(|l| self.0[l].min(o.0[l])))
    }
    /// [`f64::two_prod`] lane by lane: `a·b` and its rounding error.
    #[inline(always)]
    pub fn two_prod(self, o: Self) -> (Self, Self) {
        let p = self * o;
        (p, self.mul_add(o, -p))
    }
    /// Knuth's two-sum lane by lane: `a + b` and its rounding error.
    #[inline(always)]
    pub fn two_sum(self, o: Self) -> (Self, Self) {
        let s = self + o;
        let bb = s - self;
        (s, (self - (s - bb)) + (o - bb))
    }
    #[inline(always)]
    pub fn is_finite(self) -> Lanes<L> {
        Lanes(each!(|l| bits(self.0[l].is_finite())))
    }
    #[inline(always)]
    pub fn is_nan(self) -> Lanes<L> {
        Lanes(each!(|l| bits(self.0[l].is_nan())))
    }
    /// The bits of these floats.
    #[inline(always)]
    pub fn to_bits(self) -> Bits<L> {
        Bits(each!(|l| self.0[l].to_bits()))
    }
    compare!(lt <, le <=, gt >, ge >=, eq ==, ne !=);
}

impl<const L: usize> Bits<L> {
    #[inline(always)]
    pub fn splat(x: u64) -> Self {
        Bits([x; L])
    }
    #[inline(always)]
    pub fn wrapping_add(self, o: Self) -> Self {
        Bits(each!(|l| self.0[l].wrapping_add(o.0[l])))
    }
    #[inline(always)]
    pub fn wrapping_mul(self, o: Self) -> Self {
        Bits(each!(|l| self.0[l].wrapping_mul(o.0[l])))
    }
    /// The floats these bits are.
    #[inline(always)]
    pub fn to_float(self) -> Pack<L> {
        Pack(each!(|l| f64::from_bits(self.0[l])))
    }
    /// Lanes whose word is not zero.
    #[inline(always)]
    pub fn nonzero(self) -> Lanes<L> {
        Lanes(each!(|l| bits(self.0[l] != 0)))
    }
}

macro_rules! bitwise {
    ($trait:ident, $f:ident, $op:tt) => {
        impl<const L: usize> $trait for Bits<L> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                Bits(each!(|l| self.0[l] $op o.0[l]))
            }
        }
    };
}
bitwise!(BitXor, bitxor, ^);
bitwise!(BitAnd, bitand, &);
bitwise!(BitOr, bitor, |);

macro_rules! shift {
    ($trait:ident, $f:ident, $op:tt) => {
        impl<const L: usize> $trait<u32> for Bits<L> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, n: u32) -> Self {
                Bits(each!(|l| self.0[l] $op n))
            }
        }
    };
}
shift!(Shr, shr, >>);
shift!(Shl, shl, <<);

/// A condition's lane: all bits set for true.
#[inline(always)]
fn bits(x: bool) -> u64 {
    (x as u64).wrapping_neg()
}

impl<const L: usize> Lanes<L> {
    #[inline(always)]
    pub fn splat(x: bool) -> Self {
        Lanes([bits(x); L])
    }
    #[inline(always)]
    pub fn from_bools(x: [bool; L]) -> Self {
        Lanes(each!(|l| bits(x[l])))
    }
    #[inline(always)]
    pub fn get(self, l: usize) -> bool {
        self.0[l] != 0
    }
    #[inline(always)]
    pub fn set(&mut self, l: usize, x: bool) {
        self.0[l] = bits(x);
    }
    #[inline(always)]
    pub fn all(self) -> bool {
        self.0.iter().fold(!0, |acc, &x| acc & x) != 0
    }
    #[inline(always)]
    pub fn any(self) -> bool {
        self.0.iter().fold(0, |acc, &x| acc | x) != 0
    }
    /// `a` where the condition holds, else `b`, lane by lane.
    #[inline(always)]
    pub fn select(self, a: Pack<L>, b: Pack<L>) -> Pack<L> {
        Pack(each!(|l| if self.0[l] != 0 { a.0[l] } else { b.0[l] }))
    }
}

impl<const L: usize> BitAnd for Lanes<L> {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        Lanes(each!(|l| self.0[l] & o.0[l]))
    }
}

impl<const L: usize> BitOr for Lanes<L> {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, o: Self) -> Self {
        Lanes(each!(|l| self.0[l] | o.0[l]))
    }
}

impl<const L: usize> Not for Lanes<L> {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        Lanes(each!(|l| !self.0[l]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scalar::real::Real;

    #[test]
    fn lanes_give_the_scalar_bits() {
        let a = [1.0 / 3.0, -0.0, 1e150, f64::MIN_POSITIVE / 3.0];
        let b = [7.0 / 11.0, 2.0, 1e10, 3.0];
        let (pa, pb) = (Pack(a), Pack(b));
        let (p, e) = pa.two_prod(pb);
        let (s, se) = pa.two_sum(pb);
        for l in 0..4 {
            assert_eq!(p[l].to_bits(), (a[l] * b[l]).to_bits());
            assert_eq!(e[l].to_bits(), f64::two_prod(a[l], b[l]).1.to_bits());
            let (ss, sse) = (a[l] + b[l], {
                let s = a[l] + b[l];
                let bb = s - a[l];
                (a[l] - (s - bb)) + (b[l] - bb)
            });
            assert_eq!(
                (s[l].to_bits(), se[l].to_bits()),
                (ss.to_bits(), sse.to_bits())
            );
            assert_eq!((pa / pb)[l].to_bits(), (a[l] / b[l]).to_bits());
            assert_eq!(pa.sqrt()[l].to_bits(), a[l].sqrt().to_bits());
        }
        let m = pa.lt(pb);
        assert_eq!(std::array::from_fn(|l| m.get(l)), [true, true, false, true]);
        assert_eq!(m.select(pa, pb).0[2].to_bits(), 1e10f64.to_bits());
        assert!(!(!(m | !m)).any() && !(m & !m).any());
    }
}
