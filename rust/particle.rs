//! Fast paths for point masses in Cartesian coordinates (diagonal `M`) with no or one
//! bilateral row — the particle scenes that run by the million, where the work per impact is
//! a few dot products and the batch is bound by memory bandwidth.
//!
//! They work in the input's own units, without the power-of-two scaling of the general path,
//! and check afterwards that nothing came near overflow or underflow; if anything did (or
//! anything is flagged), they decline and the general path redoes the impact, which also
//! assigns the status. The formulas are the paper's, in the covector form with
//! `⟨x, y⟩ = Σ xᵢ yᵢ / mᵢ` (the inverse kinetic metric).

use crate::real::Real;

/// What a fast path returns for an impact it solved.
pub struct Solved<T> {
    pub mu: T,
    pub lam: T,
    pub energy_error: T,
    pub cond: T,
}

/// Quantities within these bounds cannot have lost digits to underflow or overflowed.
#[inline(always)]
fn in_range<T: Real>(x: T) -> bool {
    let a = x.abs();
    a > T::ONE.ldexp(-T::MAX_EXP / 2) && a < T::ONE.ldexp(T::MAX_EXP / 2)
}

/// No bilateral rows: `μ = (1+e)(n·v)/Σ nᵢ²/mᵢ`, `Δvᵢ = −μ nᵢ/mᵢ`.
/// `None`: not an ordinary approaching impact in a safe range; use the general path.
#[inline(always)]
pub fn solve_k0<T: Real>(
    v: &[T],
    n: &[T],
    mass: &[T],
    e: T,
    out_v: &mut [T],
    out_dv: &mut [T],
) -> Option<Solved<T>> {
    let mut r2 = T::ZERO;
    let mut t0 = T::ZERO;
    let (mut s, mut c) = (T::ZERO, T::ZERO);
    let mut pos = true;
    for i in 0..v.len() {
        let (vi, ni, mi) = (v[i], n[i], mass[i]);
        pos &= mi > T::ZERO;
        r2 += ni * (ni / mi);
        t0 += mi * vi * vi;
        let (p, ep) = T::two_prod(ni, vi);
        let (t, es) = T::two_sum(s, p);
        s = t;
        c += ep + es;
    }
    let nv = s + c;
    if !(pos && nv < T::ZERO && in_range(r2) && in_range(t0) && in_range(nv)) {
        return None;
    }
    let mu = (T::ONE + e) * nv / r2;
    let mut dt = T::ZERO;
    for i in 0..v.len() {
        let d = -mu * (n[i] / mass[i]);
        let vp = v[i] + d;
        out_dv[i] = d;
        out_v[i] = vp;
        dt += (vp + v[i]) * mass[i] * d;
    }
    let energy_error = (dt + (T::ONE - e) * mu * nv) / t0;
    if !(mu.is_finite() && energy_error.is_finite()) {
        return None;
    }
    Some(Solved {
        mu,
        lam: T::ZERO,
        energy_error,
        cond: T::ONE,
    })
}

/// One bilateral row `g`: the normal projected off `g` in the inverse metric, twice
/// (classical Gram–Schmidt with reorthogonalisation, which is as good as Householder for a
/// single row), then the reflection sized as in [`crate::reflect`].
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn solve_k1<T: Real>(
    v: &[T],
    n: &[T],
    mass: &[T],
    g: &[T],
    e: T,
    admissible_tol: T,
    out_v: &mut [T],
    out_dv: &mut [T],
) -> Option<Solved<T>> {
    let m = v.len();
    let (mut gg, mut gn, mut nn, mut t0, mut gv) = (T::ZERO, T::ZERO, T::ZERO, T::ZERO, T::ZERO);
    let (mut s, mut c) = (T::ZERO, T::ZERO);
    let mut pos = true;
    for i in 0..m {
        let (vi, ni, mi, gi) = (v[i], n[i], mass[i], g[i]);
        pos &= mi > T::ZERO;
        let wi = gi / mi;
        gg += gi * wi;
        gn += ni * wi;
        nn += ni * (ni / mi);
        t0 += mi * vi * vi;
        gv += gi * vi;
        let (p, ep) = T::two_prod(ni, vi);
        let (t, es) = T::two_sum(s, p);
        s = t;
        c += ep + es;
    }
    let nv = s + c;
    let tol = T::from_f64(64.0) * T::EPSILON;
    if !(pos && nv < T::ZERO && in_range(gg) && in_range(nn) && in_range(t0) && in_range(nv)) {
        return None;
    }
    // INADMISSIBLE: |g·v| against ‖L⁻¹g‖ ‖Lᵀv‖.
    if gv.abs() > admissible_tol * (gg * t0).sqrt() {
        return None;
    }
    // p = n − c₁ g, then p ← p − c₂ g: ⟨p, g⟩ = 0 to rounding, whatever the angle.
    let c1 = gn / gg;
    let mut gp = T::ZERO;
    for i in 0..m {
        let pi = n[i] - c1 * g[i];
        gp += pi * (g[i] / mass[i]);
    }
    let c2 = gp / gg;
    let cc = c1 + c2;
    let mut pp = T::ZERO;
    let mut pv = T::ZERO;
    for i in 0..m {
        let pi = (n[i] - c1 * g[i]) - c2 * g[i];
        pp += pi * (pi / mass[i]);
        pv += pi * v[i];
    }
    // DEGENERATE: the normal (nearly) along the row.
    if !(pp > tol * tol * nn) || !in_range(pp) {
        return None;
    }
    // Size of the reflection: n·v (accurate when grazing) unless the projection is so
    // ill-conditioned that p·v (energy-exact) has the smaller error bound.
    let kappa2 = nn / pp;
    let a2sq = nv * nv / pp;
    let size = if kappa2 * a2sq <= t0 { nv } else { pv };
    let mu = (T::ONE + e) * size / pp;
    let mut dt = T::ZERO;
    for i in 0..m {
        let pi = (n[i] - c1 * g[i]) - c2 * g[i];
        let d = -mu * (pi / mass[i]);
        let vp = v[i] + d;
        out_dv[i] = d;
        out_v[i] = vp;
        dt += (vp + v[i]) * mass[i] * d;
    }
    // M Δv + g λ + n μ = 0 with Δv = −μ M⁻¹(n − (c₁+c₂) g)  ⇒  λ = −μ (c₁ + c₂).
    let lam = -mu * cc;
    let energy_error = (dt + (T::ONE - e) * mu * nv) / t0;
    if !(mu.is_finite() && lam.is_finite() && energy_error.is_finite()) {
        return None;
    }
    Some(Solved {
        mu,
        lam,
        energy_error,
        cond: kappa2.sqrt(),
    })
}
