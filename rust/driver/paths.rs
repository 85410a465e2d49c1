//! The four paths a batch can take, one arithmetic: point masses with no or one bilateral row
//! straight from the batch (`run_points`), operands shared by the batch factored once
//! (`run_broadcast`), per-impact dense masses (and point masses with more rows) in
//! batch-major blocks (`run_dense`), and the general per-impact path (`run`), which loads and
//! scales each impact (and takes the blocks' tails and hand-backs).

use crate::api::{Batch, Error, Mass, Operand, Options, OutcomeMut, Precision, Status};
use crate::kernels::broadcast::{BroadcastBlock, Shared};
use crate::kernels::dense::DenseBlock;
use crate::kernels::points::ParticleBlock;
use crate::kernels::Chunk;
use crate::scalar::kkt::Kkt;
use crate::scalar::loaded::{Applied, Loaded, View};
use crate::scalar::real::Real;
use crate::scalar::reflect::Reflect;
use crate::scalar::schur::Schur;
use crate::simd::lanes::HANDBACK;

use super::escalation::Escalation;
use super::row::Row;
use super::threads::{cost_ns, drive, Plan};
use super::Storage;

/// A per-impact solver with its own scratch space.
pub trait Kernel<C: Real>: Send + 'static {
    fn new(m: usize, k: usize) -> Self;
    /// Solve the loaded impact: on `Ok`, `x.out` holds the results in the loaded (scaled)
    /// units, the energy error measured on them rounded to the storage type `S`.
    fn solve<S: Real>(&mut self, x: &mut Loaded<C>, admissible_tol: C) -> Status;
}

impl<C: Real> Kernel<C> for Reflect<C> {
    fn new(m: usize, k: usize) -> Self {
        Reflect::new(m, k)
    }
    fn solve<S: Real>(&mut self, x: &mut Loaded<C>, tol: C) -> Status {
        Reflect::solve::<S>(self, x, tol)
    }
}

impl<C: Real + nalgebra::RealField> Kernel<C> for Schur<C> {
    fn new(m: usize, k: usize) -> Self {
        Schur::new(m, k)
    }
    fn solve<S: Real>(&mut self, x: &mut Loaded<C>, tol: C) -> Status {
        let s = Schur::solve(self, x, tol);
        if s == Status::Ok {
            x.out.energy_error = x.energy_error::<S>();
        }
        s
    }
}

impl<C: Real + nalgebra::RealField> Kernel<C> for Kkt<C> {
    fn new(m: usize, k: usize) -> Self {
        Kkt::new(m, k)
    }
    fn solve<S: Real>(&mut self, x: &mut Loaded<C>, tol: C) -> Status {
        let s = Kkt::solve(self, x, tol);
        if s == Status::Ok {
            x.out.energy_error = x.energy_error::<S>();
        }
        s
    }
}

/// The reflection method, the same for every storage type: the broadcast, particle, dense
/// or general path in working precision, or the general path in twice the precision.
pub(super) fn run_reflect<S: Storage, const L: usize>(
    batch: &Batch<'_, S>,
    v: &Operand<'_, S>,
    opts: &Options,
    n: usize,
    out: OutcomeMut<'_, S>,
) -> Result<(), Error> {
    match opts.precision {
        Precision::Working if broadcast(batch, n) => run_broadcast::<S, L>(batch, v, opts, n, out),
        Precision::Working if points(batch) => run_points::<S, L>(batch, v, opts, n, out),
        Precision::Working if blocked(batch) => run_dense::<S, L>(batch, v, opts, n, out),
        Precision::Working => run::<S, S, Reflect<S>>(batch, v, opts, n, out),
        Precision::Extended => run::<S, S::Extended, Reflect<S::Extended>>(batch, v, opts, n, out),
    }
}

/// `M`, `G` and `n` shared by a batch of several impacts: factor them once.
pub(super) fn broadcast<S>(batch: &Batch<'_, S>, n: usize) -> bool {
    n > 1
        && batch.mass.operand().is_shared()
        && batch.normal.is_shared()
        && batch.bilateral.as_ref().is_none_or(|g| g.is_shared())
}

/// Point masses with no or one bilateral row, per impact: the fast path applies.
pub(super) fn points<S>(batch: &Batch<'_, S>) -> bool {
    matches!(batch.mass, Mass::Diagonal(_)) && batch.k <= 1
}

/// Per-impact operands the batch-major general kernel ([`crate::kernels::dense`]) takes: a dense
/// `M`, or point masses with more bilateral rows than [`points`] takes.
pub(super) fn blocked<S>(batch: &Batch<'_, S>) -> bool {
    matches!(batch.mass, Mass::Dense(_)) || batch.k >= 2
}

/// Per-worker state: the loaded impact, the kernel's scratch, a result row, and (for
/// `Method::Auto`) the twice-precision kernel that redoes ill-conditioned impacts.
pub(super) struct Worker<S: Storage, C, K> {
    x: Loaded<C>,
    kernel: K,
    row: Row<S>,
    escalation: Escalation<S::Extended>,
}

pub(super) fn run<S: Storage, C: Real, K: Kernel<C>>(
    batch: &Batch<'_, S>,
    v: &Operand<'_, S>,
    opts: &Options,
    n: usize,
    out: OutcomeMut<'_, S>,
) -> Result<(), Error> {
    let plan = Plan::<S>::new(batch, opts, n);
    let (m, k, dense, auto) = (plan.m, plan.k, plan.dense, plan.auto);
    let tol_s = plan.tol;
    let tol = C::from_f64(tol_s.to_f64());
    let work = |mut ch: Chunk<'_, S>, w: &mut Worker<S, C, K>| {
        for j in 0..ch.len {
            let i = ch.start + j;
            one(batch, v, i, &mut w.x, &mut w.kernel, &mut w.row, tol);
            w.escalation.redo(batch, v, i, &mut w.row, tol_s.to_f64());
            w.row.store(&mut ch, j);
        }
    };
    let init = || Worker {
        x: Loaded::<C>::new(m, k, dense),
        kernel: K::new(m, k),
        row: Row::new(m, k),
        escalation: Escalation::new(auto),
    };
    let twice = C::EPSILON.to_f64() < S::EPSILON.to_f64();
    drive(&plan, cost_ns(m, k, dense, false, twice), out, init, work)
}

/// Load, solve and scale back impact `i` through the per-impact path into `row`.
#[inline]
pub(super) fn one<S: Real, C: Real, K: Kernel<C>>(
    batch: &Batch<'_, S>,
    v: &Operand<'_, S>,
    i: usize,
    x: &mut Loaded<C>,
    kernel: &mut K,
    row: &mut Row<S>,
    tol: C,
) {
    let vi = v.row(i);
    let mass = batch.mass.operand().row(i);
    let g = batch.bilateral.as_ref().map(|g| g.row(i));
    let e = batch.restitution.row(i)[0];
    let status = match x.load(vi, batch.normal.row(i), mass, g, e) {
        Err(s) => s,
        Ok(()) => kernel.solve::<S>(x, tol),
    };
    row.finish(x, vi, status);
}

/// Every entry zero or of magnitude in [2^-200, 2^200] (f64; [2^-24, 2^24] for f32), so
/// finite: then no product of a few of them can over- or underflow, and computing in the
/// input's own units gives the same bits as the scaled general path.
#[inline(always)]
pub(crate) fn safe_range<S: Real>(x: &[S]) -> bool {
    let lo = S::ONE.ldexp(-S::SAFE_EXP);
    let hi = S::ONE.ldexp(S::SAFE_EXP);
    let mut ok = true;
    for &xi in x {
        let a = xi.abs();
        ok &= ((a >= lo) & (a <= hi)) | (a == S::ZERO);
    }
    ok
}

/// A chunk in blocks of `L` impacts (if `blocks`): `block(ch, j)` solves impacts `j..j + L`
/// and returns their statuses, [`HANDBACK`] for those it leaves; `one(ch, j)` solves impact
/// `j` alone — the handed-back ones and the chunk's tail.
pub(super) fn in_blocks<S, const L: usize>(
    ch: &mut Chunk<'_, S>,
    blocks: bool,
    mut block: impl FnMut(&mut Chunk<'_, S>, usize) -> [u8; L],
    mut one: impl FnMut(&mut Chunk<'_, S>, usize),
) {
    let mut j = 0;
    while blocks && j + L <= ch.len {
        let status = block(ch, j);
        for (l, &s) in status.iter().enumerate() {
            if s == HANDBACK {
                one(ch, j + l);
            }
        }
        j += L;
    }
    for j in j..ch.len {
        one(ch, j);
    }
}

/// The particle path: point masses, no or one bilateral row, per-impact operands. Blocks
/// of `L` impacts go through the batch-major kernel ([`crate::kernels::points`]); the impacts it
/// hands back, and a chunk's tail, are solved one by one: straight from the batch (no
/// copy, no scaling) when in a safe range, else through the general path. The same bits
/// either way. Bandwidth-bound for cheap scenes.
pub(super) fn run_points<S: Storage, const L: usize>(
    batch: &Batch<'_, S>,
    v: &Operand<'_, S>,
    opts: &Options,
    n: usize,
    out: OutcomeMut<'_, S>,
) -> Result<(), Error> {
    let plan = Plan::<S>::new(batch, opts, n);
    let (m, k, auto, tol) = (plan.m, plan.k, plan.auto, plan.tol);
    // The block's scratch is made when a chunk first holds a whole block (not for the
    // impact or few of a small call).
    let work = |mut ch: Chunk<'_, S>, (block, st): &mut (Option<ParticleBlock<S, L>>, Point<S>)| {
        let mut one = |ch: &mut Chunk<'_, S>, j: usize| {
            st.solve(batch, v, ch.start + j, tol);
            st.row.store(ch, j);
        };
        let mut j = 0;
        if ch.len >= L {
            let block = block.get_or_insert_with(|| ParticleBlock::new(m, k));
            j = block.run_chunk(batch, v, &mut ch, tol, auto, &mut one);
        }
        for j in j..ch.len {
            one(&mut ch, j);
        }
    };
    let init = || (None, Point::new(m, k, auto));
    drive(&plan, cost_ns(m, k, false, true, false), out, init, work)
}

/// The dense path: per-impact dense `M` or point masses with two bilateral rows or more
/// (and `G`, `n`). Blocks of `L` impacts go through the batch-major kernel
/// ([`crate::kernels::dense`]); the impacts it hands back, and a chunk's tail, are solved
/// one by one through the general path. The same bits either way.
pub(super) fn run_dense<S: Storage, const L: usize>(
    batch: &Batch<'_, S>,
    v: &Operand<'_, S>,
    opts: &Options,
    n: usize,
    out: OutcomeMut<'_, S>,
) -> Result<(), Error> {
    let plan = Plan::<S>::new(batch, opts, n);
    let (m, k, dense, auto, tol) = (plan.m, plan.k, plan.dense, plan.auto, plan.tol);
    type State<S, const L: usize> = (Option<DenseBlock<S, L>>, Worker<S, S, Reflect<S>>);
    let work = |mut ch: Chunk<'_, S>, (block, w): &mut State<S, L>| {
        in_blocks(
            &mut ch,
            true,
            |ch, j| {
                let block = block.get_or_insert_with(|| DenseBlock::new(m, k, dense));
                block.run(batch, v, ch, j, tol, auto)
            },
            |ch, j| {
                let i = ch.start + j;
                one(batch, v, i, &mut w.x, &mut w.kernel, &mut w.row, tol);
                w.escalation.redo(batch, v, i, &mut w.row, tol.to_f64());
                w.row.store(ch, j);
            },
        );
    };
    let init = || {
        let worker = Worker {
            x: Loaded::<S>::new(m, k, dense),
            kernel: Reflect::new(m, k),
            row: Row::new(m, k),
            escalation: Escalation::new(auto),
        };
        (None, worker)
    };
    drive(&plan, cost_ns(m, k, dense, true, false), out, init, work)
}

/// The particle path one impact at a time.
pub(super) struct Point<S: Storage> {
    /// The general path, made on first use (for impacts out of the safe range).
    general: Option<(Loaded<S>, Reflect<S>)>,
    fast: Reflect<S>,
    res: Applied<S>,
    row: Row<S>,
    escalation: Escalation<S::Extended>,
}

impl<S: Storage> Point<S> {
    pub(super) fn new(m: usize, k: usize, auto: bool) -> Self {
        Point {
            general: None,
            fast: Reflect::new(m, k),
            res: Applied::new(m, k),
            row: Row::new(m, k),
            escalation: Escalation::new(auto),
        }
    }

    /// The last impact's results.
    pub(super) fn row(&self) -> &Row<S> {
        &self.row
    }

    /// Solve impact `i` into `self.row`.
    pub(super) fn solve(&mut self, batch: &Batch<'_, S>, v: &Operand<'_, S>, i: usize, tol: S) {
        let (m, k) = (batch.m, batch.k);
        let vi = v.row(i);
        let ni = batch.normal.row(i);
        let mi = batch.mass.operand().row(i);
        let gi = batch.bilateral.as_ref().map_or(&[][..], |g| g.row(i));
        let e = batch.restitution.row(i)[0];
        let view = View {
            n: ni,
            mass: mi,
            g: gi,
            dense: false,
        };
        let fast =
            e.is_finite() && safe_range(vi) && safe_range(ni) && safe_range(mi) && safe_range(gi);
        let geometry = if fast {
            self.fast.point_geometry(&view)
        } else {
            None
        };
        match geometry {
            Some(Ok(())) => {
                let status = self.fast.apply::<S>(&view, vi, e, tol, &mut self.res);
                self.row.finish_unscaled(&self.res, vi, status);
            }
            Some(Err(s)) => self.row.flagged(vi, s),
            None => {
                let (x, kernel) = self
                    .general
                    .get_or_insert_with(|| (Loaded::new(m, k, false), Reflect::new(m, k)));
                one(batch, v, i, x, kernel, &mut self.row, tol);
            }
        }
        self.escalation
            .redo(batch, v, i, &mut self.row, tol.to_f64());
    }
}

/// The broadcast path (see [`crate::kernels::broadcast`]): blocks of `L` velocities
/// batch-major, the impacts handed back and a chunk's tail one by one; the same bits either
/// way.
pub(super) fn run_broadcast<S: Storage, const L: usize>(
    batch: &Batch<'_, S>,
    v: &Operand<'_, S>,
    opts: &Options,
    n: usize,
    out: OutcomeMut<'_, S>,
) -> Result<(), Error> {
    let plan = Plan::<S>::new(batch, opts, n);
    let (m, k, dense, auto, tol) = (plan.m, plan.k, plan.dense, plan.auto, plan.tol);
    let shared = Shared::<S>::new(
        m,
        k,
        dense,
        batch.mass.operand().row(0),
        batch.bilateral.as_ref().map(|g| g.row(0)),
        batch.normal.row(0),
    );
    let blocks = shared.blocks(auto);
    // A shared geometry too ill-conditioned for the working precision: every solved impact
    // is solved again in twice the precision (`Escalation::redo`), against the geometry factored
    // once in that precision — the same arithmetic as factoring it again per impact.
    let twice_shared = (auto && shared.escalates()).then(|| {
        Shared::<S::Extended>::new(
            m,
            k,
            dense,
            batch.mass.operand().row(0),
            batch.bilateral.as_ref().map(|g| g.row(0)),
            batch.normal.row(0),
        )
    });
    let tol_twice = <S::Extended as Real>::from_f64(tol.to_f64());
    type State<S, const L: usize> = (
        Option<BroadcastBlock<S, L>>,
        Loaded<S>,
        Row<S>,
        Escalation<<S as Storage>::Extended>,
    );
    let work = |mut ch: Chunk<'_, S>, state: &mut State<S, L>| {
        let (block, x, row, escalation) = state;
        // Escalating against `twice_shared`: first every impact in the working precision
        // (in blocks), then those solved there again in twice the precision.
        let second = twice_shared.is_some();
        let mut one = |ch: &mut Chunk<'_, S>, j: usize| {
            let i = ch.start + j;
            let vi = v.row(i);
            let status = shared.solve(vi, batch.restitution.row(i)[0], tol, x);
            row.finish(x, vi, status);
            if !second {
                escalation.redo(batch, v, i, row, tol.to_f64());
            }
            row.store(ch, j);
        };
        let mut j = 0;
        if (blocks || second) && ch.len >= L {
            let block = block.get_or_insert_with(|| BroadcastBlock::new(m, k));
            j = shared.run_chunk(block, v, &batch.restitution, &mut ch, tol, &mut one);
        }
        for j in j..ch.len {
            one(&mut ch, j);
        }
        // The kernel made only where the second pass runs.
        let twice =
            (twice_shared.as_ref()).and_then(|ws| Some((ws, escalation.kernel(m, k, dense)?)));
        if let Some((ws, w)) = twice {
            for j in 0..ch.len {
                let status = ch.status[j];
                // Solved (all with the shared, too large estimate), or lost digits `W` keeps.
                let again = status == Status::Ok as u8
                    || status == Status::Underflow as u8
                        && Escalation::<S::Extended>::wants::<S>(Status::Underflow, S::ZERO);
                if again {
                    let i = ch.start + j;
                    let vi = v.row(i);
                    let e = batch.restitution.row(i)[0];
                    let status = ws.solve(vi, e, tol_twice, &mut w.x);
                    row.finish(&w.x, vi, status);
                    row.store(&mut ch, j);
                }
            }
        }
    };
    let init = || {
        (
            None,
            Loaded::<S>::new(m, k, dense),
            Row::new(m, k),
            Escalation::new(auto),
        )
    };
    // The geometry factored once, an impact costs what a particle's does.
    drive(&plan, cost_ns(m, 0, false, true, false), out, init, work)
}
