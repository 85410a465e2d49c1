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

/// `s += a·b` lane by lane, for entry `i`.
#[inline(always)]
fn fma_at<T: Real, A: Col<T> + ?Sized, B: Col<T> + ?Sized, const L: usize>(
    s: &mut [T; L],
    a: &A,
    b: &B,
    i: usize,
) {
    for l in 0..L {
        s[l] += a.at(i, l) * b.at(i, l);
    }
}

/// `(s₀ + s₁) + (s₂ + s₃)` lane by lane.
#[inline(always)]
fn join<T: Real, const L: usize>(s: [[T; L]; 4]) -> [T; L] {
    lanes!(l => (s[0][l] + s[1][l]) + (s[2][l] + s[3][l]))
}

/// `Σᵢ term(i)` over `i < len` with entry `i` into accumulator `i mod 4` (the order of
/// [`crate::real::dot3`] and of the energy sum in `Reflect::apply`), joined as [`join`].
/// (The accumulators are named, not indexed, so that they stay in registers.)
#[inline(always)]
fn by_fours<T: Real, const L: usize>(
    len: usize,
    mut term: impl FnMut(&mut [T; L], usize),
) -> [T; L] {
    let [mut s0, mut s1, mut s2, mut s3] = [[T::ZERO; L]; 4];
    let mut i = 0;
    while i < len {
        term(&mut s0, i);
        if i + 1 < len {
            term(&mut s1, i + 1);
        }
        if i + 2 < len {
            term(&mut s2, i + 2);
        }
        if i + 3 < len {
            term(&mut s3, i + 3);
        }
        i += 4;
    }
    join([s0, s1, s2, s3])
}

/// [`crate::real::dot`] lane by lane over the first `len` entries: four interleaved
/// accumulators over whole groups of four, the tail into the first. (The accumulators are
/// named, not indexed, so that they stay in registers.)
#[inline(always)]
pub fn dot<T: Real, A: Col<T> + ?Sized, B: Col<T> + ?Sized, const L: usize>(
    len: usize,
    a: &A,
    b: &B,
) -> [T; L] {
    let [mut s0, mut s1, mut s2, mut s3] = [[T::ZERO; L]; 4];
    let mut i = 0;
    while i + 4 <= len {
        fma_at(&mut s0, a, b, i);
        fma_at(&mut s1, a, b, i + 1);
        fma_at(&mut s2, a, b, i + 2);
        fma_at(&mut s3, a, b, i + 3);
        i += 4;
    }
    while i < len {
        fma_at(&mut s0, a, b, i);
        i += 1;
    }
    join([s0, s1, s2, s3])
}

/// [`crate::real::dot3`] lane by lane over the first `len` entries: entry `i` into
/// accumulator `i mod 4`.
#[inline(always)]
pub fn dot3<T: Real, A: Col<T> + ?Sized, const L: usize>(
    len: usize,
    a: &A,
    b: &[[T; L]],
    c: &[[T; L]],
) -> [T; L] {
    let term = |s: &mut [T; L], i: usize| {
        for l in 0..L {
            s[l] += a.at(i, l) * b[i][l] * c[i][l];
        }
    };
    by_fours(len, term)
}

/// [`crate::real::dot2`] (compensated) lane by lane over the first `len` entries: two
/// error-free chains over the even and odd entries, joined error-free.
#[inline(always)]
pub fn dot2<T: Real, A: Col<T> + ?Sized, B: Col<T> + ?Sized, const L: usize>(
    len: usize,
    a: &A,
    b: &B,
) -> [T; L] {
    let mut chains = [([T::ZERO; L], [T::ZERO; L]); 2];
    let step = |(s, c): &mut ([T; L], [T; L]), i: usize| {
        for l in 0..L {
            let (p, ep) = T::two_prod(a.at(i, l), b.at(i, l));
            let (t, es) = T::two_sum(s[l], p);
            s[l] = t;
            c[l] += ep + es;
        }
    };
    let mut i = 0;
    while i < len {
        let [even, odd] = &mut chains;
        step(even, i);
        if i + 1 < len {
            step(odd, i + 1);
        }
        i += 2;
    }
    let [(s0, c0), (s1, c1)] = chains;
    lanes!(l => {
        let (t, e) = T::two_sum(s0[l], s1[l]);
        t + ((c0[l] + c1[l]) + e)
    })
}

/// `dst[t][l] = row(l)[t]`: the rows of `L` impacts into the lanes, a whole column at a
/// time (assembled in registers and stored as one vector, so that reading it back is not
/// stalled by `L` narrow stores).
#[inline(always)]
pub fn gather<'a, T: Real, const L: usize>(
    m: usize,
    row: impl Fn(usize) -> &'a [T],
    dst: &mut [[T; L]],
) {
    let rows: [&[T]; L] = std::array::from_fn(|l| &row(l)[..m]);
    for (t, d) in dst[..m].iter_mut().enumerate() {
        *d = lanes!(l => rows[l][t]);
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
    let term = |s: &mut [T; L], i: usize| {
        let (dvi, vpi) = (&mut dv[i], &mut vp[i]);
        for l in 0..L {
            let d = -mu[l] * (gamma[l] * dir.at(i, l) + beta_r[l] * v[i][l]);
            dvi[l] = d;
            let p = v[i][l] + d;
            vpi[l] = p;
            s[l] += (p + v[i][l]) * (gamma[l] * mdir.at(i, l));
        }
    };
    by_fours(m, term)
}

/// [`crate::reflect::reflection_size`] lane by lane: `(a, γ, β)` from `a1`, `a2` and `uu`.
#[inline(always)]
#[allow(clippy::type_complexity)]
pub fn reflection_size<T: Real, const L: usize>(
    a1: &[T; L],
    a2: &[T; L],
    uu: &[T; L],
) -> ([T; L], [T; L], [T; L]) {
    let mut out = ([T::ZERO; L], [T::ZERO; L], [T::ZERO; L]);
    for l in 0..L {
        (out.0[l], out.1[l], out.2[l]) = crate::reflect::reflection_size(a1[l], a2[l], uu[l]);
    }
    out
}
