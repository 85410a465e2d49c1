//! Batch-major arithmetic: `L` impacts side by side, every quantity held as `[T; L]`
//! (impact `l` in lane `l`), so that each step of a formula becomes a few vector
//! instructions over `L` impacts instead of a scalar chain per impact, and branches become
//! per-lane selects. Each routine here is the lane-by-lane twin of a scalar one in
//! [`crate::real`], with the same operations in the same order: the same bits per lane.

use crate::real::Real;

/// The status code of a lane handed back to the per-impact path.
pub const HANDBACK: u8 = u8::MAX;

/// The number of coordinates: known to the compiler ([`Fixed`]) for the common small
/// systems, so that every loop over the coordinates unrolls and the accumulators stay in
/// registers; or not ([`Any`]).
pub trait Dim: Copy {
    fn m(self) -> usize;
}

#[derive(Clone, Copy)]
pub struct Fixed<const M: usize>;

impl<const M: usize> Dim for Fixed<M> {
    #[inline(always)]
    fn m(self) -> usize {
        M
    }
}

#[derive(Clone, Copy)]
pub struct Any(pub usize);

impl Dim for Any {
    #[inline(always)]
    fn m(self) -> usize {
        self.0
    }
}

/// `with_dim!(m, d => body)`: `body` with `d` a [`Fixed`] dimension for `m ≤ 12`, else
/// [`Any`].
macro_rules! with_dim {
    ($m:expr, $d:ident => $e:expr) => {
        with_dim!(@ $m, $d, $e, 1 2 3 4 5 6 7 8 9 10 11 12)
    };
    (@ $m:expr, $d:ident, $e:expr, $($n:literal)*) => {
        match $m {
            $($n => {
                let $d = $crate::lanes::Fixed::<$n>;
                $e
            })*
            m => {
                let $d = $crate::lanes::Any(m);
                $e
            }
        }
    };
}
pub(crate) use with_dim;

/// `[expr; L]` over the lane index `l` (with `L` in scope).
macro_rules! lanes {
    ($l:ident => $e:expr) => {{
        let mut o = [Default::default(); L];
        for $l in 0..L {
            o[$l] = $e;
        }
        o
    }};
}
pub(crate) use lanes;

/// A column of entries: per lane (`[[T; L]]`, entry `i` of lane `l` at `[i][l]`), or the
/// same for every lane (`[T]`, an operand shared by the block).
pub trait Col<T> {
    fn at(&self, i: usize, l: usize) -> T;
}

impl<T: Copy, const L: usize> Col<T> for [[T; L]] {
    #[inline(always)]
    fn at(&self, i: usize, l: usize) -> T {
        self[i][l]
    }
}

impl<T: Copy> Col<T> for [T] {
    #[inline(always)]
    fn at(&self, i: usize, _: usize) -> T {
        self[i]
    }
}

/// [`crate::real::dot`] lane by lane over the first `len` entries: four interleaved
/// accumulators, the tail into the first.
#[inline(always)]
pub fn dot<T: Real, A: Col<T> + ?Sized, B: Col<T> + ?Sized, const L: usize>(
    len: usize,
    a: &A,
    b: &B,
) -> [T; L] {
    let full = len / 4 * 4;
    let mut s = [[T::ZERO; L]; 4];
    for i in 0..len {
        let acc = if i < full { i & 3 } else { 0 };
        for l in 0..L {
            s[acc][l] += a.at(i, l) * b.at(i, l);
        }
    }
    lanes!(l => (s[0][l] + s[1][l]) + (s[2][l] + s[3][l]))
}

/// [`crate::real::dot3`] lane by lane over the first `len` entries.
#[inline(always)]
pub fn dot3<T: Real, A: Col<T> + ?Sized, const L: usize>(
    len: usize,
    a: &A,
    b: &[[T; L]],
    c: &[[T; L]],
) -> [T; L] {
    let mut s = [[T::ZERO; L]; 4];
    for i in 0..len {
        for l in 0..L {
            s[i & 3][l] += a.at(i, l) * b[i][l] * c[i][l];
        }
    }
    lanes!(l => (s[0][l] + s[1][l]) + (s[2][l] + s[3][l]))
}

/// [`crate::real::dot2`] (compensated) lane by lane over the first `len` entries: two
/// error-free chains over the even and odd entries (an odd tail into the first), joined
/// error-free.
#[inline(always)]
pub fn dot2<T: Real, A: Col<T> + ?Sized, B: Col<T> + ?Sized, const L: usize>(
    len: usize,
    a: &A,
    b: &B,
) -> [T; L] {
    let mut s = [[T::ZERO; L]; 2];
    let mut c = [[T::ZERO; L]; 2];
    let pairs = len / 2 * 2;
    for i in 0..len {
        let chain = if i < pairs { i & 1 } else { 0 };
        for l in 0..L {
            let (p, ep) = T::two_prod(a.at(i, l), b.at(i, l));
            let (t, es) = T::two_sum(s[chain][l], p);
            s[chain][l] = t;
            c[chain][l] += ep + es;
        }
    }
    lanes!(l => {
        let (t, e) = T::two_sum(s[0][l], s[1][l]);
        t + ((c[0][l] + c[1][l]) + e)
    })
}

/// `dst[t][l] = src[t]`: one impact's row into lane `l`.
#[inline(always)]
pub fn gather<T: Real, const L: usize>(m: usize, l: usize, src: &[T], dst: &mut [[T; L]]) {
    let (src, dst) = (&src[..m], &mut dst[..m]);
    for t in 0..m {
        dst[t][l] = src[t];
    }
}

/// `dst[t] = src[t][l]`: lane `l` out to one impact's row.
#[inline(always)]
pub fn scatter<T: Real, const L: usize>(m: usize, l: usize, src: &[[T; L]], dst: &mut [T]) {
    let (src, dst) = (&src[..m], &mut dst[..m]);
    for t in 0..m {
        dst[t] = src[t][l];
    }
}

/// The jump of `Reflect::apply`: `Δv = −μ (γ W n + β v)`, `v⁺ = v + Δv` into `dv`, `vp`, and
/// `Σ (v⁺ + v)ᵢ (γ M W n)ᵢ` with four interleaved accumulators (for the energy).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn jump<T: Real, D: Col<T> + ?Sized, const L: usize>(
    v: &[[T; L]],
    dir: &D,
    mdir: &D,
    mu: &[T; L],
    gamma: &[T; L],
    beta_r: &[T; L],
    dv: &mut [[T; L]],
    vp: &mut [[T; L]],
) -> [T; L] {
    let m = v.len();
    let (dv, vp) = (&mut dv[..m], &mut vp[..m]);
    let mut acc = [[T::ZERO; L]; 4];
    for i in 0..m {
        for l in 0..L {
            let d = -mu[l] * (gamma[l] * dir.at(i, l) + beta_r[l] * v[i][l]);
            dv[i][l] = d;
            let p = v[i][l] + d;
            vp[i][l] = p;
            acc[i & 3][l] += (p + v[i][l]) * (gamma[l] * mdir.at(i, l));
        }
    }
    lanes!(l => (acc[0][l] + acc[1][l]) + (acc[2][l] + acc[3][l]))
}

/// [`crate::reflect::reflection_size`] lane by lane, both branches computed and one
/// selected: `(a, γ, β)` from `a1`, `a2` and `uu`.
#[inline(always)]
#[allow(clippy::type_complexity)]
pub fn reflection_size<T: Real, const L: usize>(
    a1: &[T; L],
    a2: &[T; L],
    uu: &[T; L],
) -> ([T; L], [T; L], [T; L]) {
    let mut out = ([T::ZERO; L], [T::ZERO; L], [T::ZERO; L]);
    for l in 0..L {
        let (a1, a2, uu) = (a1[l], a2[l], uu[l]);
        let tt = uu - a1 * a1;
        let head = a1 * a1 >= tt || !(tt > T::ZERO) || a1 == a2;
        let g2 = T::ONE + (a1 - a2) * (a1 + a2) / tt;
        let gamma = if g2 > T::ZERO { g2.sqrt() } else { T::ZERO };
        let beta = (a2 - gamma * a1) / uu;
        (out.0[l], out.1[l], out.2[l]) = if head {
            (a1, T::ONE, T::ZERO)
        } else {
            (a2, gamma, beta)
        };
    }
    out
}
