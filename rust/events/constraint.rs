//! The one-sided constraints `φ(q) ≥ 0` of an event-driven run, each a smooth piece of a
//! table's boundary: what `φ` is, its gradient `n = ∂φ/∂q` (the struck constraint's normal
//! of the impact, eq. 2.2, up to a positive factor, to which the impact is invariant), and
//! `φ` along a flight `q + v τ + a τ²/2` as a polynomial in `τ` (roots.rs finds its events).

use crate::api::{Error, Operand};
use crate::scalar::real::dot;

use super::roots::Poly;

/// Which boundary a constraint is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// `n·q ≥ offset`. Parameters: `n` (m), `offset`.
    Plane,
    /// `|q[first] − q[second]| ≥ radius`, or `|q[first] − centre| ≥ radius` without `second`.
    /// Parameters: `centre` (d; unread with `second`), `radius`.
    Distance,
    /// `Σ ((q[first]_j − c_j)/a_j)² ≤ 1`: inside an ellipse or ellipsoid. Parameters:
    /// `centre` (d), semi-axes `a` (d).
    Inside,
    /// `q[first]` within `radius` of the segment from `start` to `end`: the Bunimovich
    /// stadium in the plane, a capsule in space. Parameters: `start` (d), `end` (d), `radius`.
    Capsule,
}

impl Kind {
    /// Parameters per system, for `m` coordinates and a point of `d` of them.
    pub fn params(self, m: usize, d: usize) -> usize {
        match self {
            Kind::Plane => m + 1,
            Kind::Distance => d + 1,
            Kind::Inside => 2 * d,
            Kind::Capsule => 2 * d + 1,
        }
    }
}

/// One constraint of a run, its parameters and restitution per system or shared.
#[derive(Clone, Debug)]
pub struct Constraint<'a> {
    pub kind: Kind,
    /// The point's coordinates (`Plane`: unread).
    pub first: Vec<usize>,
    /// `Distance` between two points: the second's coordinates; else empty.
    pub second: Vec<usize>,
    /// Rows of [`Kind::params`].
    pub params: Operand<'a, f64>,
    /// Rows of 1: `e ∈ [0, 1]` of its impacts.
    pub restitution: Operand<'a, f64>,
}

/// A constraint's parameters as the run reads them: each system's row (or one shared) with
/// what the run derives from it once appended (`Inside`: `1/a_j`, `1/a_j²`), so that no
/// event divides by a parameter.
#[derive(Clone, Debug)]
pub(super) struct Table {
    data: Vec<f64>,
    width: usize,
    /// `width`, or 0 for one row shared by every system.
    stride: usize,
}

impl Table {
    #[inline(always)]
    pub(super) fn row(&self, i: usize) -> &[f64] {
        let start = i * self.stride;
        &self.data[start..start + self.width]
    }
}

/// When a flight next strikes a constraint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Next {
    /// At once: on or beyond it and approaching.
    Now,
    /// After this long.
    At(f64),
    Never,
}

/// A flight's state, read by the constraints: `q(τ) = q + v τ + a τ²/2`.
pub(super) struct Flight<'s> {
    pub q: &'s [f64],
    pub v: &'s [f64],
    /// `a/2`, zeros without an acceleration.
    pub half_a: &'s [f64],
    /// Whether `a` has a nonzero entry.
    pub accelerated: bool,
}

/// Right after an impact the point is on the boundary it struck to rounding, often a hair
/// beyond it (`φ(0) ≈ −1e-16`) as it leaves inwards; a hop lower than that hair (a ball
/// chattering to rest in a bowl) would never rise above zero in the polynomial, its landing
/// would be missed and the point fall through. So a start within rounding of the boundary
/// (of `scale`, the size of the terms `φ(0)` was summed from), leaving it inwards, counts as
/// on it.
#[inline(always)]
fn on_boundary(poly: &mut Poly, scale: f64) {
    let c = &mut poly.c;
    let leaving = c[1] > 0.0 || (c[1] == 0.0 && c[2] > 0.0);
    if c[0] < 0.0 && -c[0] <= 64.0 * f64::EPSILON * scale && leaving {
        c[0] = 0.0;
    }
}

/// Whether a straight flight `p(τ) = a + w0 + w1 τ` (`w`: `d` pairs) leaves the capsule's
/// side beyond the segment's midpoint (`σ(τ) = (p − a)·u = uu/2`, `σ = s0 + s1 τ`), so
/// through the cap about the segment's end, not its start: the midpoint is not ahead, or the
/// point is still within `r` of the segment's line where it passes it — there, times `s1²`,
/// `|s1 w0 + n w1|² < s1² (r² + uu/4)`, `n = uu/2 − s0` (no division, and nothing of the
/// side's root to wait for). Rounding can tip it only where the flight leaves the side near
/// the midpoint, far from either cap, where the choice of a cap changes nothing.
#[inline(always)]
fn toward_b(w: &[(f64, f64)], s0: f64, s1: f64, uu: f64, rr: f64) -> bool {
    let n = 0.5 * uu - s0;
    if s1 == 0.0 {
        return n < 0.0;
    }
    let ahead = n * s1 > 0.0;
    let z2: f64 = w
        .iter()
        .map(|&(w0, w1)| (s1 * w0 + n * w1) * (s1 * w0 + n * w1))
        .sum();
    let inside = s1 * s1 * (rr + 0.25 * uu) > z2;
    (s1 > 0.0) == (!ahead || inside)
}

/// A capsule piece's first crossing (on the boundary rule) where the point's projection on
/// the segment's line, `σ(τ) = (p − a)·u`, is within `[lo, hi]`.
#[inline(always)]
fn piece_entry(mut piece: Poly, rr: f64, sigma: &[f64; 3], lo: f64, hi: f64) -> Option<f64> {
    let scale = rr + (rr - piece.c[0]).abs();
    on_boundary(&mut piece, scale);
    piece.entries().into_iter().flatten().find(|&t| {
        let s = (sigma[2] * t + sigma[1]) * t + sigma[0];
        s >= lo && s <= hi
    })
}

/// `(x0 + x1 τ + x2 τ²)²` added into `p` with `sign`.
#[inline(always)]
fn add_square(p: &mut Poly, sign: f64, x0: f64, x1: f64, x2: f64) {
    let c = &mut p.c;
    c[0] += sign * (x0 * x0);
    c[1] += sign * (2.0 * x0 * x1);
    c[2] += sign * (x1 * x1 + 2.0 * x0 * x2);
    c[3] += sign * (2.0 * x1 * x2);
    c[4] += sign * (x2 * x2);
}

/// `(x0 + x1 τ + x2 τ²)(y0 + y1 τ + y2 τ²)` added into `p`, for `x` a multiple of `y`
/// (the cross terms doubled).
#[inline(always)]
fn add_product(p: &mut Poly, x: [f64; 3], y: [f64; 3]) {
    let c = &mut p.c;
    c[0] += x[0] * y[0];
    c[1] += 2.0 * x[0] * y[1];
    c[2] += x[1] * y[1] + 2.0 * x[0] * y[2];
    c[3] += 2.0 * x[1] * y[2];
    c[4] += x[2] * y[2];
}

impl Constraint<'_> {
    /// Check the coordinates and the parameters' shape against `m` coordinates.
    pub fn check(&self, index: usize, m: usize, n: usize) -> Result<(), Error> {
        let d = self.first.len();
        let bad = |what: String| Err(Error::Shape(format!("constraints[{index}]: {what}")));
        if self.kind != Kind::Plane && !(1..=3).contains(&d) {
            return bad(format!("a point of 1 to 3 coordinates, got {d}"));
        }
        if !self.second.is_empty() && (self.kind != Kind::Distance || self.second.len() != d) {
            return bad("a second point only for Distance, of as many coordinates".into());
        }
        if let Some(&i) = self.first.iter().chain(&self.second).find(|&&i| i >= m) {
            return bad(format!("coordinate {i} out of range for m = {m}"));
        }
        let want = self.kind.params(m, d);
        if self.params.len() != want {
            return bad(format!(
                "{want} parameters per system, got {}",
                self.params.len()
            ));
        }
        for (o, name) in [
            (&self.params, "parameters"),
            (&self.restitution, "restitution"),
        ] {
            if o.rows() != 1 && o.rows() != n {
                return bad(format!("{name} for {} systems in a batch of {n}", o.rows()));
            }
        }
        Ok(())
    }

    /// The coordinates whose motion the constraint reads, as bits (`j mod 64`; every bit
    /// for more than 64 coordinates): a plane's nonzero normal entries in any system, a
    /// point's or two points' coordinates.
    pub(super) fn coordinates(&self, m: usize) -> u64 {
        if m > 64 {
            return u64::MAX;
        }
        let bit = |j: usize| 1u64 << j;
        match self.kind {
            Kind::Plane => (0..self.params.rows())
                .flat_map(|i| {
                    let p = self.params.row(i);
                    (0..m).filter(move |&j| p[j] != 0.0)
                })
                .fold(0, |acc, j| acc | bit(j)),
            _ => self
                .first
                .iter()
                .chain(&self.second)
                .fold(0, |acc, &j| acc | bit(j)),
        }
    }

    /// The parameters with what the run derives from them ([`Table`]).
    pub(super) fn table(&self) -> Table {
        let d = self.first.len();
        let rows = self.params.rows();
        let extra = if self.kind == Kind::Inside { 2 * d } else { 0 };
        let width = self.params.len() + extra;
        let mut data = Vec::with_capacity(rows * width);
        for i in 0..rows {
            let p = self.params.row(i);
            data.extend_from_slice(p);
            if self.kind == Kind::Inside {
                data.extend(p[d..2 * d].iter().map(|a| 1.0 / a));
                data.extend(p[d..2 * d].iter().map(|a| 1.0 / (a * a)));
            }
        }
        Table {
            data,
            width,
            stride: if rows == 1 { 0 } else { width },
        }
    }

    /// `φ(q)` for one system's parameters `p` (a [`Table`] row), and its gradient into `n` (length m; zero off
    /// the constraint's coordinates), scaled by a positive factor.
    #[inline(always)]
    pub(super) fn value_and_normal(&self, p: &[f64], q: &[f64], n: &mut [f64]) -> f64 {
        let d = self.first.len();
        match self.kind {
            Kind::Plane => {
                let m = q.len();
                n.copy_from_slice(&p[..m]);
                dot(&p[..m], q) - p[m]
            }
            Kind::Distance => {
                n.fill(0.0);
                let r = p[d];
                let mut s = 0.0;
                for j in 0..d {
                    let other = self.second.get(j).map_or(p[j], |&i| q[i]);
                    let dj = q[self.first[j]] - other;
                    n[self.first[j]] = dj;
                    if let Some(&i) = self.second.get(j) {
                        n[i] = -dj;
                    }
                    s += dj * dj;
                }
                s - r * r
            }
            Kind::Inside => {
                n.fill(0.0);
                let mut s = 0.0;
                for j in 0..d {
                    let (c, inv_a, inv_a2) = (p[j], p[2 * d + j], p[3 * d + j]);
                    let x = q[self.first[j]] - c;
                    let y = x * inv_a;
                    n[self.first[j]] = -x * inv_a2;
                    s += y * y;
                }
                1.0 - s
            }
            Kind::Capsule => {
                n.fill(0.0);
                let (a, b, r) = (&p[..d], &p[d..2 * d], p[2 * d]);
                let (mut wu, mut uu) = (0.0, 0.0);
                for j in 0..d {
                    let u = b[j] - a[j];
                    wu += (q[self.first[j]] - a[j]) * u;
                    uu += u * u;
                }
                let s = if uu > 0.0 {
                    (wu / uu).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let mut dist2 = 0.0;
                for j in 0..d {
                    let c = a[j] + s * (b[j] - a[j]);
                    let w = q[self.first[j]] - c;
                    n[self.first[j]] = -w;
                    dist2 += w * w;
                }
                r * r - dist2
            }
        }
    }

    /// How far a system's start is outside the allowed region, as a length (0 inside),
    /// and the length it is measured against.
    pub(super) fn outside(&self, p: &[f64], q: &[f64], n: &mut [f64]) -> (f64, f64) {
        let phi = self.value_and_normal(p, q, n);
        let d = self.first.len();
        let size = q.iter().fold(1.0f64, |s, x| s.max(x.abs()));
        if !(phi < 0.0) {
            return (if phi.is_nan() { f64::INFINITY } else { 0.0 }, size);
        }
        match self.kind {
            Kind::Plane => (-phi / n.iter().map(|x| x * x).sum::<f64>().sqrt(), size),
            // |d|² − R² = (|d| − R)(|d| + R); −φ/2R is the depth to first order.
            Kind::Distance => (-phi / (2.0 * p[d]), size + p[d]),
            Kind::Inside => (-phi, 1.0),
            Kind::Capsule => (-phi / (2.0 * p[2 * d]), size + p[2 * d]),
        }
    }

    /// When the flight leaves the allowed region through this constraint: now (the point
    /// is on or beyond it, `φ ≤ 0`, and approaching, `φ̇ < 0`, or at rest on it and pulled
    /// beyond by the acceleration), at the first `τ > 0` where
    /// `φ` falls through zero, or never. `coords`: [`Constraint::coordinates`]; `n` is
    /// scratch space (length m).
    #[inline(always)]
    pub(super) fn next(&self, p: &[f64], coords: u64, f: &Flight<'_>, n: &mut [f64]) -> Next {
        let d = self.first.len();
        let mut poly = match self.kind {
            Kind::Plane => {
                // Over the normal's nonzero coordinates only (a wall of one disk among many).
                let m = f.q.len();
                let mut c = [0.0; 3];
                let mut term = |j: usize| {
                    let nj = p[j];
                    c[0] += nj * f.q[j];
                    c[1] += nj * f.v[j];
                    if f.accelerated {
                        c[2] += nj * f.half_a[j];
                    }
                };
                if m > 64 {
                    (0..m).for_each(term);
                } else {
                    let mut bits = coords;
                    while bits != 0 {
                        term(bits.trailing_zeros() as usize);
                        bits &= bits - 1;
                    }
                }
                let c0 = c[0] - p[m];
                if !f.accelerated {
                    // A line: struck now, at its root, or never (the boundary rule below
                    // moves a start only when the line leaves, which has no root).
                    return if !(c[1] < 0.0) {
                        Next::Never
                    } else if c0 <= 0.0 {
                        Next::Now
                    } else if c0 > 0.0 {
                        Next::At(c0 / -c[1])
                    } else {
                        Next::Never
                    };
                }
                Poly {
                    c: [c0, c[1], c[2], 0.0, 0.0],
                }
            }
            Kind::Distance => {
                let r = p[d];
                let mut poly = Poly::default();
                for j in 0..d {
                    let i = self.first[j];
                    let (x0, x1, x2) = match self.second.get(j) {
                        Some(&k) => (f.q[i] - f.q[k], f.v[i] - f.v[k], f.half_a[i] - f.half_a[k]),
                        None => (f.q[i] - p[j], f.v[i], f.half_a[i]),
                    };
                    add_square(&mut poly, 1.0, x0, x1, x2);
                }
                poly.c[0] -= r * r;
                poly
            }
            Kind::Inside => {
                let mut poly = Poly::default();
                poly.c[0] = 1.0;
                for j in 0..d {
                    let i = self.first[j];
                    let (c, inv_a2) = (p[j], p[3 * d + j]);
                    add_square(&mut poly, -inv_a2, f.q[i] - c, f.v[i], f.half_a[i]);
                }
                poly
            }
            Kind::Capsule => {
                let phi = self.value_and_normal(p, f.q, n);
                if phi <= 0.0 && dot(n, f.v) < 0.0 {
                    return Next::Now;
                }
                return self.capsule_entry(p, f).map_or(Next::Never, Next::At);
            }
        };
        // φ(0) and φ̇(0) = ∇φ·v are the polynomial's first two coefficients (and φ̈(0)/2
        // the third: at rest on the boundary and pulled beyond it is leaving it too).
        let c = &poly.c;
        if c[0] <= 0.0 && (c[1] < 0.0 || (c[1] == 0.0 && c[2] < 0.0)) {
            return Next::Now;
        }
        let scale = match self.kind {
            Kind::Plane => (poly.c[0] + p[f.q.len()]).abs() + p[f.q.len()].abs(),
            Kind::Distance => 2.0 * p[d] * p[d] + poly.c[0].abs(),
            _ => 2.0 + poly.c[0].abs(),
        };
        on_boundary(&mut poly, scale);
        poly.first_entry().map_or(Next::Never, Next::At)
    }

    /// The stadium's boundary is three smooth pieces — the side (a cylinder about the
    /// segment's line) and the caps (spheres about its ends) — each with its own polynomial
    /// along the flight; a crossing of a piece counts where the point's projection on the
    /// segment's line is within that piece's part (a hair of overlap at the joins, where the
    /// pieces meet tangentially, so that rounding cannot let a point slip between them).
    /// A straight flight leaves the capsule, which is convex, once, through the cap on the
    /// side where it leaves the cylinder (or, never leaving it, the cap it flies towards:
    /// [`toward_b`]), so only that cap is timed; a curved one may leave and come back, so
    /// both are.
    #[inline(always)]
    fn capsule_entry(&self, p: &[f64], f: &Flight<'_>) -> Option<f64> {
        let d = self.first.len();
        let (a, b, r) = (&p[..d], &p[d..2 * d], p[2 * d]);
        let mut uu = 0.0;
        let mut sigma = [0.0; 3]; // (p(τ) − a)·u, by powers of τ
        let mut side = Poly::default();
        side.c[0] = r * r;
        let mut w = [(0.0, 0.0); 3]; // (p − a, v) by coordinate, for `toward_b`
        for j in 0..d {
            let i = self.first[j];
            let u = b[j] - a[j];
            uu += u * u;
            let (w0, w1, w2) = (f.q[i] - a[j], f.v[i], f.half_a[i]);
            w[j] = (w0, w1);
            sigma[0] += w0 * u;
            sigma[1] += w1 * u;
            sigma[2] += w2 * u;
            add_square(&mut side, -1.0, w0, w1, w2);
        }
        if uu > 0.0 {
            // ((p − a)·u)²/uu as the product of the projection's parameter `σ/uu` and `σ`:
            // each factor of the size of the table, no fourth powers to over- or underflow.
            let rho = sigma.map(|x| x / uu);
            add_product(&mut side, rho, sigma);
        }
        let slack = 1e-12 * uu;
        let rr = r * r;
        let inf = f64::INFINITY;
        if uu == 0.0 {
            return piece_entry(self.cap(a, rr, f), rr, &sigma, -inf, inf);
        }
        let by_side = piece_entry(side, rr, &sigma, -slack, uu + slack);
        // Which caps: both for a curved flight, one for a straight one.
        let (time_a, time_b) = if f.accelerated {
            (true, true)
        } else {
            let b_side = toward_b(&w[..d], sigma[0], sigma[1], uu, rr);
            (!b_side, b_side)
        };
        let by_b = time_b
            .then(|| piece_entry(self.cap(b, rr, f), rr, &sigma, uu - slack, inf))
            .flatten();
        let by_a = time_a
            .then(|| piece_entry(self.cap(a, rr, f), rr, &sigma, -inf, slack))
            .flatten();
        [by_side, by_b, by_a].into_iter().flatten().reduce(f64::min)
    }

    /// A cap's value along the flight: `r² − |p(τ) − c|²`.
    #[inline(always)]
    fn cap(&self, c: &[f64], rr: f64, f: &Flight<'_>) -> Poly {
        let mut p = Poly::default();
        p.c[0] = rr;
        for (j, &i) in self.first.iter().enumerate() {
            add_square(&mut p, -1.0, f.q[i] - c[j], f.v[i], f.half_a[i]);
        }
        p
    }
}
