//! One system's run: fly to the first event, resolve the impact by carom's impact map,
//! repeat until the run ends (its [`Outcome`]).
//!
//! The rule for events at one instant: the earliest crossing first, ties in the order of
//! the constraints; after an impact, any other constraint the point is on or beyond and
//! still approaches (`φ ≤ 0`, `n·v < 0`) is struck at the same instant, the first such in
//! order, until none approaches. A constraint just struck is not struck again at the same
//! instant unless another impact came between (a corner bounces the point back and forth
//! a finite number of times). In a Newton's cradle of touching balls this passes the
//! impulse down the line one contact at a time: the last ball leaves with the first's
//! velocity and the others stop.

use std::ops::{Deref, DerefMut};

use crate::api::Status;
use crate::driver::{safe_range, Single};
use crate::scalar::dd::DoubleDouble;
use crate::scalar::real::{dot, dot2, Real};
use crate::scalar::reflect::point_free_jump;

use super::batch::{Outcome, Systems};
use super::constraint::{Flight, Kind, Next, Table};
use super::log::Log;
use crate::simd::isa::vectorize;
use crate::simd::level::Level;

/// A ball bouncing on a plane under an acceleration into it with `e < 1` makes infinitely
/// many impacts in finite time. The tail of the bounces from one impact on is exact in
/// closed form (the normal motion is a bouncing ball whose flights shrink by `e`; the
/// motion along the plane never sees the impacts), and is taken in one step once it lasts
/// less than this fraction of the time run so far …
pub(super) const ZENO_TAIL: f64 = 1e-9;
/// … or after this many bounces on the plane in a row.
const ZENO_STREAK: u64 = 10_000;
/// Any other accumulation of impacts (in a bowl, in a corner, or on a plane whose tail
/// would reach another constraint): this many dissipative impacts in a row, each after a
/// flight of less than `ZENO_TAIL` of the time run so far (or grazing, below), end the run
/// there, at rest across the constraint (its velocity along it kept).
const ZENO_TINY: u32 = 64;
/// The cosine of incidence below which a dissipative impact under an acceleration counts
/// towards `ZENO_TINY` as well: the point is sliding along the constraint, bouncing by
/// less than this fraction of its speed.
const GRAZING: f64 = 1e-6;
/// Events in a row at which carom's impact finds the point not approaching (a grazing
/// touch) before the run is flagged.
const GRAZES: u32 = 1_000;

/// A system's coordinates as the run keeps them: a `Vec` for any m, or an array for the
/// small m the loop is compiled for ([`Fixed`]: its loops unrolled, its bounds known).
pub(super) trait Coords: Deref<Target = [f64]> + DerefMut + Send {
    fn zeros(m: usize) -> Self;
}

impl Coords for Vec<f64> {
    fn zeros(m: usize) -> Self {
        vec![0.0; m]
    }
}

/// `M` coordinates in an array.
#[derive(Clone, Copy, Debug)]
pub(super) struct Fixed<const M: usize>([f64; M]);

impl<const M: usize> Deref for Fixed<M> {
    type Target = [f64];
    #[inline(always)]
    fn deref(&self) -> &[f64] {
        &self.0
    }
}

impl<const M: usize> DerefMut for Fixed<M> {
    #[inline(always)]
    fn deref_mut(&mut self) -> &mut [f64] {
        &mut self.0
    }
}

impl<const M: usize> Coords for Fixed<M> {
    fn zeros(m: usize) -> Self {
        assert_eq!(m, M, "a run of {m} coordinates in storage for {M}");
        Fixed([0.0; M])
    }
}

/// A worker's scratch space for runs of one shape.
pub(super) struct Scratch<V: Coords = Vec<f64>> {
    single: Single<f64>,
    q: V,
    /// The velocity in twice the precision, `v + lo` (see [`run`]).
    v: V,
    lo: V,
    half_a: V,
    n: V,
    n2: V,
    dv: V,
    /// Each constraint's next crossing, an absolute time (NaN: to be timed; ∞: never).
    cache: Vec<f64>,
    /// Each constraint's restitution in this system.
    restitution: Vec<f64>,
    /// `1/mᵢ` of a system of point masses without bilateral rows, in the safe range.
    inv_mass: Option<V>,
    /// The last impact's jump (as applied): along W n, which the Zeno steps read it for.
    jump: V,
    p0v: V,
    p0a: V,
}

impl<V: Coords> Scratch<V> {
    pub(super) fn new(m: usize, k: usize, dense: bool) -> Self {
        let z = || V::zeros(m);
        Self {
            single: Single::new(m, k, dense),
            q: z(),
            v: z(),
            lo: z(),
            half_a: z(),
            n: z(),
            n2: z(),
            dv: z(),
            cache: Vec::new(),
            restitution: Vec::new(),
            inv_mass: None,
            jump: z(),
            p0v: z(),
            p0a: z(),
        }
    }

    pub(super) fn q(&self) -> &[f64] {
        &self.q
    }
    pub(super) fn v(&self) -> &[f64] {
        &self.v
    }

    /// Whether system `i` at `q` moving at `v`, without an acceleration and no crossing
    /// ahead, is at rest on a constraint (as [`run`] asks before it calls a run free).
    pub(super) fn resting_at(
        &mut self,
        sys: &Systems<'_>,
        tables: &[Table],
        i: usize,
        q: &[f64],
        v: &[f64],
    ) -> bool {
        self.q.copy_from_slice(q);
        self.v.copy_from_slice(v);
        self.half_a.fill(0.0);
        resting(sys, tables, i, self)
    }
}

/// How one run ended; its final `q` and `v` are in the scratch space.
pub(super) struct End {
    pub outcome: Outcome,
    pub events: u64,
    pub t: f64,
    pub energy_error: f64,
}

/// `T + V = ½ vᵀMv − (M a)·q`: the energy a uniform acceleration `a` keeps.
fn energy(dense: bool, mass: &[f64], q: &[f64], v: &[f64], half_a: &[f64]) -> (f64, f64) {
    let m = q.len();
    let (mut t, mut pot) = (0.0, 0.0);
    if dense {
        for i in 0..m {
            let row = &mass[i * m..(i + 1) * m];
            t += v[i] * dot(row, v);
            pot -= 2.0 * half_a[i] * dot(row, q);
        }
    } else {
        for i in 0..m {
            t += mass[i] * v[i] * v[i];
            pot -= 2.0 * mass[i] * half_a[i] * q[i];
        }
    }
    (0.5 * t, pot)
}

/// `q ← q + v τ + a τ²/2`, `v ← v + a τ` (`v + lo` in twice the precision); `ACCEL`:
/// whether `a` has a nonzero entry.
#[inline(always)]
fn fly<const ACCEL: bool>(q: &mut [f64], v: &mut [f64], lo: &mut [f64], half_a: &[f64], tau: f64) {
    for i in 0..q.len() {
        if !ACCEL {
            q[i] += tau * (v[i] + lo[i]);
            continue;
        }
        q[i] += tau * ((half_a[i] * tau + v[i]) + lo[i]);
        if half_a[i] != 0.0 {
            (v[i], lo[i]) = add_twice(v[i], lo[i], 2.0 * half_a[i] * tau);
        }
    }
}

/// The velocity of a run is carried in twice the precision, `v + lo`, and an elastic
/// impact's jump `J` (carom's `Δv`, to within an ulp) is applied as `(1 + σ) J` with
/// `σ = −(v + v⁺)ᵀ M J / JᵀMJ`, a few ulps, its numerator in double-double: then
/// `T(v + (1 + σ) J) = T(v)` to that precision. Rounding `v⁺ = v + Δv` at every impact, and
/// `Δv`'s own rounding, are biased (~5e-18 of the energy per impact, which a run of 10⁶
/// bounces turns into a drift of 5e-12): so kept, the energy of an elastic run walks by
/// ~1e-16 per impact at random, and stays within 1e-13 over 10⁶.
#[inline(always)]
fn elastic_correction(dense: bool, mass: &[f64], v: &[f64], lo: &[f64], jump: &[f64]) -> f64 {
    let m = v.len();
    let (mut num, mut tail, mut den) = (0.0, 0.0, 0.0);
    if dense {
        let dd = DoubleDouble::new;
        let mut acc = dd(0.0);
        for i in 0..m {
            let mut mj = dd(0.0);
            for k in 0..m {
                mj += dd(mass[i * m + k]) * dd(jump[k]);
            }
            acc += (DoubleDouble {
                hi: v[i],
                lo: lo[i],
            } * dd(2.0)
                + dd(jump[i]))
                * mj;
            den += jump[i] * mj.hi;
        }
        num = acc.hi;
    } else {
        // Σ (m_i J_i)(2 v_i + J_i): each factor exact as a pair, each product's error
        // kept (by a fused multiply-add: an instruction where the loop is compiled with FMA,
        // the C library's correctly rounded `fma` at the baseline), summed with the errors
        // carried.
        for i in 0..m {
            let (p, pe) = f64::two_prod(mass[i], jump[i]);
            let (s, se) = f64::two_sum(2.0 * v[i], jump[i]);
            let se = se + 2.0 * lo[i];
            let (t, te) = f64::two_prod(p, s);
            let (sum, c) = f64::two_sum(num, t);
            num = sum;
            tail += c + te + (p * se + pe * s);
            den += p * jump[i];
        }
        num += tail;
    }
    let sigma = -num / den;
    if den > 0.0 && sigma.is_finite() {
        sigma
    } else {
        0.0
    }
}

/// `v + Δv` and `Δv` finite.
#[inline(always)]
fn fits(v: &[f64], dv: &[f64]) -> bool {
    v.iter()
        .zip(dv)
        .all(|(&a, &d)| d.is_finite() && (a + d).is_finite())
}

/// Whether a system's impacts can take the particle path's arithmetic straight
/// (`point_free_jump`): point masses, positive and in the safe range, without bilateral rows.
pub(super) fn point_masses(dense: bool, g: &[f64], mass: &[f64]) -> bool {
    !dense && g.is_empty() && safe_range(mass) && mass.iter().all(|&x| x > 0.0)
}

/// The energy a run starts with, which its drift is measured against.
pub(super) struct Start {
    total: f64,
    scale: f64,
}

impl Start {
    pub(super) fn new(dense: bool, mass: &[f64], q: &[f64], v: &[f64], half_a: &[f64]) -> Self {
        let (t, pot) = energy(dense, mass, q, v, half_a);
        Self {
            total: t + pot,
            scale: (t + pot).abs().max(t),
        }
    }

    /// The relative drift of `T + V` at the end state, beyond the energy restitution took.
    pub(super) fn error(
        &self,
        dense: bool,
        mass: &[f64],
        q: &[f64],
        v: &[f64],
        half_a: &[f64],
        taken: f64,
    ) -> f64 {
        let (t, pot) = energy(dense, mass, q, v, half_a);
        let drift = (t + pot) - self.total + taken;
        if self.scale > 0.0 {
            drift / self.scale
        } else {
            drift
        }
    }
}

/// `(hi + lo) + x` as a normalised pair (Knuth's two-sum).
#[inline(always)]
fn add_twice(hi: f64, lo: f64, x: f64) -> (f64, f64) {
    let (s, e) = f64::two_sum(hi, x);
    f64::two_sum(s, e + lo)
}

/// Whether system `i` flies under an acceleration (a nonzero entry of `a`): the loop is
/// compiled for each answer ([`run`]'s `ACCEL`).
pub(super) fn accelerated(sys: &Systems<'_>, i: usize) -> bool {
    sys.acceleration
        .as_ref()
        .is_some_and(|a| a.row(i).iter().any(|&x| x != 0.0))
}

/// System `i` run to its end by [`run`], compiled with FMA where the CPU has it (`level`
/// avx2 and up): the one copy of the loop, for each `V`, that a chunk of systems one at a
/// time and the systems the lanes hand back share.
#[inline(never)]
pub(super) fn run_alone<V: Coords>(
    level: Level,
    sys: &Systems<'_>,
    tables: &[Table],
    masks: &[u64],
    i: usize,
    s: &mut Scratch<V>,
    log: &mut Log,
) -> End {
    let accel = accelerated(sys, i);
    if level >= Level::Avx2 {
        vectorize::<f64, 4, _>(
            #[inline(always)]
            || {
                if accel {
                    run::<V, true>(sys, tables, masks, i, s, log)
                } else {
                    run::<V, false>(sys, tables, masks, i, s, log)
                }
            },
        )
    } else if accel {
        run::<V, true>(sys, tables, masks, i, s, log)
    } else {
        run::<V, false>(sys, tables, masks, i, s, log)
    }
}

/// Run system `i` to its end, logging its impacts into `log` if it is on; `ACCEL` is
/// [`accelerated`]`(sys, i)`. Inlined into [`run_alone`].
#[inline(always)]
pub(super) fn run<V: Coords, const ACCEL: bool>(
    sys: &Systems<'_>,
    tables: &[Table],
    masks: &[u64],
    i: usize,
    s: &mut Scratch<V>,
    log: &mut Log,
) -> End {
    let dense = sys.dense();
    let mass = sys.mass.operand().row(i);
    let g: &[f64] = sys.bilateral.as_ref().map_or(&[], |g| g.row(i));
    s.q.copy_from_slice(sys.q.row(i));
    s.v.copy_from_slice(sys.v.row(i));
    s.lo.fill(0.0);
    match &sys.acceleration {
        Some(a) => {
            for (h, &x) in s.half_a.iter_mut().zip(a.row(i)) {
                *h = 0.5 * x;
            }
        }
        None => s.half_a.fill(0.0),
    }
    let accelerated = ACCEL;
    debug_assert_eq!(ACCEL, s.half_a.iter().any(|&x| x != 0.0));
    s.cache.clear();
    s.cache.resize(sys.constraints.len(), f64::NAN);
    s.restitution.clear();
    s.restitution
        .extend(sys.constraints.iter().map(|c| c.restitution.row(i)[0]));
    match (&mut s.inv_mass, point_masses(dense, g, mass)) {
        (Some(inv), true) => inv.iter_mut().zip(mass).for_each(|(r, &x)| *r = 1.0 / x),
        (slot, true) => {
            let mut inv = V::zeros(mass.len());
            inv.iter_mut().zip(mass).for_each(|(r, &x)| *r = 1.0 / x);
            *slot = Some(inv);
        }
        (slot, false) => *slot = None,
    }
    let t_final = sys.t_final.as_ref().map_or(f64::INFINITY, |t| t.row(i)[0]);
    let max_events = sys.max_events.unwrap_or(u64::MAX);
    let start = Start::new(dense, mass, &s.q, &s.v, &s.half_a);
    // The energy restitution takes, by the impacts' own account.
    let mut taken = 0.0;
    let mut t = 0.0;
    let mut events = 0u64;
    // The constraint struck at this instant (not struck again before another impact), one
    // to leave out of the next search (a grazing touch), the run of bounces on one plane.
    let mut last: Option<usize> = None;
    let mut skip: Option<usize> = None;
    let mut streak = (usize::MAX, 0u64);
    let mut grazes = 0u32;
    // Time flown since the last impact, and impacts in a row after flights too short to
    // see (a ball coming to rest in a bowl or a corner, whose tail has no closed form).
    let mut flown = 0.0;
    let mut tiny = 0u32;
    let outcome = 'run: loop {
        // Struck at once (on or beyond a constraint and approaching it: the first such in
        // order), else the earliest crossing (ties: the first in order). A constraint's
        // crossing is kept, as an absolute time, until an impact changes the velocity of one
        // of its coordinates (`masks`): in a box of many disks an impact re-times only the
        // walls and pairs of the disks it moved.
        let mut next: Option<(f64, usize, Option<f64>)> = None;
        let mut rest = false;
        let flight = Flight {
            q: &s.q,
            v: &s.v,
            half_a: &s.half_a,
            accelerated,
        };
        for (c, con) in sys.constraints.iter().enumerate() {
            if Some(c) == skip {
                continue;
            }
            let mut fresh = None;
            if s.cache[c].is_nan() {
                match con.next(tables[c].row(i), masks[c], &flight, &mut s.n) {
                    Next::Now if Some(c) != last => {
                        next = Some((t, c, Some(0.0)));
                        break;
                    }
                    // Just struck and still not leaving: under an acceleration the impacts
                    // have accumulated (a ball come to rest in a bowl); else rounding left a
                    // hair of approach, timed again after the next flight.
                    Next::Now if accelerated => {
                        rest = true;
                        break;
                    }
                    Next::Now => continue,
                    Next::At(tau) => {
                        s.cache[c] = t + tau;
                        fresh = Some(tau);
                    }
                    Next::Never => s.cache[c] = f64::INFINITY,
                }
            }
            let at = s.cache[c];
            if at < f64::INFINITY && next.is_none_or(|(b, _, _)| at < b) {
                next = Some((at, c, fresh));
            }
        }
        skip = None;
        if rest {
            settle(s, dense, mass, &mut taken, rest_on);
            break Outcome::Zeno;
        }
        let remaining = t_final - t;
        let (tau, c) = match next {
            // On a constraint (to rounding), leaving through it at once, and no crossing
            // found: at rest on it (an accumulation the polynomials no longer resolve), not free.
            None if resting(sys, tables, i, s) => break Outcome::Zeno,
            None => {
                if remaining.is_finite() {
                    fly::<ACCEL>(&mut s.q, &mut s.v, &mut s.lo, &s.half_a, remaining);
                    t = t_final;
                }
                break Outcome::Free;
            }
            Some((at, c, fresh)) => {
                // A crossing timed in this pass flies its own τ; a kept one, to its time.
                let tau = fresh.unwrap_or_else(|| (at - t).max(0.0));
                if tau > remaining {
                    fly::<ACCEL>(&mut s.q, &mut s.v, &mut s.lo, &s.half_a, remaining);
                    t = t_final;
                    break Outcome::TFinal;
                }
                (tau, c)
            }
        };
        if tau > 0.0 {
            fly::<ACCEL>(&mut s.q, &mut s.v, &mut s.lo, &s.half_a, tau);
            t += tau;
            flown += tau;
            last = None;
        }
        let con = &sys.constraints[c];
        let p = tables[c].row(i);
        let phi = con.value_and_normal(p, &s.q, &mut s.n);
        let e = s.restitution[c];
        let nv = dot2(&s.n, &s.v);
        // Point masses without bilateral rows in the safe range: the particle path's
        // arithmetic straight (`point_free_jump`, the same bits); anything else, and results
        // that do not fit, through the batch's per-impact paths.
        let lean = match s.inv_mass.as_deref() {
            Some(inv) if e.is_finite() && safe_range(&s.v) && safe_range(&s.n) => {
                match point_free_jump(&s.n, inv, nv, e, &mut s.dv) {
                    Some(Ok(mu)) if mu.is_finite() && fits(&s.v, &s.dv) => Some((Status::Ok, mu)),
                    Some(Err(st)) => Some((st, 0.0)),
                    _ => None,
                }
            }
            _ => None,
        };
        let (status, mu) = lean.unwrap_or_else(|| {
            let solved = s.single.solve(&s.v, &s.n, mass, g, e);
            s.dv.copy_from_slice(solved.dv);
            (solved.status, solved.mu)
        });
        match status {
            Status::Ok => {
                grazes = 0;
                // The impact map is linear in v: the low part's jump is the jump scaled by
                // n·lo / n·v.
                let ratio = dot(&s.n, &s.lo) / nv;
                let ratio = if ratio.is_finite() { ratio } else { 0.0 };
                for j in 0..s.v.len() {
                    let d = s.dv[j];
                    s.jump[j] = d * ratio + d;
                }
                let sigma = if e == 1.0 {
                    elastic_correction(dense, mass, &s.v, &s.lo, &s.jump)
                } else {
                    0.0
                };
                for j in 0..s.v.len() {
                    let d = s.jump[j];
                    if d != 0.0 {
                        (s.v[j], s.lo[j]) = add_twice(s.v[j], sigma * d + s.lo[j], d);
                    }
                }
                // ΔT = −(1 − e) μ (n·v) / 2 (eq. 2.2 with restitution).
                if e != 1.0 {
                    taken += 0.5 * (1.0 - e) * mu * nv;
                }
                events += 1;
                log.push(i, t, c, mu, status, &s.q, &s.v);
                last = Some(c);
                let mut moved = 0u64;
                for (j, &d) in s.jump.iter().enumerate() {
                    moved |= u64::from(d != 0.0) << (j & 63);
                }
                if s.q.len() > 64 {
                    moved = u64::MAX;
                }
                for (k, &mask) in masks.iter().enumerate() {
                    if mask & moved != 0 {
                        s.cache[k] = f64::NAN;
                    }
                }
                if events >= max_events {
                    break Outcome::MaxEvents;
                }
                streak = if streak.0 == c {
                    (c, streak.1 + 1)
                } else {
                    (c, 1)
                };
                if con.kind == Kind::Plane && e < 1.0 {
                    if let Some(tail) =
                        zeno_tail(sys, tables, masks, i, s, c, e, t, t_final, streak.1)
                    {
                        settle(s, dense, mass, &mut taken, |s| accumulate(s, tail, phi));
                        t += tail;
                        break 'run Outcome::Zeno;
                    }
                }
                // Chattering: dissipative impacts under an acceleration at grazing incidence
                // (the approach's cosine below `GRAZING`), as a ball rolling in a bowl makes
                // ever more of — a sliding contact, which a run of impacts only approximates.
                let grazing = || {
                    let nn = dot(&s.n, &s.n).sqrt();
                    let vv = dot(&s.v, &s.v).sqrt();
                    nv.abs() <= GRAZING * nn * vv
                };
                tiny = if e < 1.0 && (flown <= ZENO_TAIL * t || accelerated && grazing()) {
                    tiny + 1
                } else {
                    0
                };
                flown = 0.0;
                if tiny >= ZENO_TINY {
                    settle(s, dense, mass, &mut taken, rest_on);
                    break 'run Outcome::Zeno;
                }
            }
            Status::Separating => {
                // Not approaching where the crossing was found (a grazing touch, to
                // rounding): nothing happens; or, pulled across the constraint, come to rest
                // on it (the impacts accumulated to flights below the time's resolution): its
                // velocity across it is rounding already.
                let na = dot(&s.n, &s.half_a);
                if na < 0.0 {
                    break Outcome::Zeno;
                }
                grazes += 1;
                if grazes >= GRAZES {
                    log.push(i, t, c, mu, status, &s.q, &s.v);
                    break Outcome::Flagged;
                }
                skip = Some(c);
                s.cache[c] = f64::NAN;
            }
            _ => {
                log.push(i, t, c, mu, status, &s.q, &s.v);
                break Outcome::Flagged;
            }
        }
    };
    for (v, lo) in s.v.iter_mut().zip(s.lo.iter_mut()) {
        *v += *lo;
        *lo = 0.0;
    }
    End {
        outcome,
        events,
        t,
        energy_error: start.error(dense, mass, &s.q, &s.v, &s.half_a, taken),
    }
}

/// After an impact on plane `c` with restitution `e < 1` under an acceleration into it:
/// the time left to the bounces' accumulation point, if the run should take it in one
/// step now — the tail is short enough (or the bounces many enough), the run lasts that
/// long, and no other constraint is reached on the way (checked along the next flight and
/// along the plane, where the bounces shrink to).
#[allow(clippy::too_many_arguments)]
fn zeno_tail<V: Coords>(
    sys: &Systems<'_>,
    tables: &[Table],
    masks: &[u64],
    i: usize,
    s: &mut Scratch<V>,
    c: usize,
    e: f64,
    t: f64,
    t_final: f64,
    streak: u64,
) -> Option<f64> {
    let acc = 2.0 * dot(&s.n, &s.half_a); // φ̈ = n·a
    if !(acc < 0.0) {
        return None;
    }
    let rate = dot2(&s.n, &s.v).max(0.0); // φ̇ just after the impact
    let flight = 2.0 * rate / -acc;
    let tail = flight / (1.0 - e);
    if !(tail <= ZENO_TAIL * (t + tail) || streak >= ZENO_STREAK) || t + tail > t_final {
        return None;
    }
    // The motion splits along W n, which the impacts change, and the rest, which they do
    // not: x = P₀x + (n·x / nᵀWn) W n with P₀ the impact map of e = 0 (scale-free in W n:
    // the jump just made, −μ W n, stands for it).
    let w = dot(&s.n, &s.jump);
    if !(w > 0.0) {
        return None;
    }
    for j in 0..s.q.len() {
        s.p0v[j] = s.v[j] - dot(&s.n, &s.v) / w * s.jump[j];
        s.p0a[j] = s.half_a[j] - dot(&s.n, &s.half_a) / w * s.jump[j];
    }
    let along = Flight {
        q: &s.q,
        v: &s.p0v,
        half_a: &s.p0a,
        accelerated: true,
    };
    let next = Flight {
        q: &s.q,
        v: &s.v,
        half_a: &s.half_a,
        accelerated: true,
    };
    for (k, con) in sys.constraints.iter().enumerate() {
        if k == c {
            continue;
        }
        let p = tables[k].row(i);
        for (f, within) in [(&along, tail), (&next, flight)] {
            match con.next(p, masks[k], f, &mut s.n2) {
                Next::Now => return None,
                Next::At(x) if x <= within => return None,
                _ => {}
            }
        }
    }
    Some(tail)
}

/// Whether the point is on a constraint to rounding (`|φ|` within 1e-9 of the size of its
/// terms) and its flight leaves through it at once — pulled across, or sliding along a
/// curved one — though no crossing was found (the polynomials' start lost to rounding): a
/// sliding contact the run ends at, rather than let the point leave its table.
fn resting<V: Coords>(sys: &Systems<'_>, tables: &[Table], i: usize, s: &mut Scratch<V>) -> bool {
    let probe = 1e-6;
    for j in 0..s.q.len() {
        s.p0v[j] = s.q[j] + probe * (s.v[j] + probe * s.half_a[j]);
    }
    sys.constraints.iter().zip(tables).any(|(con, table)| {
        let p = table.row(i);
        let phi = con.value_and_normal(p, &s.q, &mut s.n2);
        let (_, size) = con.outside(p, &s.q, &mut s.n2);
        let ahead = con.value_and_normal(p, &s.p0v, &mut s.n2);
        phi.abs() <= 1e-9 * (size + 1.0) && ahead < phi.min(0.0)
    })
}

/// `f` applied to the state, the energy it takes counted to restitution (a Zeno end: the
/// tail of infinitely many dissipative impacts).
fn settle<V: Coords>(
    s: &mut Scratch<V>,
    dense: bool,
    mass: &[f64],
    taken: &mut f64,
    f: impl FnOnce(&mut Scratch<V>),
) {
    let before = energy(dense, mass, &s.q, &s.v, &s.half_a);
    f(s);
    let after = energy(dense, mass, &s.q, &s.v, &s.half_a);
    *taken += (before.0 + before.1) - (after.0 + after.1);
}

/// At rest on the constraint last struck (its normal in `s.n`, its jump in `s.jump`): the
/// velocity along W n (the jump's direction) taken off, as an impact of e = 0 would.
fn rest_on<V: Coords>(s: &mut Scratch<V>) {
    let w = dot(&s.n, &s.jump);
    if w > 0.0 {
        let f = dot(&s.n, &s.v) / w;
        for j in 0..s.v.len() {
            s.v[j] -= f * s.jump[j];
            s.lo[j] = 0.0;
        }
    }
}

/// Take the bounces' tail of length `tail` in one step: along the plane the free motion,
/// across it rest on the plane (`φ = 0`).
fn accumulate<V: Coords>(s: &mut Scratch<V>, tail: f64, phi: f64) {
    let w = dot(&s.n, &s.jump);
    for j in 0..s.q.len() {
        s.q[j] = tail.mul_add(s.p0a[j].mul_add(tail, s.p0v[j]), s.q[j]) - phi / w * s.jump[j];
        s.v[j] = (2.0 * s.p0a[j]).mul_add(tail, s.p0v[j]);
        s.lo[j] = 0.0;
    }
}
