//! The particle kernel, batch-major ([`crate::simd::lanes`]): point masses with no or one
//! bilateral row — the cheapest scenes, where the memory traffic should be the only cost —
//! solved `L` impacts at a time.
//!
//! Each lane runs exactly the scalar operations of [`Reflect::point_geometry`] followed by
//! [`Reflect::apply`], in the same order (same summation orders, same compensated `n·v`,
//! same [`reflection_size`]): an impact gets the same bits in a block as alone. A lane the
//! block cannot finish — an operand outside the range that is safe unscaled, or an
//! ill-conditioned impact to be solved again in twice the precision — is marked
//! [`HANDBACK`] for the per-impact path.
//!
//! [`Reflect::point_geometry`]: crate::scalar::reflect::Reflect::point_geometry
//! [`Reflect::apply`]: crate::scalar::reflect::Reflect::apply
//! [`reflection_size`]: crate::scalar::reflect::reflection_size

use crate::api::Status;
use crate::api::{Batch, Operand};
use crate::kernels::formulas::{energy_error, energy_error_head_on, jump, load, reflection_size};
use crate::kernels::{BlockResults, Chunk};
use crate::scalar::real::{needs_escalation, rank_tol, Real};
use crate::simd::dots::{dot, dot2, dot3};
use crate::simd::hints::{fence, Streams};
use crate::simd::isa::vectorize;
use crate::simd::lanes::{
    abs, add, all_finite, div, eq, gt, in_range, lanes, madd, msub, mul, select, sqrt, sub,
    with_dim, Dim, Flags, IntoMask, Lanes, Mask, HANDBACK,
};
use crate::simd::scaling::Range;

/// `rinv = 1/mass` entry by entry. The coordinates of one particle share its mass: where
/// an entry is the one before it in every lane, its reciprocal is that one's, not divided
/// again (the same bits: one division per particle, not per coordinate).
#[inline(always)]
fn reciprocals<T: Real, const L: usize>(mass: &[[T; L]], rinv: &mut [[T; L]]) {
    for i in 0..mass.len() {
        rinv[i] = if i > 0 && eq(mass[i], mass[i - 1]).all() {
            rinv[i - 1]
        } else {
            div([T::ONE; L], mass[i])
        };
    }
}

/// The point-mass geometry with one bilateral row `g` (`Reflect::point_masses_one_row`):
/// writes `p = n − (c₁+c₂) g` (= `M W n`) and `p/mass` (= `W n`), using `rinv` for `1/mass`;
/// returns `(gg, nn, pp, c₁ + c₂)`.
#[inline(always)]
#[allow(clippy::type_complexity)]
fn one_row_geometry<T: Real, const L: usize>(
    n: &[[T; L]],
    mass: &[[T; L]],
    g: &[[T; L]],
    rinv: &mut [[T; L]],
    mdir: &mut [[T; L]],
    dir: &mut [[T; L]],
) -> ([T; L], [T; L], [T; L], [T; L]) {
    let m = n.len();
    let (g, mass, rinv) = (&g[..m], &mass[..m], &mut rinv[..m]);
    let z = [T::ZERO; L];
    let (mut gg, mut gn, mut nn) = (z, z, z);
    reciprocals(mass, rinv);
    for i in 0..m {
        let r = rinv[i];
        let w = mul(g[i], r);
        gg = madd(gg, g[i], w);
        gn = madd(gn, n[i], w);
        nn = madd(nn, n[i], mul(n[i], r));
    }
    let c1 = div(gn, gg);
    let mut gp = z;
    for i in 0..m {
        gp = madd(gp, msub(n[i], c1, g[i]), mul(g[i], rinv[i]));
    }
    let c2 = div(gp, gg);
    let mut pp = z;
    for i in 0..m {
        let p = msub(msub(n[i], c1, g[i]), c2, g[i]);
        mdir[i] = p;
        let d = mul(p, rinv[i]);
        dir[i] = d;
        pp = madd(pp, p, d);
    }
    (gg, nn, pp, add(c1, c2))
}

/// One block's per-impact results (lane `l`); zero in the lanes of flagged impacts.
struct ParticleResults<T, const L: usize> {
    mu: [T; L],
    lam: [T; L],
    energy_error: [T; L],
    cond: [T; L],
    /// `Status` as `u8`, or [`HANDBACK`].
    status: [u8; L],
}

/// The columns a block works in, `m` vectors of lanes each (entry `t` of lane `l` at
/// `[t][l]`), and the restitutions.
struct Work<'a, T, const L: usize> {
    v: &'a mut [[T; L]],
    n: &'a mut [[T; L]],
    mass: &'a mut [[T; L]],
    g: &'a mut [[T; L]],
    dir: &'a mut [[T; L]],
    mdir: &'a mut [[T; L]],
    /// `1/mass`.
    rinv: &'a mut [[T; L]],
    dv: &'a mut [[T; L]],
    vp: &'a mut [[T; L]],
    e: [T; L],
}

/// Columns of up to `ON_STACK` entries live on the stack, in the kernel leaf's own frame: the
/// compiler then sees every store and load of them (the dimension a constant) and keeps
/// what it can in registers, where columns on the heap are written out and read back.
const ON_STACK: usize = 12;

/// The nine columns of [`Work`] for `m ≤ ON_STACK`, each on a line.
#[repr(C, align(64))]
struct OnStack<T, const L: usize>([[[T; L]; ON_STACK]; 9]);

impl<T: Real, const L: usize> OnStack<T, L> {
    #[inline(always)]
    fn new() -> Self {
        Self([[[T::ZERO; L]; ON_STACK]; 9])
    }

    #[inline(always)]
    fn work(&mut self, m: usize) -> Work<'_, T, L> {
        let [v, n, mass, g, dir, mdir, rinv, dv, vp] = &mut self.0;
        Work {
            v: &mut v[..m],
            n: &mut n[..m],
            mass: &mut mass[..m],
            g: &mut g[..m],
            dir: &mut dir[..m],
            mdir: &mut mdir[..m],
            rinv: &mut rinv[..m],
            dv: &mut dv[..m],
            vp: &mut vp[..m],
            e: [T::ZERO; L],
        }
    }
}

/// Scratch space for one block of `L` impacts of more than [`ON_STACK`] coordinates.
/// Allocated once per worker.
pub struct ParticleBlock<T, const L: usize> {
    m: usize,
    k: usize,
    /// The columns of [`Work`] (empty for `m ≤ ON_STACK`).
    cols: [Lanes<T, L>; 9],
}

impl<T: Real, const L: usize> ParticleBlock<T, L> {
    /// For scenes of `m` coordinates and `k ≤ 1` bilateral rows.
    pub fn new(m: usize, k: usize) -> Self {
        assert!(
            k <= 1,
            "the particle kernel takes at most one bilateral row"
        );
        let len = if m > ON_STACK { m } else { 0 };
        Self {
            m,
            k,
            cols: std::array::from_fn(|_| Lanes::new(len)),
        }
    }

    /// The heap columns as [`Work`].
    #[inline(always)]
    fn work(&mut self) -> Work<'_, T, L> {
        let [v, n, mass, g, dir, mdir, rinv, dv, vp] = &mut self.cols;
        Work {
            v,
            n,
            mass,
            g,
            dir,
            mdir,
            rinv,
            dv,
            vp,
            e: [T::ZERO; L],
        }
    }

    /// Solve the chunk's whole blocks of `L` impacts, from its first, and write them to the
    /// chunk, but for the impacts the blocks hand back ([`HANDBACK`]), which `one(ch, j)`
    /// solves (after the block's streamed lines, see [`fence`]); returns where the blocks
    /// end: the chunk's tail, of fewer than `L` impacts, is the caller's. `admissible_tol` as
    /// in [`crate::scalar::reflect::Reflect::admissible`]; `auto`: hand back the impacts that
    /// `Method::Auto` solves again in twice the precision. One call per chunk: the
    /// dispatch on `m` and the operands' set-up are not paid per block.
    pub fn run_chunk(
        &mut self,
        batch: &Batch<'_, T>,
        v: &Operand<'_, T>,
        ch: &mut Chunk<'_, T>,
        admissible_tol: T,
        auto: bool,
        one: &mut impl FnMut(&mut Chunk<'_, T>, usize),
    ) -> usize {
        with_dim!(T, L; self.m, d => self.run_chunk_in(d, batch, v, ch, admissible_tol, auto, one))
    }

    #[inline(never)]
    #[allow(clippy::too_many_arguments)]
    fn run_chunk_in<D: Dim>(
        &mut self,
        d: D,
        batch: &Batch<'_, T>,
        v: &Operand<'_, T>,
        ch: &mut Chunk<'_, T>,
        admissible_tol: T,
        auto: bool,
        one: &mut impl FnMut(&mut Chunk<'_, T>, usize),
    ) -> usize {
        vectorize::<T, L, _>(
            #[inline(always)]
            || {
                let (mut j, k) = (0, self.k);
                // Zeroed once per chunk: each block writes every entry it reads first, so
                // zeroing per block would only add a memset of all nine columns.
                let mut stack = OnStack::new();
                // A short call's operands asked for `AHEAD` blocks ahead (the first blocks' at
                // once): a call of a few thousand impacts, as a Monte Carlo run's blocks are,
                // is otherwise half over before the caches' own prefetchers find its streams.
                // A long one is left to them (the prefetches cost it 8 % more instructions).
                let streams = if v.rows() <= SHORT_CALL {
                    Streams::new(batch, v)
                } else {
                    Streams::none()
                };
                streams.ask(ch.start, AHEAD * L);
                while j + L <= ch.len {
                    streams.ask(ch.start + j + AHEAD * L, L);
                    // In columns on the stack if there are at most `ON_STACK` coordinates, else in
                    // the block's own.
                    let status = if d.m() <= ON_STACK {
                        stack
                            .work(d.m())
                            .run(d, k, batch, v, ch, j, admissible_tol, auto)
                    } else {
                        self.work().run(d, k, batch, v, ch, j, admissible_tol, auto)
                    };
                    let back = Flags::<T, L>::of(status).is(HANDBACK);
                    if back.any() {
                        // The block's streamed lines go before the impact's own stores.
                        fence();
                        for (l, b) in back.bools().into_iter().enumerate() {
                            if b {
                                one(ch, j + l);
                            }
                        }
                    }
                    j += L;
                }
                // Every streamed line written before the chunk counts as done.
                fence();
                j
            },
        )
    }
}

/// How many blocks ahead the particle kernel asks for its operands, in calls of at most
/// `SHORT_CALL` impacts (measured: docs/performance.md).
const AHEAD: usize = 4;
const SHORT_CALL: usize = 16_384;

impl<T: Real, const L: usize> Work<'_, T, L> {
    /// Solve impacts `ch.start + j ..` `+ L` in these columns, for `k` bilateral rows, and
    /// write them to the chunk, but for those whose status (returned, `Status` as `u8`) is
    /// [`HANDBACK`].
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn run<D: Dim>(
        &mut self,
        d: D,
        k: usize,
        batch: &Batch<'_, T>,
        v: &Operand<'_, T>,
        ch: &mut Chunk<'_, T>,
        j: usize,
        admissible_tol: T,
        auto: bool,
    ) -> [u8; L] {
        if !ch.stream {
            ch.write_ahead(j, L, d.m(), k);
        }
        let safe = self.load(d, batch, v, ch.start + j);
        let mut res = if k == 0 {
            self.free(d, safe)
        } else {
            self.one_row(d, safe, admissible_tol)
        };
        // Without bilateral rows `cond` is 1 (or 0 where flagged): never ill-conditioned.
        if auto && k > 0 {
            let ill = lanes!(l => needs_escalation(res.cond[l])).mask();
            let ok = Flags::<T, L>::of(res.status).is(Status::Ok as u8);
            res.status = Flags::<T, L>::of(res.status).set(ok & ill, HANDBACK).0;
        }
        // A solved lane with a result beyond the largest finite number is flagged `Overflow`
        // (`Row::finish`'s test; `v⁺` finite implies `Δv` finite).
        let scalars = [res.mu, res.lam, res.energy_error, res.cond];
        let fits = all_finite(&self.vp[..d.m()]) & all_finite(&scalars);
        let over = Flags::<T, L>::of(res.status).is(Status::Ok as u8) & !fits;
        if over.any() {
            self.overflowed(d, over, &mut res);
        }
        self.store(d, k, &res, ch, j);
        res.status
    }

    /// Flag the lanes `over` `Overflow`: `v` unchanged, everything else zero.
    #[cold]
    #[inline(never)]
    fn overflowed<D: Dim>(&mut self, d: D, over: Mask<L>, res: &mut ParticleResults<T, L>) {
        vectorize::<T, L, _>(
            #[inline(always)]
            || {
                let zero = [T::ZERO; L];
                for i in 0..d.m() {
                    self.vp[i] = select(over, self.v[i], self.vp[i]);
                    self.dv[i] = select(over, zero, self.dv[i]);
                }
                for x in [
                    &mut res.mu,
                    &mut res.lam,
                    &mut res.energy_error,
                    &mut res.cond,
                ] {
                    *x = select(over, zero, *x);
                }
                res.status = Flags::<T, L>::of(res.status)
                    .set(over, Status::Overflow as u8)
                    .0;
            },
        )
    }

    /// Gather impacts `start..start + L` into the lanes; which are in the safe range with
    /// positive masses.
    #[inline(always)]
    fn load<D: Dim>(
        &mut self,
        d: D,
        batch: &Batch<'_, T>,
        v: &Operand<'_, T>,
        start: usize,
    ) -> Mask<L> {
        let m = d.m();
        let mut e = [[T::ZERO; L]; 1];
        load(1, &batch.restitution, start, &mut e);
        self.e = e[0];
        load(m, v, start, self.v);
        load(m, &batch.normal, start, self.n);
        load(m, batch.mass.operand(), start, self.mass);
        if let Some(g) = &batch.bilateral {
            load(m, g, start, self.g);
        }
        let mut range = Range::new();
        range.add(&self.v[..m]);
        range.add(&self.n[..m]);
        // A mass that is not positive makes the lane unsafe: the per-impact path says
        // `BadMass`.
        range.add_positive(&self.mass[..m]);
        if batch.bilateral.is_some() {
            range.add(&self.g[..m]);
        }
        // Every entry zero or of magnitude in `[2^-SAFE_EXP, 2^SAFE_EXP]` (an infinity is
        // not: it is the largest magnitude), as `driver::paths::safe_range`; `e` finite.
        let (bottom, top) = (T::ONE.ldexp(-T::SAFE_EXP), T::ONE.ldexp(T::SAFE_EXP));
        let finite = eq(sub(self.e, self.e), [T::ZERO; L]);
        finite & range.within(bottom, top)
    }

    /// No bilateral rows (`Reflect::point_masses_free`, then `apply` with `k = 0`).
    #[inline(always)]
    fn free<D: Dim>(&mut self, d: D, safe: Mask<L>) -> ParticleResults<T, L> {
        let m = d.m();
        let (v, n, mass) = (&self.v[..m], &self.n[..m], &self.mass[..m]);
        let rinv = &mut self.rinv[..m];
        reciprocals(mass, rinv);
        for ((d, n), r) in self.dir[..m].iter_mut().zip(n).zip(&*rinv) {
            *d = mul(*n, *r);
        }
        let dir = &self.dir[..m];
        let r2: [T; L] = dot(m, n, dir);
        let uu = dot3(m, mass, v, v);
        let nv: [T; L] = dot2(m, n, v);
        // The first that applies of: not safe or a bad mass (handed back), `r²` out of
        // range (handed back), separating; else solved. Lowest precedence first, as
        // whole-vector selects.
        let status = Flags::<T, L>::new(Status::Ok)
            .set(!gt([T::ZERO; L], nv), Status::Separating as u8)
            .set(!in_range(r2), HANDBACK)
            .set(!safe, HANDBACK);
        let (ok, zero) = (status.is(Status::Ok as u8), [T::ZERO; L]);
        // a = n·v, γ = 1, β = 0; M W n = n. (`μ` zeroed in the flagged lanes at the end: a
        // division masked by the status would wait for the status.)
        let mu = div(lanes!(l => (T::ONE + self.e[l]) * nv[l]), r2);
        let gamma = [T::ONE; L];
        let dt = jump(
            v,
            dir,
            n,
            &mu,
            &gamma,
            None,
            ok,
            &mut self.dv[..m],
            &mut self.vp[..m],
        );
        ParticleResults {
            mu: select(ok, mu, zero),
            lam: zero,
            energy_error: select(ok, energy_error_head_on(dt, mu, uu, self.e, nv), zero),
            cond: select(ok, [T::ONE; L], zero),
            status: status.0,
        }
    }

    /// One bilateral row `g` (`Reflect::point_masses_one_row`, `admissible`, then `apply`
    /// with `k = 1`).
    #[inline(always)]
    fn one_row<D: Dim>(&mut self, d: D, safe: Mask<L>, admissible_tol: T) -> ParticleResults<T, L> {
        let m = d.m();
        let (v, n, mass, g) = (&self.v[..m], &self.n[..m], &self.mass[..m], &self.g[..m]);
        let (gg, nn, pp, c) = one_row_geometry(
            n,
            mass,
            g,
            &mut self.rinv[..m],
            &mut self.mdir[..m],
            &mut self.dir[..m],
        );
        let (dir, mdir) = (&self.dir[..m], &self.mdir[..m]);
        let tol = rank_tol::<T>();
        let cn = sqrt(gg);
        let kappa = sqrt(div(nn, pp));
        // admissible: 2T = vᵀMv, |G v| against ‖L⁻¹gᵀ‖ ‖Lᵀv‖.
        let uu = dot3(m, mass, v, v);
        let gv: [T; L] = dot(m, g, v);
        let unorm = sqrt(uu);
        let inadmissible = gt(abs(gv), mul(mul([admissible_tol; L], cn), unorm));
        let nv: [T; L] = dot2(m, n, v);
        let a1_r: [T; L] = {
            let mv: [T; L] = dot(m, mdir, v);
            lanes!(l => mv[l] + (T::ZERO + c[l] * gv[l]))
        };
        let uur: [T; L] = lanes!(l => uu[l] * pp[l]);
        let (a_r, gamma, b) = reflection_size(&a1_r, &nv, &uur);
        let beta_r: [T; L] = lanes!(l => b[l] * pp[l]);
        // The first that applies of: not safe or a bad mass, `‖g‖²`/`‖n‖²` out of range,
        // degenerate, `r²` out of range, inadmissible, separating; else solved.
        let status = Flags::<T, L>::new(Status::Ok)
            .set(!gt([T::ZERO; L], nv), Status::Separating as u8)
            .set(inadmissible, Status::Inadmissible as u8)
            .set(!in_range(pp), HANDBACK)
            .set(!gt(pp, mul([tol * tol; L], nn)), Status::Degenerate as u8)
            .set(!(in_range(gg) & in_range(nn)), HANDBACK)
            .set(!safe, HANDBACK);
        let (ok, zero) = (status.is(Status::Ok as u8), [T::ZERO; L]);
        let mu = div(lanes!(l => (T::ONE + self.e[l]) * a_r[l]), pp);
        let acc = jump(
            v,
            dir,
            mdir,
            &mu,
            &gamma,
            Some(&beta_r),
            ok,
            &mut self.dv[..m],
            &mut self.vp[..m],
        );
        let energy_error = energy_error(acc, mu, gamma, beta_r, a1_r, uu, self.e, nv);
        ParticleResults {
            mu: select(ok, mu, zero),
            lam: select(ok, lanes!(l => -mu[l] * c[l]), zero),
            energy_error: select(ok, energy_error, zero),
            cond: select(ok, kappa, zero),
            status: status.0,
        }
    }

    /// Write impacts `j..j + L` of the chunk: a solved impact's results, or a flagged one
    /// (`v` unchanged, everything else zero), as `Row::store` — as `free` and `one_row` left
    /// them (see [`jump`]). Whole columns at a time; the lanes handed back get values the
    /// per-impact path then writes over.
    #[inline(always)]
    fn store<D: Dim>(
        &mut self,
        d: D,
        k: usize,
        res: &ParticleResults<T, L>,
        ch: &mut Chunk<'_, T>,
        j: usize,
    ) {
        let lam = if k == 1 {
            std::slice::from_ref(&res.lam)
        } else {
            &[]
        };
        let out = BlockResults {
            v: self.vp,
            dv: self.dv,
            lam,
            mu: &res.mu,
            status: &res.status,
            energy_error: &res.energy_error,
            cond: &res.cond,
        };
        ch.store_block(j, d.m(), &out, ch.stream);
    }
}
