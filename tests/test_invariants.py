"""What every impact must satisfy, measured by the tests themselves from the returned values:
energy (e = 1) and its restitution loss, n·v⁺ = −e n·v, G v⁺ = 0, the impulse balance
M Δv + Gᵀλ + n μ = 0, the map applied twice, the impact map P, scale invariance."""

from __future__ import annotations

import carom
import numpy as np
import pytest
from carom import Status
from conftest import (
    METHODS,
    exact_dot,
    exact_kinetic,
    full_mass,
    null_project,
    random_scene,
)

KINDS = [(m, k) for m in (1, 2, 3, 5, 8) for k in range(min(4, m - 1) + 1)]

# |ΔT|/T for e = 1, measured exactly from v, v⁺ and M, on benign scenes
# extended: v is admissible only to rounding, and the exact map then moves T by ~eps too
KINEMATIC_TOL = {"reflect": 1e-14, "extended": 1e-14, "schur": 1e-13, "kkt": 1e-13}
ENERGY_TOL = {"reflect": 1e-14, "extended": 1e-14, "schur": 1e-12, "kkt": 1e-12}


def _run(s, method):
    if method == "extended":
        return carom.impact(s.v, s.normal, precision="extended", **s.kwargs())
    return carom.impact(s.v, s.normal, method=method, **s.kwargs())


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "diag"])
@pytest.mark.parametrize(("m", "k"), KINDS)
@pytest.mark.parametrize("method", ["reflect", "extended", "schur", "kkt"])
def test_elastic_impact_keeps_energy(rng, m, k, dense, method):
    s = random_scene(rng, (12,), m=m, k=k, dense=dense, restitution=1.0)
    r = _run(s, method)
    assert np.all(r.status == Status.OK)
    mm = full_mass(s.mass, s.mass_matrix)
    for i in range(12):
        t0 = exact_kinetic(s.v[i], mm[i])
        t1 = exact_kinetic(r.v[i], mm[i])
        assert abs(float((t1 - t0) / t0)) <= ENERGY_TOL[method], i
    assert np.all(np.abs(r.energy_error) <= 10 * ENERGY_TOL[method])


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "diag"])
@pytest.mark.parametrize(("m", "k"), KINDS)
def test_restitution_loses_the_predicted_energy(rng, m, k, dense):
    """T⁺ − T = −½ (1 − e) μ (n·v) (so e = 0 loses all energy along W n)."""
    s = random_scene(rng, (12,), m=m, k=k, dense=dense)
    s.restitution[:3] = 0.0
    r = carom.impact(s.v, s.normal, **s.kwargs())
    assert np.all(r.status == Status.OK)
    mm = full_mass(s.mass, s.mass_matrix)
    for i in range(12):
        t0 = exact_kinetic(s.v[i], mm[i])  # 2T
        t1 = exact_kinetic(r.v[i], mm[i])
        e = s.restitution[i]
        predicted = -(1 - e) * float(r.mu[i]) * float(s.normal[i] @ s.v[i])  # 2ΔT
        assert predicted < 0 or e == 1
        assert abs(float(t1 - t0) - predicted) <= 1e-14 * float(t0), i


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "diag"])
@pytest.mark.parametrize(("m", "k"), KINDS)
@pytest.mark.parametrize("method", METHODS)
def test_kinematic_conditions_and_impulse_balance(rng, m, k, dense, method):
    s = random_scene(rng, (16,), m=m, k=k, dense=dense)
    r = carom.impact(s.v, s.normal, method=method, **s.kwargs())
    assert np.all(r.status == Status.OK)
    mm = full_mass(s.mass, s.mass_matrix)
    g = s.bilateral if k else np.zeros((16, 0, m))
    for i in range(16):
        n, v, vp, e = s.normal[i], s.v[i], r.v[i], s.restitution[i]
        nv = float(exact_dot(n, v))
        scale = np.linalg.norm(n) * np.linalg.norm(v)
        # the constraint is left at the reversed normal speed: n·v⁺ = −e n·v < ... ≥ 0
        # (the textbook methods, LU/Cholesky of the whole system, earn a 10× looser bound)
        assert abs(float(exact_dot(n, vp)) + e * nv) <= KINEMATIC_TOL[method] * scale
        assert float(exact_dot(n, vp)) >= -1e-14 * scale  # kinematically admissible (§2)
        # the bilateral constraints are kept
        for j in range(k):
            gv = float(exact_dot(g[i, j], vp))
            assert abs(gv) <= KINEMATIC_TOL[method] * np.linalg.norm(g[i, j]) * np.linalg.norm(v)
        # M Δv + Gᵀλ + n μ = 0 (eq. 2.2)
        terms = [mm[i] @ r.dv[i], g[i].T @ r.lam[i], n * r.mu[i]]
        residual = np.abs(sum(terms)).max()
        size = max(np.abs(t).max() for t in terms)
        assert residual <= 1e-13 * size, (i, residual / size)
        # μ < 0 on an impact; dv is the returned jump, consistent with v⁺ − v
        assert r.mu[i] < 0
        np.testing.assert_allclose(vp - v, r.dv[i], rtol=0, atol=4e-16 * np.abs(vp).max())


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "diag"])
@pytest.mark.parametrize(("m", "k"), KINDS)
def test_second_impact_with_reversed_normal_undoes_the_first(rng, m, k, dense):
    """e = 1: the reflection is an involution. Striking −n with v⁺ gives back v."""
    s = random_scene(rng, (16,), m=m, k=k, dense=dense, restitution=1.0)
    kw = s.kwargs()
    r1 = carom.impact(s.v, s.normal, **kw)
    r2 = carom.impact(r1.v, -s.normal, **kw)
    assert np.all(r1.status == Status.OK) and np.all(r2.status == Status.OK)
    err = np.linalg.norm(r2.v - s.v, axis=-1) / np.linalg.norm(s.v, axis=-1)
    assert np.all(err <= 1e-14 * np.maximum(1, r1.cond)), err.max()
    # the second impulse (−n) μ₂ cancels the first n μ₁: μ₂ = μ₁
    np.testing.assert_allclose(r2.mu, r1.mu, rtol=1e-13)


# ---------------------------------------------------------------------------------------
# The impact map


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "diag"])
@pytest.mark.parametrize(("m", "k"), KINDS)
def test_impact_map_reproduces_impact(rng, m, k, dense):
    s = random_scene(rng, (10,), m=m, k=k, dense=dense)
    kw = s.kwargs()
    p = carom.impact_map(s.normal, **kw)
    assert p.shape == (10, m, m)
    r = carom.impact(s.v, s.normal, **kw)
    pv = np.einsum("nij,nj->ni", p, s.v)
    err = np.linalg.norm(pv - r.v, axis=-1) / np.linalg.norm(s.v, axis=-1)
    assert np.all(err <= 1e-13 * np.maximum(1, r.cond)), err.max()
    # with return_status: same P, status OK
    p2, st = carom.impact_map(s.normal, return_status=True, **kw)
    np.testing.assert_array_equal(p2, p)
    assert st.dtype == np.uint8 and np.all(st == Status.OK)


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "diag"])
@pytest.mark.parametrize(("m", "k"), KINDS)
def test_impact_map_structure(rng, m, k, dense):
    """e = 1: PᵀMP = M on the null space of G (orthogonal in the kinetic metric) and P² = I
    there; e = 0: P² = P; P keeps G v = 0; P (M⁻¹-projected n) = −e (same)."""
    s = random_scene(rng, (8,), m=m, k=k, dense=dense)
    mm = full_mass(s.mass, s.mass_matrix)
    for e in (1.0, 0.0, 0.3):
        p = carom.impact_map(s.normal, restitution=e, bilateral=s.bilateral, **s.mass_kw())
        for i in range(8):
            g = None if s.bilateral is None else s.bilateral[i]
            z = null_project(np.eye(m)[: m - k], g)
            if g is not None:  # orthonormal basis of the null space of G (rows of z)
                z = np.linalg.qr(z.T)[0].T
            pz = p[i] @ z.T
            if g is not None:
                assert np.abs(g @ pz).max() <= 1e-13 * np.abs(g).max()
            # the jump direction W n (in null(G)): P maps it to −e times itself
            w = np.linalg.solve(mm[i], s.normal[i])
            if g is not None:
                mg = np.linalg.solve(mm[i], g.T)
                w = w - mg @ np.linalg.solve(g @ mg, g @ w)
            np.testing.assert_allclose(p[i] @ w, -e * w, rtol=0, atol=1e-13 * np.abs(w).max())
            if e == 1.0:
                lhs = pz.T @ mm[i] @ pz
                rhs = z @ mm[i] @ z.T
                np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-13 * np.abs(rhs).max())
                np.testing.assert_allclose(p[i] @ pz, z.T, rtol=0, atol=1e-13)
            if e == 0.0:
                np.testing.assert_allclose(p[i] @ pz, pz, rtol=0, atol=1e-13)


def test_impact_map_broadcasts_and_keeps_float32(rng):
    m = 4
    g = rng.standard_normal((3, 1, 1, m))
    n = rng.standard_normal((1, 5, m))
    mass = rng.uniform(0.5, 2, (5, m))
    e = rng.uniform(0, 1, (3, 5))
    p = carom.impact_map(n, mass=mass, bilateral=g, restitution=e)
    assert p.shape == (3, 5, m, m)
    for i, j in np.ndindex(3, 5):
        one = carom.impact_map(n[0, j], mass=mass[j], bilateral=g[i, 0], restitution=e[i, j])
        np.testing.assert_allclose(p[i, j], one, rtol=0, atol=1e-15 * np.abs(one).max())
    p32 = carom.impact_map(n[0].astype(np.float32), mass=mass.astype(np.float32), restitution=0.5)
    assert p32.dtype == np.float32 and p32.shape == (5, m, m)
    p64 = carom.impact_map(n[0], mass=mass, restitution=0.5)
    np.testing.assert_allclose(p32, p64, rtol=0, atol=1e-5 * np.abs(p64).max())


# ---------------------------------------------------------------------------------------
# Scale invariance: the map is invariant to scaling n, each row of G and M by positive
# factors and linear in v. carom pre-scales by powers of two, so a power-of-two scaling
# must give the same bits, and extreme scalings must not overflow.


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "diag"])
@pytest.mark.parametrize("k", [0, 2])
def test_power_of_two_scaling_is_exact(rng, dense, k):
    s = random_scene(rng, (20,), m=5, k=k, dense=dense)
    base = carom.impact(s.v, s.normal, **s.kwargs())
    mkey = "mass" if not dense else "mass_matrix"
    for pn, pm, pv, pg in [
        (300, 0, 0, 0),
        (-300, 0, 0, 0),
        (0, 500, 0, 0),
        (0, -500, 0, 0),
        (0, 0, 400, 0),
        (0, 0, -400, 0),
        (0, 0, 0, 600),
        (7, -9, 11, -13),
    ]:
        kw = s.kwargs()
        kw[mkey] = kw[mkey] * 2.0**pm
        if k:
            row_scale = 2.0 ** (pg * np.array([1, -1]))
            kw["bilateral"] = kw["bilateral"] * row_scale[:, None]
        r = carom.impact(s.v * 2.0**pv, s.normal * 2.0**pn, **kw)
        assert np.all(r.status == Status.OK)
        np.testing.assert_array_equal(r.v, base.v * 2.0**pv)
        np.testing.assert_array_equal(r.dv, base.dv * 2.0**pv)
        # M Δv + Gᵀλ + n μ = 0 fixes how μ and λ scale
        np.testing.assert_array_equal(r.mu, base.mu * 2.0 ** (pm + pv - pn))
        if k:
            np.testing.assert_array_equal(r.lam, base.lam * 2.0 ** (pm + pv) / row_scale)
        np.testing.assert_array_equal(r.cond, base.cond)


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "diag"])
def test_extreme_magnitudes_do_not_overflow(rng, dense):
    s = random_scene(rng, (20,), m=6, k=2, dense=dense)
    base = carom.impact(s.v, s.normal, **s.kwargs())
    mkey = "mass" if not dense else "mass_matrix"
    for fn, fm, fg in [
        (1e200, 1.0, 1.0),
        (1e-200, 1.0, 1.0),
        (1.0, 1e250, 1.0),
        (1.0, 1e-250, 1.0),
        (1.0, 1.0, 1e-280),
        (3e160, 7e-170, 1e180),
    ]:
        kw = s.kwargs()
        kw[mkey] = kw[mkey] * fm
        kw["bilateral"] = kw["bilateral"] * np.array([fg, 1.0])[:, None]
        with np.errstate(all="raise"):
            r = carom.impact(s.v, s.normal * fn, **kw)
        assert np.all(r.status == Status.OK), (fn, fm, fg)
        assert np.all(np.isfinite(r.v)) and np.all(np.isfinite(r.mu))
        err = np.linalg.norm(r.dv - base.dv, axis=-1) / np.linalg.norm(base.dv, axis=-1)
        assert np.all(err <= 1e-13), (fn, fm, fg, err.max())
        np.testing.assert_allclose(r.mu, base.mu * fm / fn, rtol=1e-13)
        assert np.all(np.abs(r.energy_error) <= 1e-13)
        p = carom.impact_map(s.normal * fn, **kw)
        assert np.all(np.isfinite(p))
        pv = np.einsum("nij,nj->ni", p, s.v)
        np.testing.assert_allclose(pv, base.v, rtol=0, atol=1e-12 * np.abs(base.v).max())


@pytest.mark.parametrize("light", [1e-16, 1e-18])
@pytest.mark.parametrize("e", [0.0, 1.0])
def test_accepted_impact_never_drives_into_the_constraint(light, e):
    """An impact carom accepts (status OK: G v within the admissibility tolerance, measured
    as a cosine in the kinetic metric) must still push the system out: μ < 0 and
    n·v⁺ = −e n·v, as P v (impact_map) does. Here a near-massless coordinate makes
    |G v| = 1 a metric cosine of ~1e-9, inside the default tolerance."""
    v = np.array([0.0, 1.0, -3.0, 1.0])
    n = np.array([0.0, 0.0, 1.0, 2.0])
    g = np.array([[0.0, 1.0, 1.0, 1.0]])
    mass = np.array([1.0, 1.0, 1.0, light])
    assert n @ v == -1.0
    r = carom.impact(v, n, mass=mass, bilateral=g, restitution=e)
    if r.status != Status.OK:
        assert r.status in (Status.INADMISSIBLE, Status.SEPARATING)
        return
    assert r.mu < 0
    assert n @ r.v == pytest.approx(-e * (n @ v), abs=1e-9)
    p = carom.impact_map(n, mass=mass, bilateral=g, restitution=e)
    np.testing.assert_allclose(r.v, p @ v, rtol=0, atol=1e-9)


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "diag"])
@pytest.mark.parametrize("k", [0, 1, 2])
@pytest.mark.parametrize("shift", [-140, -130, 100])
def test_float32_operands_at_the_ends_of_the_range(rng, k, dense, shift):
    """float32 normals and velocities scaled by 2^shift (subnormal for −140, −130; near
    overflow for +100) give the unscaled impact's answer, scaled: the power-of-two loading
    must not overflow its own scale factor."""
    s = random_scene(rng, (20,), m=5, k=k, dense=dense)
    kw = {name: np.asarray(a, np.float32) for name, a in s.kwargs().items()}
    v, n = s.v.astype(np.float32), s.normal.astype(np.float32)
    f = np.float32(2.0**shift)
    sv = np.float32(2.0 ** (shift // 4))  # v scaled a little, so that v⁺ stays representable
    n = (n * f) / f  # what is left of n at that scale (subnormals keep fewer bits)
    base = carom.impact(v, n, **kw)
    r = carom.impact(v * sv, n * f, **kw)
    np.testing.assert_array_equal(np.asarray(r.status), np.asarray(base.status))
    ok = np.asarray(base.status) == 0
    assert ok.any()
    np.testing.assert_allclose(
        r.v[ok] / sv, base.v[ok], rtol=2e-5, atol=2e-5 * np.abs(base.v[ok]).max()
    )
