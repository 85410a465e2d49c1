//! The constraints of [`super::constraint`] for `L` systems side by side, one per lane of a
//! [`Pack`], on flights without an acceleration (`q + v τ`): each constraint's next crossing
//! and its normal, every lane the same operations in the same order as the scalar code, so
//! the same bits. Without an acceleration every crossing is a root of a polynomial of
//! degree ≤ 2 (a line for a plane). Where the scalar code would take a branch these twins do
//! not follow — a polynomial scaled against over- and underflow, a coefficient not finite —
//! the lane is `odd`, and its system is run by the scalar loop instead.

use crate::simd::pack::{Lanes, Pack};

use super::constraint::{Constraint, Kind};

/// A constraint's next crossing in each lane: struck at once (`now`), after `tau` (∞:
/// never), or a case for the scalar loop (`odd`).
pub(super) struct Crossing<const L: usize> {
    pub now: Lanes<L>,
    pub tau: Pack<L>,
    pub odd: Lanes<L>,
}

/// `φ(τ) = c[0] + c[1] τ + c[2] τ²` in each lane.
#[derive(Clone, Copy)]
struct Quadratic<const L: usize> {
    c: [Pack<L>; 3],
}

impl<const L: usize> Quadratic<L> {
    #[inline(always)]
    fn new(c0: f64) -> Self {
        Self {
            c: [Pack::splat(c0), Pack::splat(0.0), Pack::splat(0.0)],
        }
    }

    /// `(x0 + x1 τ)²` added with `sign`: the scalar `add_square` with `x2 = 0`, whose terms in
    /// `x2` change no bit of a finite polynomial (`x1² + (±0)` is `x1²`, `x1² ≥ +0`).
    #[inline(always)]
    fn add_square(&mut self, sign: Pack<L>, x0: Pack<L>, x1: Pack<L>) {
        let c = &mut self.c;
        c[0] += sign * (x0 * x0);
        c[1] += sign * (Pack::splat(2.0) * x0 * x1);
        c[2] += sign * (x1 * x1);
    }

    /// `(x0 + x1 τ)(y0 + y1 τ)` added, for `x` a multiple of `y`: the scalar `add_product`
    /// with `x2 = y2 = 0` (its terms in them change no bit of a finite polynomial).
    #[inline(always)]
    fn add_product(&mut self, x0: Pack<L>, x1: Pack<L>, y0: Pack<L>, y1: Pack<L>) {
        let c = &mut self.c;
        c[0] += x0 * y0;
        c[1] += Pack::splat(2.0) * x0 * y1;
        c[2] += x1 * y1;
    }

    /// The boundary rule of `on_boundary`: a start within rounding of the boundary
    /// (`scale`), leaving it inwards, counts as on it.
    #[inline(always)]
    fn on_boundary(&mut self, scale: Pack<L>) {
        let [c0, c1, c2] = self.c;
        let zero = Pack::splat(0.0);
        let leaving = c1.gt(zero) | (c1.eq(zero) & c2.gt(zero));
        let near = c0.lt(zero) & (-c0).le(Pack::splat(64.0 * f64::EPSILON) * scale);
        self.c[0] = (near & leaving).select(zero, c0);
    }

    /// Struck at once: on or beyond (`φ ≤ 0`) and approaching.
    #[inline(always)]
    fn now(&self) -> Lanes<L> {
        let [c0, c1, c2] = self.c;
        let zero = Pack::splat(0.0);
        c0.le(zero) & (c1.lt(zero) | (c1.eq(zero) & c2.lt(zero)))
    }

    #[inline(always)]
    fn finite(&self) -> Lanes<L> {
        self.c[0].is_finite() & self.c[1].is_finite() & self.c[2].is_finite()
    }

    /// `Poly::first_entry` for degree ≤ 2 (∞ for none) and the lanes the scalar code would
    /// scale first.
    #[inline(always)]
    fn first_entry(&self) -> (Pack<L>, Lanes<L>) {
        let [c0, c1, c2] = self.c;
        let (zero, inf) = (Pack::splat(0.0), Pack::splat(f64::INFINITY));
        let line = (c1.lt(zero) & c0.gt(zero)).select(c0 / -c1, inf);
        let quadratic = c2.ne(zero);
        let big = c0.abs().max(c1.abs()).max(c2.abs());
        let scaled = quadratic & !(big.ge(Pack::splat(1e-100)) & big.le(Pack::splat(1e100)));
        let disc = c1 * c1 - Pack::splat(4.0) * c2 * c0;
        let q = Pack::splat(-0.5) * (c1 + disc.sqrt().copysign(c1));
        let (r1, r2) = (q / c2, c0 / q);
        let order = r1.le(r2);
        let (lo, hi) = (order.select(r1, r2), order.select(r2, r1));
        let down = c2.gt(zero).select(lo, hi);
        let root = disc.ge(zero) & q.ne(zero) & lo.ne(hi) & down.gt(zero);
        let tau = quadratic.select(root.select(down, inf), c1.ne(zero).select(line, inf));
        (tau, scaled)
    }

    /// [`Self::first_entry`] after the boundary rule, and the lanes the scalar code would
    /// take otherwise (a coefficient not finite, or scaled first).
    #[inline(always)]
    fn boundary_entry(mut self, scale: Pack<L>) -> (Pack<L>, Lanes<L>) {
        let odd = !self.finite();
        self.on_boundary(scale);
        let (t, scaled) = self.first_entry();
        (t, odd | scaled)
    }

    /// The crossing of a constraint whose value along the flight this is.
    #[inline(always)]
    fn crossing(mut self, scale: Pack<L>) -> Crossing<L> {
        let now = self.now();
        let finite = self.finite();
        self.on_boundary(scale);
        let (tau, scaled) = self.first_entry();
        Crossing {
            now,
            tau,
            odd: !finite | scaled,
        }
    }
}

/// `Σ a_i b_i` as [`crate::scalar::real::dot`] sums it.
#[inline(always)]
pub(super) fn dot<const L: usize>(a: &[Pack<L>], b: &[Pack<L>]) -> Pack<L> {
    let n = a.len().min(b.len());
    let mut s = [Pack::splat(-0.0); 4];
    let full = n / 4 * 4;
    for i in (0..full).step_by(4) {
        for k in 0..4 {
            s[k] += a[i + k] * b[i + k];
        }
    }
    for i in full..n {
        s[0] += a[i] * b[i];
    }
    (s[0] + s[1]) + (s[2] + s[3])
}

/// `Σ a_i b_i` in twice the precision, as [`crate::scalar::real::dot2`] sums it.
#[inline(always)]
pub(super) fn dot2<const L: usize>(a: &[Pack<L>], b: &[Pack<L>]) -> Pack<L> {
    let n = a.len().min(b.len());
    let zero = Pack::splat(0.0);
    let (mut s0, mut c0) = if n > 0 {
        a[0].two_prod(b[0])
    } else {
        (zero, zero)
    };
    let (mut s1, mut c1) = if n > 1 {
        a[1].two_prod(b[1])
    } else {
        (zero, zero)
    };
    let mut i = 2;
    while i + 1 < n {
        let (p, ep) = a[i].two_prod(b[i]);
        let (t, es) = s0.two_sum(p);
        s0 = t;
        c0 += ep + es;
        let (p, ep) = a[i + 1].two_prod(b[i + 1]);
        let (t, es) = s1.two_sum(p);
        s1 = t;
        c1 += ep + es;
        i += 2;
    }
    if i < n {
        let (p, ep) = a[i].two_prod(b[i]);
        let (t, es) = s0.two_sum(p);
        s0 = t;
        c0 += ep + es;
    }
    let (s, e) = s0.two_sum(s1);
    s + ((c0 + c1) + e)
}

impl Constraint<'_> {
    /// [`Constraint::next`] in every lane, for flights without an acceleration: `p` is the
    /// constraint's [`super::constraint::Table`] row in each lane, `coords` its coordinates'
    /// bits, `n` scratch space.
    #[inline(always)]
    pub(super) fn next_lanes<const L: usize>(
        &self,
        p: &[Pack<L>],
        coords: u64,
        q: &[Pack<L>],
        v: &[Pack<L>],
        n: &mut [Pack<L>],
    ) -> Crossing<L> {
        // Compiled for each size of a point (a plane has none), its loops unrolled.
        match self.first.len() {
            2 => self.next_d::<L, 2>(p, coords, q, v, n),
            3 => self.next_d::<L, 3>(p, coords, q, v, n),
            _ => self.next_d::<L, 1>(p, coords, q, v, n),
        }
    }

    #[inline(always)]
    fn next_d<const L: usize, const D: usize>(
        &self,
        p: &[Pack<L>],
        coords: u64,
        q: &[Pack<L>],
        v: &[Pack<L>],
        n: &mut [Pack<L>],
    ) -> Crossing<L> {
        let d = D;
        let (zero, one, inf) = (
            Pack::splat(0.0),
            Pack::splat(1.0),
            Pack::splat(f64::INFINITY),
        );
        match self.kind {
            Kind::Plane => {
                let m = q.len();
                let (mut c0, mut c1) = (zero, zero);
                let mut bits = if m > 64 { u64::MAX } else { coords };
                while bits != 0 {
                    let j = bits.trailing_zeros() as usize;
                    if j >= m {
                        break;
                    }
                    c0 += p[j] * q[j];
                    c1 += p[j] * v[j];
                    bits &= bits - 1;
                }
                let c0 = c0 - p[m];
                // A line: struck now, at its root, or never.
                let never = !c1.lt(zero);
                let now = !never & c0.le(zero);
                let at = !never & !now & c0.gt(zero);
                Crossing {
                    now,
                    tau: at.select(c0 / -c1, inf),
                    odd: Lanes::splat(false),
                }
            }
            Kind::Distance => {
                let r = p[d];
                let mut poly = Quadratic::new(0.0);
                for j in 0..d {
                    let i = self.first[j];
                    let (x0, x1) = match self.second.get(j) {
                        Some(&k) => (q[i] - q[k], v[i] - v[k]),
                        None => (q[i] - p[j], v[i]),
                    };
                    poly.add_square(one, x0, x1);
                }
                poly.c[0] = poly.c[0] - r * r;
                let scale = Pack::splat(2.0) * r * r + poly.c[0].abs();
                poly.crossing(scale)
            }
            Kind::Inside => {
                let mut poly = Quadratic::new(1.0);
                for j in 0..d {
                    let i = self.first[j];
                    poly.add_square(-p[3 * d + j], q[i] - p[j], v[i]);
                }
                let scale = Pack::splat(2.0) + poly.c[0].abs();
                poly.crossing(scale)
            }
            Kind::Capsule => {
                let phi = self.normal_d::<L, D>(p, q, n);
                let now = phi.le(zero) & dot(n, v).lt(zero);
                let (tau, odd) = self.capsule_entry_lanes::<L, D>(p, q, v);
                Crossing { now, tau, odd }
            }
        }
    }

    /// `Constraint::capsule_entry` in every lane, without an acceleration: the side, and the
    /// one cap its crossing (or the flight's direction) points to.
    #[inline(always)]
    fn capsule_entry_lanes<const L: usize, const D: usize>(
        &self,
        p: &[Pack<L>],
        q: &[Pack<L>],
        v: &[Pack<L>],
    ) -> (Pack<L>, Lanes<L>) {
        let d = D;
        let (zero, inf) = (Pack::splat(0.0), Pack::splat(f64::INFINITY));
        let minus = Pack::splat(-1.0);
        let (a, b, r) = (&p[..d], &p[d..2 * d], p[2 * d]);
        let mut uu = zero;
        let (mut s0, mut s1, mut s2) = (zero, zero, zero); // (p(τ) − a)·u, by powers of τ
        let rr = r * r;
        let mut side = Quadratic {
            c: [rr, zero, zero],
        };
        for j in 0..d {
            let i = self.first[j];
            let u = b[j] - a[j];
            uu += u * u;
            let (w0, w1) = (q[i] - a[j], v[i]);
            s0 += w0 * u;
            s1 += w1 * u;
            s2 += zero * u;
            side.add_square(minus, w0, w1);
        }
        let long = uu.gt(zero);
        let mut with_axis = side;
        with_axis.add_product(s0 / uu, s1 / uu, s0, s1);
        for k in 0..3 {
            side.c[k] = long.select(with_axis.c[k], side.c[k]);
        }
        let slack = Pack::splat(1e-12) * uu;
        // `constraint::toward_b`, in every lane.
        let toward_b = {
            let n = Pack::splat(0.5) * uu - s0;
            let ahead = (n * s1).gt(zero);
            let mut z2 = zero;
            for j in 0..d {
                let i = self.first[j];
                let z = s1 * (q[i] - a[j]) + n * v[i];
                z2 += z * z;
            }
            let inside = (s1 * s1 * (rr + Pack::splat(0.25) * uu)).gt(z2);
            let beyond = !ahead | inside;
            let (pos, still) = (s1.gt(zero), s1.eq(zero));
            long & ((still & n.lt(zero)) | (!still & ((pos & beyond) | (!pos & !beyond))))
        };
        let (t_side, odd_side) = side.boundary_entry(rr + (rr - side.c[0]).abs());
        let s_side = (s2 * t_side + s1) * t_side + s0;
        let mut cap = Quadratic {
            c: [rr, zero, zero],
        };
        for j in 0..d {
            let i = self.first[j];
            cap.add_square(minus, q[i] - toward_b.select(b[j], a[j]), v[i]);
        }
        let (t_cap, odd_cap) = cap.boundary_entry(rr + (rr - cap.c[0]).abs());
        let s_cap = (s2 * t_cap + s1) * t_cap + s0;
        let side_ok = long & s_side.ge(-slack) & s_side.le(uu + slack) & t_side.lt(inf);
        let cap_ok = ((toward_b & s_cap.ge(uu - slack))
            | (!toward_b & (s_cap.le(slack) | uu.eq(zero))))
            & t_cap.lt(inf);
        let best = side_ok.select(t_side, inf);
        let best = cap_ok.select(best.min(t_cap), best);
        (best, (long & odd_side) | odd_cap)
    }

    /// [`Constraint::value_and_normal`] in every lane: `φ`, and its gradient into `n`.
    #[inline(always)]
    pub(super) fn normal_lanes<const L: usize>(
        &self,
        p: &[Pack<L>],
        q: &[Pack<L>],
        n: &mut [Pack<L>],
    ) -> Pack<L> {
        match self.first.len() {
            2 => self.normal_d::<L, 2>(p, q, n),
            3 => self.normal_d::<L, 3>(p, q, n),
            _ => self.normal_d::<L, 1>(p, q, n),
        }
    }

    #[inline(always)]
    fn normal_d<const L: usize, const D: usize>(
        &self,
        p: &[Pack<L>],
        q: &[Pack<L>],
        n: &mut [Pack<L>],
    ) -> Pack<L> {
        let d = D;
        let zero = Pack::splat(0.0);
        match self.kind {
            Kind::Plane => {
                let m = q.len();
                n.copy_from_slice(&p[..m]);
                dot(&p[..m], q) - p[m]
            }
            Kind::Distance => {
                n.fill(zero);
                let r = p[d];
                let mut s = zero;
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
                n.fill(zero);
                let mut s = zero;
                for j in 0..d {
                    let (c, inv_a, inv_a2) = (p[j], p[2 * d + j], p[3 * d + j]);
                    let x = q[self.first[j]] - c;
                    let y = x * inv_a;
                    n[self.first[j]] = -x * inv_a2;
                    s += y * y;
                }
                Pack::splat(1.0) - s
            }
            Kind::Capsule => {
                n.fill(zero);
                let (a, b, r) = (&p[..d], &p[d..2 * d], p[2 * d]);
                let (mut wu, mut uu) = (zero, zero);
                for j in 0..d {
                    let u = b[j] - a[j];
                    wu += (q[self.first[j]] - a[j]) * u;
                    uu += u * u;
                }
                let x = wu / uu;
                let clamped = x.lt(zero).select(zero, x);
                let clamped = clamped
                    .gt(Pack::splat(1.0))
                    .select(Pack::splat(1.0), clamped);
                let s = uu.gt(zero).select(clamped, zero);
                let mut dist2 = zero;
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
}
