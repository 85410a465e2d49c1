//! Systems abreast: `L` systems of a batch in the lanes of a [`Pack`], each run by [`run`]'s
//! loop step for step — the same operations in the same order, so each system ends with
//! the bits it gets alone — while one instruction serves all `L`. For flights without an
//! acceleration, point masses without bilateral rows; the log, if asked for, kept per system
//! and joined in the systems' order, as one at a time writes it. The common event runs in
//! lanes: the crossings timed (or kept), the flight to the earliest, an impact resolved at
//! once by the particle path's arithmetic with the elastic correction; a lane with no
//! crossing ahead ends free there. A system that
//! meets anything else — a strike at once, a grazing touch, a flagged impact, dissipative
//! impacts after flights too short to see, at rest on a boundary with no crossing ahead, a
//! case [`super::packed`] leaves to the scalar code — is run again from its start by
//! [`run`], which retraces the lanes' steps to the bit and goes on from there.

use crate::api::Status;
use crate::scalar::real::Real;
use crate::simd::isa::vectorize;
use crate::simd::level::Level;
use crate::simd::pack::{Lanes, Pack};

use super::batch::{Finals, Options, Outcome, Systems};
use super::constraint::Table;
use super::log::Log;
use super::packed::{dot, dot2};
use super::run::{
    accelerated, point_masses, run_alone, Coords, End, Fixed, Scratch, Start, ZENO_TAIL,
};

/// No constraint: a lane's `last` after a flight.
const NONE: f64 = -1.0;

/// The state of `L` runs, one per lane, each a system of `M` coordinates.
struct Runs<const M: usize, const L: usize> {
    /// The system in each lane, and whether the lane holds one.
    system: [usize; L],
    live: Lanes<L>,
    q: [Pack<L>; M],
    /// The velocity in twice the precision, `v + lo`, as [`run`] carries it.
    v: [Pack<L>; M],
    lo: [Pack<L>; M],
    mass: [Pack<L>; M],
    inv_mass: [Pack<L>; M],
    t: Pack<L>,
    t_final: Pack<L>,
    flown: Pack<L>,
    taken: Pack<L>,
    /// Impacts so far, as floats (exact to 2⁵³).
    events: Pack<L>,
    /// The constraint just struck (its index, a float), `NONE` after a flight.
    last: Pack<L>,
    start: [Option<Start>; L],
    /// Per constraint: its table row in each lane, its next crossing (an absolute time;
    /// NaN: to be timed), whether the last step's jump moved it (to be timed anew: a mask
    /// stored whole, where a blend of NaN into `cache` would be a masked store that the next
    /// step's load waits for), its restitution.
    params: Vec<Vec<Pack<L>>>,
    cache: Vec<Pack<L>>,
    moved: Vec<Lanes<L>>,
    restitution: Vec<Pack<L>>,
}

/// Whether a batch's runs can go abreast: masses diagonal, no bilateral rows (each system is
/// checked for the rest as it is loaded).
pub(super) fn eligible(sys: &Systems<'_>) -> bool {
    !sys.dense() && sys.bilateral.is_none()
}

/// The state storage whose runs go abreast: arrays of a fixed `M`.
pub(super) trait Abreast: Coords + Sized {
    /// Systems `range` run abreast in lanes at `level` (`None`: not for this storage, or
    /// too few systems).
    fn abreast(
        level: Level,
        sys: &Systems<'_>,
        tables: &[Table],
        masks: &[u64],
        opts: &Options,
        s: &mut Scratch<Self>,
        range: std::ops::Range<usize>,
    ) -> Option<Finals>;
}

impl Abreast for Vec<f64> {
    fn abreast(
        _: Level,
        _: &Systems<'_>,
        _: &[Table],
        _: &[u64],
        _: &Options,
        _: &mut Scratch<Self>,
        _: std::ops::Range<usize>,
    ) -> Option<Finals> {
        None
    }
}

/// The lanes of a run for each `M` and level (avx512, avx2, portable): two of the level's
/// registers, one at AVX-512 from six coordinates on. A step is one long chain of dependent
/// operations (a crossing's division, the impact's, the correction's), which two registers'
/// lanes, independent of each other, overlap; four, or two at AVX-512 for the larger
/// systems, measured slower (docs/performance.md).
macro_rules! abreast {
    ($($m:literal: $avx512:literal $avx2:literal $portable:literal),*) => {$(
        impl Abreast for Fixed<$m> {
            fn abreast(
                level: Level,
                sys: &Systems<'_>,
                tables: &[Table],
                masks: &[u64],
                opts: &Options,
                s: &mut Scratch<Self>,
                range: std::ops::Range<usize>,
            ) -> Option<Finals> {
                // Compiled with FMA where the CPU has it, as the scalar loop is.
                match level {
                    Level::Avx512 => vectorize::<f64, 8, _>(
                        #[inline(always)]
                        || lanes::<$m, $avx512>(level, sys, tables, masks, opts, s, range),
                    ),
                    Level::Avx2 => vectorize::<f64, 4, _>(
                        #[inline(always)]
                        || lanes::<$m, $avx2>(level, sys, tables, masks, opts, s, range),
                    ),
                    Level::Portable => {
                        lanes::<$m, $portable>(level, sys, tables, masks, opts, s, range)
                    }
                }
            }
        }
    )*};
}
abreast!(1: 16 8 4, 2: 16 8 4, 3: 16 8 4, 4: 16 8 4, 6: 8 8 4, 8: 8 8 4);

/// Systems `range` run `L` abreast, if there are half as many at least.
#[inline(always)]
fn lanes<const M: usize, const L: usize>(
    level: Level,
    sys: &Systems<'_>,
    tables: &[Table],
    masks: &[u64],
    opts: &Options,
    s: &mut Scratch<Fixed<M>>,
    range: std::ops::Range<usize>,
) -> Option<Finals> {
    // Fewer: one at a time (a lane's step costs the step of all L: one system ran 4 times
    // slower in lanes than alone, ten in 16 lanes 3 times faster than alone).
    if range.len() < L / 2 {
        return None;
    }
    let mut f = Finals::slots(range.len(), M);
    run_abreast::<M, L>(level, sys, tables, masks, opts, s, range, &mut f);
    Some(f)
}

/// Run systems `range` to their ends, `L` at a time, into `f` (slots by system; the log, if
/// `opts` asks for it, in the systems' order).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn run_abreast<const M: usize, const L: usize>(
    level: Level,
    sys: &Systems<'_>,
    tables: &[Table],
    masks: &[u64],
    opts: &Options,
    s: &mut Scratch<Fixed<M>>,
    range: std::ops::Range<usize>,
    f: &mut Finals,
) {
    let nc = sys.constraints.len();
    let zero = Pack::splat(0.0);
    let mut a = Runs::<M, L> {
        system: [0; L],
        live: Lanes::splat(false),
        q: [zero; M],
        v: [zero; M],
        lo: [zero; M],
        mass: [zero; M],
        inv_mass: [zero; M],
        t: zero,
        t_final: zero,
        flown: zero,
        taken: zero,
        events: zero,
        last: Pack::splat(NONE),
        start: [const { None }; L],
        params: tables.iter().map(|t| vec![zero; t.row(0).len()]).collect(),
        cache: vec![zero; nc],
        moved: vec![Lanes::splat(false); nc],
        restitution: vec![zero; nc],
    };
    let first = range.start;
    let mut next = range.start;
    // Each system's log, joined in order at the end (none without the log).
    let mut logs: Vec<Log> = if opts.log {
        range.clone().map(|_| Log::new(true, opts.states)).collect()
    } else {
        Vec::new()
    };
    // Scalar runs, for the systems the lanes do not take or hand back (from the start: what
    // the lanes logged of a system handed back is dropped).
    let alone = |i: usize, s: &mut Scratch<Fixed<M>>, f: &mut Finals, logs: &mut [Log]| {
        let mut off = Log::default();
        let log = match logs.get_mut(i - first) {
            Some(log) => {
                *log = Log::new(true, opts.states);
                log
            }
            None => &mut off,
        };
        let end = run_alone(level, sys, tables, masks, i, s, log);
        f.set(i - first, s.q(), s.v(), &end);
    };
    let (range_lo, range_hi) = (
        f64::ONE.ldexp(-f64::MAX_EXP / 2),
        f64::ONE.ldexp(f64::MAX_EXP / 2),
    );
    let mut n = [zero; M];
    let mut scratch = [zero; M];
    let (inf, nan, one) = (
        Pack::splat(f64::INFINITY),
        Pack::splat(f64::NAN),
        Pack::splat(1.0),
    );
    // Counted in floats, exact below 2⁵³ impacts (years of a run).
    let max_events = Pack::splat(sys.max_events.map_or(f64::INFINITY, |k| k as f64));
    loop {
        // Fill the empty lanes with the next systems the lanes can run.
        if !a.live.all() {
            for l in 0..L {
                while !a.live.get(l) && next < range.end {
                    let i = next;
                    next += 1;
                    // The log of the lane's last system as the size of this one's.
                    let rows = logs
                        .get(a.system[l].wrapping_sub(first))
                        .map_or(0, Log::len);
                    if a.load(sys, tables, l, i) {
                        a.live.set(l, true);
                        if let Some(log) = logs.get_mut(i - first) {
                            log.reserve(rows, M);
                        }
                    } else {
                        alone(i, s, f, &mut logs);
                    }
                }
            }
            if !a.live.any() {
                break;
            }
        }
        let live = a.live;
        let mut hand = Lanes::splat(false);
        // The earliest crossing (ties: the first in order), each timed anew or kept; a
        // constraint's index in a lane as a float (exact).
        let mut best_at = inf;
        let mut best_fresh = nan;
        let mut best_c = Pack::splat(NONE);
        for (c, con) in sys.constraints.iter().enumerate() {
            let index = Pack::splat(c as f64);
            let mut fresh = nan;
            // Kept in a register: a load after the masked store of the update would wait
            // for the store to land.
            let mut at = a.cache[c];
            let stale = live & (at.is_nan() | a.moved[c]);
            if stale.any() {
                let x = con.next_lanes(&a.params[c], masks[c], &a.q, &a.v, &mut scratch);
                // Struck at once is for the scalar loop, unless just struck (then left out).
                hand = hand | (stale & (x.odd | (x.now & a.last.ne(index))));
                let timed = stale & !x.odd & !x.now;
                // Not timed (left out, or for the scalar loop): no crossing kept.
                at = timed.select(a.t + x.tau, stale.select(nan, at));
                a.cache[c] = at;
                fresh = timed.select(x.tau, nan);
            }
            let better = at.lt(best_at);
            best_at = better.select(at, best_at);
            best_fresh = better.select(fresh, best_fresh);
            best_c = better.select(index, best_c);
        }
        // No crossing ahead: free (or, rarely, at rest on a boundary), settled below.
        let free = live & !hand & best_at.eq(inf);
        let kept = (best_at - a.t).max(zero);
        let tau = best_fresh.is_nan().select(kept, best_fresh);
        let remaining = a.t_final - a.t;
        let going = live & !hand & !free;
        let over = going & tau.gt(remaining);
        let flying = going & (over | tau.gt(zero));
        let step = over.select(remaining, tau);
        for j in 0..M {
            a.q[j] = flying.select(a.q[j] + step * (a.v[j] + a.lo[j]), a.q[j]);
        }
        a.t = over.select(a.t_final, flying.select(a.t + tau, a.t));
        let flown = flying & !over;
        a.flown = flown.select(a.flown + tau, a.flown);
        a.last = flown.select(Pack::splat(NONE), a.last);
        let striking = going & !over;
        // Each lane's struck constraint: its normal and restitution.
        let mut e = zero;
        for (c, con) in sys.constraints.iter().enumerate() {
            let here = striking & best_c.eq(Pack::splat(c as f64));
            if !here.any() {
                continue;
            }
            con.normal_lanes(&a.params[c], &a.q, &mut scratch);
            for j in 0..M {
                n[j] = here.select(scratch[j], n[j]);
            }
            e = here.select(a.restitution[c], e);
        }
        // The impact, as `point_free_jump` makes it, in the lanes that strike.
        let nv = dot2(&n, &a.v);
        let mut ok = striking & e.is_finite() & in_safe(&a.v) & in_safe(&n);
        let mut dv = [zero; M];
        for j in 0..M {
            dv[j] = n[j] * a.inv_mass[j];
        }
        let r2 = dot(&n, &dv);
        let r2a = r2.abs();
        ok = ok & r2a.gt(Pack::splat(range_lo)) & r2a.lt(Pack::splat(range_hi)) & nv.lt(zero);
        let mu = (one + e) * nv / r2;
        ok = ok & mu.is_finite();
        for j in 0..M {
            dv[j] = dv[j] * -mu;
            ok = ok & dv[j].is_finite() & (a.v[j] + dv[j]).is_finite();
        }
        hand = hand | (striking & !ok);
        // Applied with the low part's share and the elastic correction (see `run`).
        let ratio = dot(&n, &a.lo) / nv;
        let ratio = ratio.is_finite().select(ratio, zero);
        let mut jump = [zero; M];
        for j in 0..M {
            jump[j] = dv[j] * ratio + dv[j];
        }
        let elastic = e.eq(one);
        let sigma = if (ok & elastic).any() {
            elastic.select(correction(&a.mass, &a.v, &a.lo, &jump), zero)
        } else {
            zero
        };
        for j in 0..M {
            let d = jump[j];
            let apply = ok & d.ne(zero);
            let (s1, e1) = a.v[j].two_sum(d);
            let (hi, lo) = s1.two_sum(e1 + (sigma * d + a.lo[j]));
            a.v[j] = apply.select(hi, a.v[j]);
            a.lo[j] = apply.select(lo, a.lo[j]);
        }
        if opts.log && ok.any() {
            a.log(&mut logs, first, ok, best_c, mu);
        }
        let lossy = ok & !elastic;
        let half = Pack::splat(0.5);
        a.taken = lossy.select(a.taken + half * (one - e) * mu * nv, a.taken);
        a.last = ok.select(best_c, a.last);
        // The crossings of the constraints whose coordinates the jump moved, to be timed anew.
        for (k, &mask) in masks.iter().enumerate() {
            let mut moved = Lanes::splat(false);
            for (j, d) in jump.iter().enumerate() {
                if mask >> (j & 63) & 1 != 0 {
                    moved = moved | (*d).ne(zero);
                }
            }
            a.moved[k] = ok & moved;
        }
        a.events = ok.select(a.events + one, a.events);
        let reached = ok & a.events.ge(max_events);
        // Dissipative impacts after flights too short to see: the scalar loop counts them
        // towards an accumulation.
        let short = a.flown.le(Pack::splat(ZENO_TAIL) * a.t);
        hand = hand | (ok & !reached & e.lt(one) & short);
        a.flown = ok.select(zero, a.flown);
        if (reached | over | hand | free).any() {
            for l in 0..L {
                if reached.get(l) {
                    a.retire(sys, l, Outcome::MaxEvents, first, f);
                } else if over.get(l) {
                    a.retire(sys, l, Outcome::TFinal, first, f);
                } else if free.get(l) && !a.resting(sys, tables, s, l) {
                    a.fly_free(l);
                    a.retire(sys, l, Outcome::Free, first, f);
                } else if hand.get(l) || free.get(l) {
                    a.live.set(l, false);
                    alone(a.system[l], s, f, &mut logs);
                }
            }
        }
    }
    f.pieces = logs;
}

/// Whether each of `x` is zero or of a magnitude in the safe range of `point_free_jump`.
#[inline(always)]
fn in_safe<const L: usize>(x: &[Pack<L>]) -> Lanes<L> {
    let (lo, hi) = (
        Pack::splat(f64::ONE.ldexp(-f64::SAFE_EXP)),
        Pack::splat(f64::ONE.ldexp(f64::SAFE_EXP)),
    );
    let mut ok = Lanes::splat(true);
    for &xi in x {
        let a = xi.abs();
        ok = ok & ((a.ge(lo) & a.le(hi)) | a.eq(Pack::splat(0.0)));
    }
    ok
}

/// `σ` of `run`'s elastic correction for point masses, in every lane.
#[inline(always)]
fn correction<const L: usize>(
    mass: &[Pack<L>],
    v: &[Pack<L>],
    lo: &[Pack<L>],
    jump: &[Pack<L>],
) -> Pack<L> {
    let zero = Pack::splat(0.0);
    let two = Pack::splat(2.0);
    let (mut num, mut tail, mut den) = (zero, zero, zero);
    for i in 0..v.len() {
        let (p, pe) = mass[i].two_prod(jump[i]);
        let (s, se) = (two * v[i]).two_sum(jump[i]);
        let se = se + two * lo[i];
        let (t, te) = p.two_prod(s);
        let (sum, c) = num.two_sum(t);
        num = sum;
        tail += c + te + (p * se + pe * s);
        den += p * jump[i];
    }
    num += tail;
    let sigma = -num / den;
    (den.gt(zero) & sigma.is_finite()).select(sigma, zero)
}

impl<const M: usize, const L: usize> Runs<M, L> {
    /// Put system `i` in lane `l`, if the lanes can run it.
    fn load(&mut self, sys: &Systems<'_>, tables: &[Table], l: usize, i: usize) -> bool {
        let mass = sys.mass.operand().row(i);
        let (q, v) = (sys.q.row(i), sys.v.row(i));
        let finite = q.iter().chain(v).all(|x| x.is_finite());
        if accelerated(sys, i) || !point_masses(false, &[], mass) || !finite {
            return false;
        }
        self.system[l] = i;
        for j in 0..M {
            self.q[j][l] = q[j];
            self.v[j][l] = v[j];
            self.lo[j][l] = 0.0;
            self.mass[j][l] = mass[j];
            self.inv_mass[j][l] = 1.0 / mass[j];
        }
        self.t[l] = 0.0;
        self.t_final[l] = sys.t_final.as_ref().map_or(f64::INFINITY, |t| t.row(i)[0]);
        self.flown[l] = 0.0;
        self.taken[l] = 0.0;
        self.events[l] = 0.0;
        self.last[l] = NONE;
        self.start[l] = Some(Start::new(false, mass, q, v, &[0.0; M]));
        for (c, con) in sys.constraints.iter().enumerate() {
            for (k, &x) in tables[c].row(i).iter().enumerate() {
                self.params[c][k][l] = x;
            }
            self.cache[c][l] = f64::NAN;
            self.restitution[c][l] = con.restitution.row(i)[0];
        }
        true
    }

    /// The impacts of lanes `ok` on constraints `c` with `μ` in their systems' logs, as [`run`]
    /// logs them (`q` at the impact, `v` just after it: its high part).
    fn log(&self, logs: &mut [Log], first: usize, ok: Lanes<L>, c: Pack<L>, mu: Pack<L>) {
        for l in 0..L {
            if ok.get(l) {
                let q: [f64; M] = std::array::from_fn(|j| self.q[j][l]);
                let v: [f64; M] = std::array::from_fn(|j| self.v[j][l]);
                let i = self.system[l];
                logs[i - first].push(i, self.t[l], c[l] as usize, mu[l], Status::Ok, &q, &v);
            }
        }
    }

    /// Whether lane `l`'s system, no crossing ahead, is at rest on a boundary.
    fn resting(
        &self,
        sys: &Systems<'_>,
        tables: &[Table],
        s: &mut Scratch<Fixed<M>>,
        l: usize,
    ) -> bool {
        let q: [f64; M] = std::array::from_fn(|j| self.q[j][l]);
        let v: [f64; M] = std::array::from_fn(|j| self.v[j][l]);
        s.resting_at(sys, tables, self.system[l], &q, &v)
    }

    /// Lane `l` flown free to its `t_final`, if it has one (as [`run`] ends a free run).
    fn fly_free(&mut self, l: usize) {
        let remaining = self.t_final[l] - self.t[l];
        if remaining.is_finite() {
            for j in 0..M {
                self.q[j][l] += remaining * (self.v[j][l] + self.lo[j][l]);
            }
            self.t[l] = self.t_final[l];
        }
    }

    /// End lane `l`'s run with `outcome`, into its system's slot.
    fn retire(
        &mut self,
        sys: &Systems<'_>,
        l: usize,
        outcome: Outcome,
        first: usize,
        f: &mut Finals,
    ) {
        let i = self.system[l];
        let q: [f64; M] = std::array::from_fn(|j| self.q[j][l]);
        let v: [f64; M] = std::array::from_fn(|j| self.v[j][l] + self.lo[j][l]);
        let mass = sys.mass.operand().row(i);
        let start = self.start[l].take().expect("a live lane has a start");
        let end = End {
            outcome,
            events: self.events[l] as u64,
            t: self.t[l],
            energy_error: start.error(false, mass, &q, &v, &[0.0; M], self.taken[l]),
        };
        f.set(i - first, &q, &v, &end);
        self.live.set(l, false);
    }
}
