//! The batch driver: splits a batch into chunks, gives every worker its own scratch space
//! (allocated once per worker, never per impact), runs the chosen kernel on each impact and
//! writes the results out, by the path the batch takes (`paths`).
//! `Method::Auto` re-solves ill-conditioned impacts in twice the precision (`Escalation::redo`).
//! Every impact is computed independently, so the results are the same bits whatever the
//! thread count, chunking, or batch it came in.

mod escalation;
mod map;
mod paths;
mod row;
mod single;
mod threads;

pub use map::impact_map;
pub(crate) use paths::safe_range;
pub use single::Single;
pub use threads::after_fork_in_child;
pub(crate) use threads::with_threads;

use crate::api::{Batch, Error, Method, Operand, Options, Outcome, OutcomeMut, Outputs, Precision};
use crate::memory::{self, Pooled};
use crate::scalar::dd::DoubleDouble;
use crate::scalar::kkt::Kkt;
use crate::scalar::real::Real;
use crate::scalar::schur::Schur;
use crate::simd::isa::{cpu_level, lanes_at};
use crate::simd::level::{self, Level};

use paths::{run, run_reflect};

/// Solve a batch of impacts. `v` holds the pre-impact velocities (rows of `m`).
pub fn solve<S: Storage>(
    batch: &Batch<'_, S>,
    v: &Operand<'_, S>,
    opts: &Options,
) -> Result<Outcome<S>, Error> {
    let n = batch.count(v)?;
    let mut out = allocate::<S>(n, batch.m, batch.k, &opts.outputs);
    S::dispatch(batch, v, opts, n, out.as_mut())?;
    Ok(out)
}

/// As [`solve`], writing into the caller's buffers (reused across calls, they spare the
/// page faults of fresh memory). Buffers of outputs not asked for must be empty.
pub fn solve_into<S: Storage>(
    batch: &Batch<'_, S>,
    v: &Operand<'_, S>,
    opts: &Options,
    out: OutcomeMut<'_, S>,
) -> Result<(), Error> {
    let n = batch.count(v)?;
    out.check(n, batch.m, batch.k, &opts.outputs)?;
    S::dispatch(batch, v, opts, n, out)
}

/// The compute types a storage type may use, by precision.
pub trait Storage: Real + nalgebra::RealField + Pooled {
    /// Twice the precision: double-double for f64, f64 for f32.
    type Extended: Real;
    fn dispatch(
        batch: &Batch<'_, Self>,
        v: &Operand<'_, Self>,
        opts: &Options,
        n: usize,
        out: OutcomeMut<'_, Self>,
    ) -> Result<(), Error>;
}

impl Storage for f64 {
    type Extended = DoubleDouble;
    fn dispatch(
        batch: &Batch<'_, f64>,
        v: &Operand<'_, f64>,
        opts: &Options,
        n: usize,
        out: OutcomeMut<'_, f64>,
    ) -> Result<(), Error> {
        match (opts.method, opts.precision) {
            (Method::Auto | Method::Reflect, _) => match level(opts)? {
                Level::Avx512 => {
                    run_reflect::<f64, { lanes_at::<f64>(Level::Avx512) }>(batch, v, opts, n, out)
                }
                Level::Avx2 => {
                    run_reflect::<f64, { lanes_at::<f64>(Level::Avx2) }>(batch, v, opts, n, out)
                }
                Level::Portable => {
                    run_reflect::<f64, { lanes_at::<f64>(Level::Portable) }>(batch, v, opts, n, out)
                }
            },
            (Method::Schur, Precision::Working) => {
                run::<f64, f64, Schur<f64>>(batch, v, opts, n, out)
            }
            (Method::Kkt, Precision::Working) => run::<f64, f64, Kkt<f64>>(batch, v, opts, n, out),
            (m, _) => Err(Error::Unsupported(format!(
                "precision='extended' for float64 is double-double arithmetic, available for \
                 method='reflect' only (got {m:?})"
            ))),
        }
    }
}

impl Storage for f32 {
    type Extended = f64;
    fn dispatch(
        batch: &Batch<'_, f32>,
        v: &Operand<'_, f32>,
        opts: &Options,
        n: usize,
        out: OutcomeMut<'_, f32>,
    ) -> Result<(), Error> {
        match (opts.method, opts.precision) {
            (Method::Auto | Method::Reflect, _) => match level(opts)? {
                Level::Avx512 => {
                    run_reflect::<f32, { lanes_at::<f32>(Level::Avx512) }>(batch, v, opts, n, out)
                }
                Level::Avx2 => {
                    run_reflect::<f32, { lanes_at::<f32>(Level::Avx2) }>(batch, v, opts, n, out)
                }
                Level::Portable => {
                    run_reflect::<f32, { lanes_at::<f32>(Level::Portable) }>(batch, v, opts, n, out)
                }
            },
            (Method::Schur, Precision::Working) => {
                run::<f32, f32, Schur<f32>>(batch, v, opts, n, out)
            }
            (Method::Schur, Precision::Extended) => {
                run::<f32, f64, Schur<f64>>(batch, v, opts, n, out)
            }
            (Method::Kkt, Precision::Working) => run::<f32, f32, Kkt<f32>>(batch, v, opts, n, out),
            (Method::Kkt, Precision::Extended) => run::<f32, f64, Kkt<f64>>(batch, v, opts, n, out),
        }
    }
}

/// The level a batch's kernels run at: the one asked for, if this CPU runs it, else the
/// process's.
fn level(opts: &Options) -> Result<Level, Error> {
    match opts.simd {
        Some(l) if l <= cpu_level() && Level::built().contains(&l) => Ok(l),
        Some(l) => Err(Error::Unsupported(format!(
            "SIMD level {} asked for: this CPU runs up to {}",
            l.name(),
            cpu_level().name()
        ))),
        None => level::active().map_err(Error::Unsupported),
    }
}

fn allocate<S: Real + Pooled>(n: usize, m: usize, k: usize, want: &Outputs) -> Outcome<S> {
    let opt = |on: bool, len: usize| {
        if on {
            memory::take(len)
        } else {
            Default::default()
        }
    };
    Outcome {
        v: memory::take(n * m),
        dv: opt(want.dv, n * m),
        mu: memory::take(n),
        lam: opt(want.lam, n * k),
        status: memory::take(n),
        energy_error: opt(want.energy_error, n),
        cond: opt(want.cond, n),
    }
}
