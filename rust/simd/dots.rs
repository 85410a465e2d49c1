//! Dot products lane by lane, as `scalar::real`'s: plain ones in four chains, and the
//! compensated ones (TwoProduct, TwoSum) where the reflection needs them.

use crate::scalar::real::Real;
use crate::simd::lanes::*;

/// A column of entries: per lane (`[[T; L]]`, entry `i` of lane `l` at `[i][l]`), or the
/// same for every lane (`[T]`, an operand shared by the block).
pub trait Col<T, const L: usize> {
    /// Entry `i` of every lane.
    fn row(&self, i: usize) -> [T; L];
}

impl<T: Copy, const L: usize> Col<T, L> for [[T; L]] {
    #[inline(always)]
    fn row(&self, i: usize) -> [T; L] {
        self[i]
    }
}

impl<T: Copy, const L: usize> Col<T, L> for [T] {
    #[inline(always)]
    fn row(&self, i: usize) -> [T; L] {
        [self[i]; L]
    }
}

/// `(s₀ + s₁) + (s₂ + s₃)` lane by lane.
#[inline(always)]
pub(crate) fn join<T: Real, const L: usize>(s: [[T; L]; 4]) -> [T; L] {
    add(add(s[0], s[1]), add(s[2], s[3]))
}

/// `by_fours!(len, |s, i| body)`: `Σᵢ body` over `i < len` with entry `i` into accumulator
/// `s` = number `i mod 4` (the order of [`crate::scalar::real::dot3`] and of the energy sum in
/// `Reflect::apply`), joined as [`join`]. A macro, not a function taking a closure, so that
/// the body is always inlined (LLVM outlined the closures of the large block kernels, a
/// call per entry); the accumulators are named, not indexed, so that they stay in
/// registers.
macro_rules! by_fours {
    ($len:expr, |$s:ident, $i:ident| $body:block) => {{
        let len = $len;
        // From −0, which adding leaves every sum as it is (see `real::dot`).
        let [mut s0, mut s1, mut s2, mut s3] = [[-T::ZERO; L]; 4];
        let mut i0 = 0;
        while i0 < len {
            {
                let ($s, $i) = (&mut s0, i0);
                $body
            }
            if i0 + 1 < len {
                let ($s, $i) = (&mut s1, i0 + 1);
                $body
            }
            if i0 + 2 < len {
                let ($s, $i) = (&mut s2, i0 + 2);
                $body
            }
            if i0 + 3 < len {
                let ($s, $i) = (&mut s3, i0 + 3);
                $body
            }
            i0 += 4;
        }
        $crate::simd::dots::join([s0, s1, s2, s3])
    }};
}
pub(crate) use by_fours;

/// [`crate::scalar::real::dot`] lane by lane over the first `len` entries: four interleaved
/// accumulators over whole groups of four, the tail into the first. (The accumulators are
/// named, not indexed, so that they stay in registers.)
#[inline(always)]
pub fn dot<T: Real, A: Col<T, L> + ?Sized, B: Col<T, L> + ?Sized, const L: usize>(
    len: usize,
    a: &A,
    b: &B,
) -> [T; L] {
    let [mut s0, mut s1, mut s2, mut s3] = [[-T::ZERO; L]; 4];
    let mut i = 0;
    while i + 4 <= len {
        s0 = madd(s0, a.row(i), b.row(i));
        s1 = madd(s1, a.row(i + 1), b.row(i + 1));
        s2 = madd(s2, a.row(i + 2), b.row(i + 2));
        s3 = madd(s3, a.row(i + 3), b.row(i + 3));
        i += 4;
    }
    while i < len {
        s0 = madd(s0, a.row(i), b.row(i));
        i += 1;
    }
    join([s0, s1, s2, s3])
}

/// [`crate::scalar::real::dot3`] lane by lane over the first `len` entries: entry `i` into
/// accumulator `i mod 4`.
#[inline(always)]
pub fn dot3<T: Real, A: Col<T, L> + ?Sized, const L: usize>(
    len: usize,
    a: &A,
    b: &[[T; L]],
    c: &[[T; L]],
) -> [T; L] {
    by_fours!(len, |s, i| {
        *s = madd(*s, mul(a.row(i), b[i]), c[i]);
    })
}

/// [`Real::two_prod`] lane by lane: `a·b = p + e` exactly.
#[inline(always)]
pub(crate) fn two_prod<T: Real, const L: usize>(a: [T; L], b: [T; L]) -> ([T; L], [T; L]) {
    let p = mul(a, b);
    (p, prod_err(a, b, p))
}

/// [`Real::two_sum`] lane by lane: `a + b = s + e` exactly.
#[inline(always)]
pub(crate) fn two_sum<T: Real, const L: usize>(a: [T; L], b: [T; L]) -> ([T; L], [T; L]) {
    let s = add(a, b);
    let bb = sub(s, a);
    (s, add(sub(a, sub(s, bb)), sub(b, bb)))
}

/// [`crate::scalar::real::dot2`] (compensated) lane by lane over the first `len` entries: two
/// error-free chains over the even and odd entries, joined error-free.
#[inline(always)]
pub fn dot2<T: Real, A: Col<T, L> + ?Sized, B: Col<T, L> + ?Sized, const L: usize>(
    len: usize,
    a: &A,
    b: &B,
) -> [T; L] {
    // The step of a chain, a macro so that it is always inlined (see `by_fours!`).
    macro_rules! step {
        ($s:ident, $c:ident, $i:expr) => {
            let (p, ep) = two_prod(a.row($i), b.row($i));
            let (t, es) = two_sum($s, p);
            $s = t;
            $c = add($c, add(ep, es));
        };
    }
    // Each chain from its first product and its error, as `real::dot2`. (A macro: a closure
    // may be outlined, and then compiled without the level's features, every intrinsic
    // in it a call.)
    macro_rules! first {
        ($i:expr) => {
            if $i < len {
                two_prod(a.row($i), b.row($i))
            } else {
                ([T::ZERO; L], [T::ZERO; L])
            }
        };
    }
    let ((mut s0, mut c0), (mut s1, mut c1)) = (first!(0), first!(1));
    let mut i = 2;
    while i < len {
        step!(s0, c0, i);
        if i + 1 < len {
            step!(s1, c1, i + 1);
        }
        i += 2;
    }
    let (t, e) = two_sum(s0, s1);
    add(t, add(add(c0, c1), e))
}
