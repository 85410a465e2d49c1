//! Where a batch runs: its outputs cut into chunks of whole lines, the chunks spread over the
//! threads (or kept on the calling one when the work is small), a worker's scratch made once
//! per worker and kept for the next small call on the same thread.

use std::any::{Any, TypeId};
use std::cell::RefCell;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

use rayon::prelude::*;

use crate::api::{Batch, Error, Mass, Method, Options, OutcomeMut, Precision};
use crate::kernels::{Chunk, STREAM_BYTES};
use crate::scalar::real::Real;

/// Set in a forked child (rayon's pool does not survive `fork`): run serially there.
pub(super) static FORKED: AtomicBool = AtomicBool::new(false);

/// Call in the child after `fork()`; later calls in that process run on one thread.
pub fn after_fork_in_child() {
    FORKED.store(true, Ordering::SeqCst);
}

pub(super) fn pool(threads: usize) -> Result<Arc<rayon::ThreadPool>, Error> {
    static POOLS: OnceLock<Mutex<HashMap<usize, Arc<rayon::ThreadPool>>>> = OnceLock::new();
    let mut pools = POOLS
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|p| p.into_inner());
    if let Some(p) = pools.get(&threads) {
        return Ok(p.clone());
    }
    let p = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::Unsupported(format!("could not start {threads} threads: {e}")))?;
    let p = Arc::new(p);
    pools.insert(threads, p.clone());
    Ok(p)
}

/// Run `f` on the requested number of threads (0: rayon's default; 1 or a forked child:
/// the calling thread).
pub(crate) fn with_threads<R: Send>(
    threads: usize,
    f: impl FnOnce(bool) -> R + Send,
) -> Result<R, Error> {
    if threads == 1 || FORKED.load(Ordering::Relaxed) {
        Ok(f(false))
    } else if threads == 0 {
        Ok(f(true))
    } else {
        Ok(pool(threads)?.install(|| f(true)))
    }
}

pub(super) fn chunks<S>(
    out: OutcomeMut<'_, S>,
    n: usize,
    m: usize,
    k: usize,
    size: usize,
) -> Vec<Chunk<'_, S>> {
    let mut res = Vec::with_capacity(n.div_ceil(size.max(1)));
    let OutcomeMut {
        mut v,
        mut dv,
        mut mu,
        mut lam,
        status: mut st,
        energy_error: mut en,
        cond: mut co,
    } = out;
    let entries = v.len() + dv.len() + mu.len() + lam.len() + en.len() + co.len();
    // Every chunk of a whole number of lines (`chunk_size`): each starts on a line if the
    // batch does.
    let on_lines = [&v, &dv, &mu, &lam, &en, &co]
        .iter()
        .all(|x| (x.as_ptr() as usize).is_multiple_of(64) || x.is_empty());
    let stream = on_lines && entries * std::mem::size_of::<S>() + st.len() >= STREAM_BYTES;
    let mut start = 0;
    while start < n {
        let len = size.min(n - start);
        macro_rules! take {
            ($s:ident, $w:expr) => {{
                // An output not asked for is empty and stays empty in every chunk.
                let cut = if $s.is_empty() { 0 } else { len * $w };
                let (a, b) = std::mem::take(&mut $s).split_at_mut(cut);
                $s = b;
                a
            }};
        }
        res.push(Chunk {
            start,
            len,
            v: take!(v, m),
            dv: take!(dv, m),
            mu: take!(mu, 1),
            lam: take!(lam, k),
            status: take!(st, 1),
            energy_error: take!(en, 1),
            cond: take!(co, 1),
            stream,
        });
        start += len;
    }
    res
}

/// What every path settles before its loop: the batch's shape, how its workers are made
/// (`dense`, `auto`) and the options the loop reads.
pub(super) struct Plan<S> {
    pub(super) n: usize,
    pub(super) m: usize,
    pub(super) k: usize,
    /// A dense `M` (else point masses).
    pub(super) dense: bool,
    /// `Method::Auto` in the working precision: ill-conditioned impacts are escalated.
    pub(super) auto: bool,
    pub(super) threads: usize,
    /// The admissibility tolerance in the storage type.
    pub(super) tol: S,
}

impl<S: Real> Plan<S> {
    pub(super) fn new(batch: &Batch<'_, S>, opts: &Options, n: usize) -> Self {
        Plan {
            n,
            m: batch.m,
            k: batch.k,
            dense: matches!(batch.mass, Mass::Dense(_)),
            auto: opts.method == Method::Auto && opts.precision == Precision::Working,
            threads: opts.threads,
            tol: S::from_f64(if opts.admissible_tol.is_nan() {
                S::EPSILON.to_f64().sqrt()
            } else {
                opts.admissible_tol
            }),
        }
    }
}

impl<S> Plan<S> {
    /// What a worker's `init` depends on beside `m`, `k` and its type: the cache key of
    /// [`SPARE`].
    fn worker_key(&self) -> [usize; 3] {
        [
            self.m,
            self.k,
            usize::from(self.dense) | usize::from(self.auto) << 1,
        ]
    }
}

/// Allocate the outputs' chunks and run `work` over them, each worker with its own state
/// from `init`: across the pool, or on the calling thread (one thread, one chunk, or a
/// forked child). A call of a few impacts on the calling thread takes its worker from, and
/// gives it back to, [`SPARE`]: making one (a few dozen small vectors) would cost more
/// than solving them. `cost`: about how long one impact takes, in nanoseconds
/// ([`cost_ns`]); a batch of less than [`PARALLEL_NS`] of work stays on the calling thread.
pub(super) fn drive<S: Send + Copy + Default, W: 'static>(
    plan: &Plan<S>,
    cost: usize,
    out: OutcomeMut<'_, S>,
    init: impl Fn() -> W + Sync + Send,
    work: impl Fn(Chunk<'_, S>, &mut W) + Sync + Send,
) -> Result<(), Error> {
    let (n, m, k) = (plan.n, plan.m, plan.k);
    let threads = if n.saturating_mul(cost) < PARALLEL_NS {
        1
    } else {
        plan.threads
    };
    let size = chunk_size(n, m, cost);
    let worker = plan.worker_key();
    with_threads(threads, |parallel| {
        let list = chunks(out, n, m, k, size);
        if parallel && list.len() > 1 {
            list.into_par_iter()
                .for_each_init(init, |w, ch| work(ch, w));
        } else {
            let key = (n <= FEW).then(|| (TypeId::of::<W>(), worker));
            // Boxed, so that a spare worker is not moved in and out of its box (kilobytes of
            // scratch copied twice a call, a malloc and a free).
            let mut w = key.and_then(spare_take).unwrap_or_else(|| Box::new(init()));
            for ch in list {
                work(ch, &mut w);
            }
            if let Some(key) = key {
                spare_give(key, w);
            }
        }
    })
}

/// Calls of at most this many impacts reuse a spare worker.
pub(super) const FEW: usize = 16;

pub(super) type SpareKey = (TypeId, [usize; 3]);

thread_local! {
    /// Workers of small calls on this thread, for the next small call of the same kind
    /// (a worker's state is all scratch, overwritten by every impact it solves).
    static SPARE: RefCell<Vec<(SpareKey, Box<dyn Any>)>> = const { RefCell::new(Vec::new()) };
}

pub(super) fn spare_take<W: 'static>(key: SpareKey) -> Option<Box<W>> {
    SPARE
        .try_with(|s| {
            let mut s = s.try_borrow_mut().ok()?;
            let i = s.iter().position(|(k, _)| *k == key)?;
            s.swap_remove(i).1.downcast::<W>().ok()
        })
        .ok()
        .flatten()
}

pub(super) fn spare_give<W: 'static>(key: SpareKey, w: Box<W>) {
    let _ = SPARE.try_with(|s| {
        if let Ok(mut s) = s.try_borrow_mut() {
            if s.len() >= 4 {
                s.remove(0);
            }
            s.push((key, w));
        }
    });
}

/// Less work than this (ns, single thread, as [`cost_ns`] estimates it) is not worth the
/// other threads: waking them costs tens of µs here, and while they spin down afterwards
/// they take the cores from the caller.
pub(super) const PARALLEL_NS: usize = 150_000;

/// Chunks of at least this much work (ns) each: a worker's scratch space and a task's
/// scheduling cost about a µs.
pub(super) const CHUNK_NS: usize = 8_000;

/// About how long one impact takes on one thread, in nanoseconds (a current x86-64 core;
/// `bench --scaling`): by path, `blocked` for the batch-major kernels (points, dense,
/// broadcast), `twice` for twice the working precision. An estimate for the scheduling only:
/// which thread solves an impact never changes its bits.
pub(super) fn cost_ns(m: usize, k: usize, dense: bool, blocked: bool, twice: bool) -> usize {
    let c = match (blocked, dense) {
        (true, true) => 40 + 3 * m * m,
        (true, false) => 4 * m * (k + 1),
        (false, _) => 250 + 2 * m * m * (k + 1),
    };
    if twice {
        8 * c
    } else {
        c
    }
}

/// Impacts per chunk: enough to amortise the scheduling and the scratch space (at least
/// [`CHUNK_NS`] of work), small enough to balance the threads (the results do not depend
/// on it).
pub(super) fn chunk_size(n: usize, m: usize, cost: usize) -> usize {
    let threads = rayon::current_num_threads().max(1);
    let cap = (1 << 20) / (m * m + 8 * m).max(1);
    let least = (CHUNK_NS / cost.max(1)).max(64);
    // A whole number of lines of every output (16 impacts: a block of `f32` lanes), so that
    // a chunk whose batch starts on a line starts on one too (see `lanes_to_lines`).
    (n / (8 * threads))
        .clamp(least, cap.max(least))
        .next_multiple_of(16)
        .min(n.max(1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::Outputs;
    use crate::driver::allocate;

    /// Which threads `drive` solves a batch on: the calling one for less than
    /// `PARALLEL_NS` of work, the pool's for more; every impact exactly once either way.
    #[test]
    fn small_batches_stay_on_the_calling_thread() {
        let (m, k, cost) = (6, 0, 20);
        for (n, pooled) in [
            (10, false),
            (PARALLEL_NS / cost - 1, false),
            (20 * PARALLEL_NS / cost, true),
        ] {
            let mut out = allocate::<f64>(n, m, k, &Outputs::default());
            let seen = Mutex::new((vec![0u32; n], false, false));
            let work = |ch: Chunk<'_, f64>, _: &mut ()| {
                let mut s = seen.lock().unwrap();
                (0..ch.len).for_each(|j| s.0[ch.start + j] += 1);
                let on_pool = rayon::current_thread_index().is_some();
                s.1 |= on_pool;
                s.2 |= !on_pool;
            };
            let plan = Plan {
                n,
                m,
                k,
                dense: false,
                auto: false,
                threads: 2,
                tol: 0.0,
            };
            drive(&plan, cost, out.as_mut(), || (), work).unwrap();
            let (count, on_pool, on_caller) = seen.into_inner().unwrap();
            assert!(count.iter().all(|&c| c == 1), "n = {n}: every impact once");
            assert_eq!((on_pool, on_caller), (pooled, !pooled), "n = {n}");
        }
    }
}
