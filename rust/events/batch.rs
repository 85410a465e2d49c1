//! A batch of independent systems, each run to its end on the pool's threads (chunks of
//! systems, merged in order: the same results whatever the threads), and what the runs
//! return: the final states, how each run ended, and the log of impacts if asked for.

use rayon::prelude::*;

use crate::api::{Error, Mass, Operand};
use crate::driver::with_threads;
use crate::simd::level::{self, Level};

use super::abreast::{eligible, Abreast};
use super::constraint::{Constraint, Table};
use super::log::{Columns, Log};
use super::run::{run_alone, Coords, End, Fixed, Scratch};

/// How a system's run ended.
#[repr(u8)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// At `t_final`: the state there.
    TFinal = 0,
    /// Right after its `max_events`-th impact.
    MaxEvents = 1,
    /// No constraint will ever be struck again: the state just after the last impact, or
    /// at `t_final` if one was given.
    Free = 2,
    /// At the accumulation point of infinitely many impacts in finite time (a bouncing
    /// ball with `e < 1`), at rest on the constraint.
    Zeno = 3,
    /// An impact carom flags (its status in the log): the state just before it.
    Flagged = 4,
}

/// The systems of a run, their operands per system (rows) or shared (one row).
#[derive(Clone, Debug)]
pub struct Systems<'a> {
    /// Coordinates per system.
    pub m: usize,
    /// Bilateral rows (0 for none).
    pub k: usize,
    /// Starting positions and velocities, rows of `m`.
    pub q: Operand<'a, f64>,
    pub v: Operand<'a, f64>,
    pub mass: Mass<'a, f64>,
    /// `G` (rows of `k·m`), kept through the flights and the impacts: `G v = 0`.
    pub bilateral: Option<Operand<'a, f64>>,
    /// Uniform acceleration `a` (rows of `m`), in `q`'s coordinates.
    pub acceleration: Option<Operand<'a, f64>>,
    pub constraints: Vec<Constraint<'a>>,
    /// Rows of 1; at least one of `t_final` and `max_events`.
    pub t_final: Option<Operand<'a, f64>>,
    pub max_events: Option<u64>,
}

impl Systems<'_> {
    pub fn dense(&self) -> bool {
        matches!(self.mass, Mass::Dense(_))
    }

    /// The number of systems: every operand has one row per system or one for all.
    pub fn count(&self) -> Result<usize, Error> {
        let mut rows = vec![("q", self.q.rows()), ("v", self.v.rows())];
        rows.push(("mass", self.mass.operand().rows()));
        if let Some(g) = &self.bilateral {
            rows.push(("bilateral", g.rows()));
        }
        if let Some(a) = &self.acceleration {
            rows.push(("acceleration", a.rows()));
        }
        if let Some(t) = &self.t_final {
            rows.push(("t_final", t.rows()));
        }
        for c in &self.constraints {
            rows.push(("constraint parameters", c.params.rows()));
            rows.push(("restitution", c.restitution.rows()));
        }
        let n = rows.iter().map(|r| r.1).max().unwrap_or(1);
        if let Some((name, r)) = rows.iter().find(|r| r.1 != 1 && r.1 != n) {
            return Err(Error::Shape(format!(
                "{name} is given for {r} systems, others for {n}"
            )));
        }
        Ok(n)
    }

    fn check(&self, n: usize) -> Result<(), Error> {
        let (m, k) = (self.m, self.k);
        let lens = [
            ("q", self.q.len(), m),
            ("v", self.v.len(), m),
            (
                if self.dense() { "mass_matrix" } else { "mass" },
                self.mass.operand().len(),
                if self.dense() { m * m } else { m },
            ),
        ];
        for (name, got, want) in lens {
            if got != want {
                return Err(Error::Shape(format!(
                    "{name}: {want} entries per system, got {got}"
                )));
            }
        }
        if self.t_final.is_none() && self.max_events.is_none() {
            return Err(Error::Value(
                "give t_final or max_events (or both): a run must end".into(),
            ));
        }
        if self.constraints.is_empty() {
            return Err(Error::Value("constraints: at least one".into()));
        }
        if self.bilateral.as_ref().is_some_and(|g| g.len() != k * m) {
            return Err(Error::Shape(format!("bilateral: {k} × {m} per system")));
        }
        for (j, c) in self.constraints.iter().enumerate() {
            c.check(j, m, n)?;
        }
        Ok(())
    }

    /// Every start inside its table (to `tol`, relative), every restitution in [0, 1].
    fn check_starts(&self, tables: &[Table], n: usize, tol: f64) -> Result<(), Error> {
        let mut normal = vec![0.0; self.m];
        for (j, (c, table)) in self.constraints.iter().zip(tables).enumerate() {
            for i in 0..c.restitution.rows() {
                let e = c.restitution.row(i)[0];
                if !(0.0..=1.0).contains(&e) {
                    return Err(Error::Value(format!(
                        "constraints[{j}]: restitution {e} of system {i} is not in [0, 1]"
                    )));
                }
            }
            let starts = if c.params.is_shared() && self.q.is_shared() {
                1
            } else {
                n
            };
            for i in 0..starts {
                let (depth, size) = c.outside(table.row(i), self.q.row(i), &mut normal);
                if depth > tol * size {
                    return Err(Error::Value(format!(
                        "system {i} starts outside constraints[{j}] (by {depth:.3e}): \
                         a run starts inside its table or on its boundary"
                    )));
                }
            }
        }
        Ok(())
    }
}

/// What a run returns besides the final states.
#[derive(Clone, Copy, Debug)]
pub struct Options {
    /// Log every impact.
    pub log: bool,
    /// With the log, `q` at each impact and `v` just after it.
    pub states: bool,
    /// Threads (0: the pool's default, 1: the calling thread).
    pub threads: usize,
    /// How far outside a start may be, relative to the system's size.
    pub start_tol: f64,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            log: false,
            states: false,
            threads: 0,
            start_tol: 1e-9,
        }
    }
}

/// The end of every system's run.
#[derive(Clone, Debug, Default)]
pub struct Finals {
    /// Rows of `m`.
    pub q: Vec<f64>,
    pub v: Vec<f64>,
    /// The time each system reached.
    pub t: Vec<f64>,
    /// Impacts per system.
    pub events: Vec<u64>,
    /// [`Outcome`] as `u8`.
    pub outcome: Vec<u8>,
    /// `(E_end − E_start + E_restitution)/E_start`: the relative drift of `T + V` beyond
    /// what the impacts' restitution took.
    pub energy_error: Vec<f64>,
    /// The log's pieces in the systems' order, while the runs go on.
    pub(super) pieces: Vec<Log>,
    /// The log, joined at the end of the run.
    pub log: Columns,
}

impl Finals {
    fn with_capacity(n: usize, m: usize) -> Self {
        Self {
            q: Vec::with_capacity(n * m),
            v: Vec::with_capacity(n * m),
            t: Vec::with_capacity(n),
            events: Vec::with_capacity(n),
            outcome: Vec::with_capacity(n),
            energy_error: Vec::with_capacity(n),
            pieces: Vec::new(),
            log: Columns::default(),
        }
    }

    /// Room for `n` systems' ends, set by system ([`Finals::set`]), in any order.
    pub(super) fn slots(n: usize, m: usize) -> Self {
        Self {
            q: vec![0.0; n * m],
            v: vec![0.0; n * m],
            t: vec![0.0; n],
            events: vec![0; n],
            outcome: vec![0; n],
            energy_error: vec![0.0; n],
            pieces: Vec::new(),
            log: Columns::default(),
        }
    }

    /// The end of the `j`-th system of [`Finals::slots`].
    pub(super) fn set(&mut self, j: usize, q: &[f64], v: &[f64], end: &End) {
        let m = q.len();
        self.q[j * m..(j + 1) * m].copy_from_slice(q);
        self.v[j * m..(j + 1) * m].copy_from_slice(v);
        self.t[j] = end.t;
        self.events[j] = end.events;
        self.outcome[j] = end.outcome as u8;
        self.energy_error[j] = end.energy_error;
    }

    fn append(&mut self, other: Finals) {
        self.q.extend(other.q);
        self.v.extend(other.v);
        self.t.extend(other.t);
        self.events.extend(other.events);
        self.outcome.extend(other.outcome);
        self.energy_error.extend(other.energy_error);
        self.pieces.extend(other.pieces);
    }
}

/// Systems per chunk: a sixteenth of each thread's share, at least enough to fill the lanes
/// twice ([`Abreast`]), at most 4096.
fn chunk_size(n: usize) -> usize {
    let threads = rayon::current_num_threads().max(1);
    (n / (16 * threads)).clamp(16, 4096)
}

/// Run systems `range` to their ends, one after another.
fn run_chunk<V: Coords>(
    level: Level,
    sys: &Systems<'_>,
    tables: &[Table],
    masks: &[u64],
    opts: &Options,
    s: &mut Scratch<V>,
    range: std::ops::Range<usize>,
) -> Finals {
    let mut f = Finals::slots(range.len(), sys.m);
    let mut log = Log::new(opts.log, opts.states);
    for i in range.clone() {
        let end = run_alone(level, sys, tables, masks, i, s, &mut log);
        f.set(i - range.start, s.q(), s.v(), &end);
    }
    f.pieces.push(log);
    f
}

/// Run every system to its end.
pub fn simulate(sys: &Systems<'_>, opts: &Options) -> Result<Finals, Error> {
    let n = sys.count()?;
    sys.check(n)?;
    let tables: Vec<Table> = sys.constraints.iter().map(Constraint::table).collect();
    let masks: Vec<u64> = sys
        .constraints
        .iter()
        .map(|c| c.coordinates(sys.m))
        .collect();
    sys.check_starts(&tables, n, opts.start_tol)?;
    let level = level::active().map_err(Error::Unsupported)?;
    let (t, k) = (&tables[..], &masks[..]);
    // The loop compiled for each small number of coordinates, its state in arrays, the
    // systems abreast in lanes where they can go so.
    let parts = match sys.m {
        1 => run_fixed::<1>(sys, t, k, opts, n, level),
        2 => run_fixed::<2>(sys, t, k, opts, n, level),
        3 => run_fixed::<3>(sys, t, k, opts, n, level),
        4 => run_fixed::<4>(sys, t, k, opts, n, level),
        6 => run_fixed::<6>(sys, t, k, opts, n, level),
        8 => run_fixed::<8>(sys, t, k, opts, n, level),
        _ => run_all::<Vec<f64>>(sys, t, k, opts, n, level, false),
    }?;
    let mut out = Finals::with_capacity(n, sys.m);
    for p in parts {
        out.append(p);
    }
    if opts.log {
        let pieces = std::mem::take(&mut out.pieces);
        out.log = with_threads(opts.threads, |parallel| {
            Columns::join(&pieces, sys.m, opts.states, parallel)
        })?;
    }
    Ok(out)
}

/// Every system's run, `M` coordinates each.
fn run_fixed<const M: usize>(
    sys: &Systems<'_>,
    tables: &[Table],
    masks: &[u64],
    opts: &Options,
    n: usize,
    level: Level,
) -> Result<Vec<Finals>, Error>
where
    Fixed<M>: Abreast,
{
    run_all::<Fixed<M>>(sys, tables, masks, opts, n, level, eligible(sys))
}

/// Every system's run, in chunks on the pool's threads, each chunk's state in `V`; in lanes
/// ([`run_abreast`]) if `lanes` (`V` is then `Fixed<M>`).
fn run_all<V: Coords + Abreast>(
    sys: &Systems<'_>,
    tables: &[Table],
    masks: &[u64],
    opts: &Options,
    n: usize,
    level: Level,
    lanes: bool,
) -> Result<Vec<Finals>, Error> {
    let (m, k, dense) = (sys.m, sys.k, sys.dense());
    let size = chunk_size(n);
    // Compiled with FMA where the CPU has it: the fused multiply-adds of the impact's
    // compensated arithmetic are then instructions, not library calls (the same correctly
    // rounded results, so the same bits at every level); in lanes where the systems can
    // go abreast ([`Abreast`]).
    let chunk = |s: &mut Scratch<V>, c: usize| {
        let range = c * size..((c + 1) * size).min(n);
        let lanes = if lanes {
            V::abreast(level, sys, tables, masks, opts, s, range.clone())
        } else {
            None
        };
        lanes.unwrap_or_else(|| run_chunk(level, sys, tables, masks, opts, s, range))
    };
    let chunks = n.div_ceil(size);
    with_threads(opts.threads, |parallel| {
        let init = || Scratch::<V>::new(m, k, dense);
        if parallel && chunks > 1 {
            (0..chunks)
                .into_par_iter()
                .map_init(init, |s, c| chunk(s, c))
                .collect()
        } else {
            let mut s = init();
            (0..chunks).map(|c| chunk(&mut s, c)).collect()
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::events::Kind;

    /// Points in the unit box about a ball (a `Distance` from a centre) and inside an
    /// ellipsoid, some under gravity with dissipative walls: every run's results, log and
    /// states, with the state in arrays of `M` and in vectors.
    fn same_bits<const M: usize>()
    where
        Fixed<M>: Abreast,
    {
        // Chunks of more systems than the widest lanes, so that lanes are refilled.
        let n = 600;
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        let mut uniform = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        let d = M.min(3);
        let (mut q, mut v) = (Vec::new(), Vec::new());
        while q.len() < n * M {
            let p: Vec<f64> = (0..M).map(|_| 0.05 + 0.9 * uniform()).collect();
            if (0..d).map(|j| (p[j] - 0.5).powi(2)).sum::<f64>() > 0.04 {
                q.extend(&p);
                v.extend((0..M).map(|_| 4.0 * (uniform() - 0.5)));
            }
        }
        let mut planes = Vec::new();
        for j in 0..M {
            for (sign, offset) in [(1.0, 0.0), (-1.0, -1.0)] {
                let mut p = vec![0.0; M + 1];
                p[j] = sign;
                p[M] = offset;
                planes.push(p);
            }
        }
        let ball: Vec<f64> = vec![0.5; d].into_iter().chain([0.2]).collect();
        let ellipsoid: Vec<f64> = vec![0.5; d].into_iter().chain(vec![0.9; d]).collect();
        let mut capsule: Vec<f64> = vec![0.5; 2 * d];
        (capsule[0], capsule[d]) = (0.2, 0.8);
        capsule.push(0.8);
        let (elastic, lossy) = ([1.0], [0.9]);
        let masses: Vec<f64> = (0..M).map(|j| 1.0 + j as f64).collect();
        let gravity: Vec<f64> = (0..M).map(|j| if j == 0 { -9.81 } else { 0.0 }).collect();
        let t_final = [30.0];
        for accelerated in [false, true] {
            let mut constraints: Vec<Constraint> = planes
                .iter()
                .enumerate()
                .map(|(j, p)| Constraint {
                    kind: Kind::Plane,
                    first: vec![],
                    second: vec![],
                    params: Operand::shared(p),
                    restitution: Operand::shared(if j == 0 { &lossy } else { &elastic }),
                })
                .collect();
            for (kind, params) in [
                (Kind::Distance, &ball),
                (Kind::Inside, &ellipsoid),
                (Kind::Capsule, &capsule),
            ] {
                constraints.push(Constraint {
                    kind,
                    first: (0..d).collect(),
                    second: vec![],
                    params: Operand::shared(params),
                    restitution: Operand::shared(&elastic),
                });
            }
            let sys = Systems {
                m: M,
                k: 0,
                q: Operand::new(&q, M).unwrap(),
                v: Operand::new(&v, M).unwrap(),
                mass: Mass::Diagonal(Operand::shared(&masses)),
                bilateral: None,
                acceleration: accelerated.then(|| Operand::shared(&gravity)),
                constraints,
                t_final: Some(Operand::shared(&t_final)),
                max_events: Some(400),
            };
            let opts = Options {
                log: true,
                states: true,
                threads: 1,
                ..Options::default()
            };
            let tables: Vec<Table> = sys.constraints.iter().map(Constraint::table).collect();
            let masks: Vec<u64> = sys.constraints.iter().map(|c| c.coordinates(M)).collect();
            sys.check_starts(&tables, n, opts.start_tol).unwrap();
            let level = Level::Portable;
            let fixed = run_all::<Fixed<M>>(&sys, &tables, &masks, &opts, n, level, false);
            let any = run_all::<Vec<f64>>(&sys, &tables, &masks, &opts, n, level, false);
            let (fixed, any) = (fixed.unwrap(), any.unwrap());
            let bits = |f: &[Finals]| {
                let mut out = Vec::new();
                for p in f {
                    for x in [&p.q, &p.v, &p.t, &p.energy_error] {
                        out.extend(x.iter().map(|x| x.to_bits()));
                    }
                    out.extend(p.events.iter().copied());
                    out.extend(p.outcome.iter().map(|&o| o as u64));
                }
                let pieces: Vec<Log> = f.iter().flat_map(|p| p.pieces.clone()).collect();
                let log = Columns::join(&pieces, M, true, false);
                for x in [&log.time, &log.mu, &log.q, &log.v] {
                    out.extend(x.iter().map(|x| x.to_bits()));
                }
                out.extend(log.system.iter().chain(&log.constraint).map(|&c| c as u64));
                out.extend(log.status.iter().map(|&c| c as u64));
                out
            };
            let events: u64 = fixed.iter().flat_map(|p| &p.events).sum();
            assert!(events > 1000, "m = {M}: {events} events");
            assert_eq!(
                bits(&fixed),
                bits(&any),
                "m = {M}, accelerated: {accelerated}"
            );
            // Abreast in lanes, at every level this CPU runs, against one system at a time:
            // the same ends, and with the log the same log and states.
            let quiet = Options {
                threads: 1,
                ..Options::default()
            };
            let ends = |lanes: bool, level: Level, opts: &Options| {
                let f = run_all::<Fixed<M>>(&sys, &tables, &masks, opts, n, level, lanes);
                bits(&f.unwrap())
            };
            let alone = ends(false, Level::Portable, &quiet);
            let logged = bits(&fixed);
            for level in [Level::Portable, Level::Avx2, Level::Avx512] {
                if level <= crate::simd::isa::cpu_level() {
                    let at = format!("m = {M}, {level:?}, accelerated: {accelerated}");
                    assert_eq!(ends(true, level, &quiet), alone, "{at}");
                    assert_eq!(ends(true, level, &opts), logged, "{at}, log");
                }
            }
        }
    }

    #[test]
    fn arrays_and_lanes_give_the_bits_of_vectors() {
        same_bits::<1>();
        same_bits::<2>();
        same_bits::<3>();
        same_bits::<4>();
    }
}
