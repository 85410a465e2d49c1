"""carom (Rust) against the NumPy oracle, an independent per-impact KKT solve, and 60-digit
truth: every kind of scene, broadcasting, dtype, method and precision."""

from __future__ import annotations

import carom
import numpy as np
import pytest
from carom import Status, reference, truth
from conftest import (
    METHODS,
    Scene,
    approaching,
    exact_admissible_scene,
    full_mass,
    null_project,
    random_scene,
    rel_err,
    solve_one,
    spd,
)

# Tolerances (normwise relative) on well-conditioned random scenes.
TOL64 = 1e-10
TOL32 = 1e-4
TOL32_WEAK = 1e-3  # schur/kkt in float32: the squared conditioning of forming GM⁻¹Gᵀ
TOL32_EXT = 3e-7  # float32 in, float64 kernel, rounded once at the end: ~1 ulp

KINDS = [(m, k) for k in range(5) for m in sorted({k + 1, 6, 8}) if m > k]


def _rel_rows(a, b):
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return np.linalg.norm(a - b, axis=-1) / np.maximum(np.linalg.norm(b, axis=-1), 1e-300)


def _compare(r, ref, tol, what):
    """Per impact: normwise relative error ≤ tol · max(1, cond), cond = ‖ñ‖/‖p‖ from the
    oracle (the docs: ``cond · eps`` bounds the relative error to expect)."""
    assert r.status.shape == ref.status.shape
    np.testing.assert_array_equal(r.status, ref.status, err_msg=f"{what}: status")
    ok = ref.status == Status.OK
    assert ok.any(), "scene generator produced no impact"
    bound = tol * np.maximum(1.0, ref.cond[ok])
    for f in ("v", "dv"):
        err = _rel_rows(getattr(r, f)[ok], getattr(ref, f)[ok])
        assert np.all(err <= bound), f"{what}: {f} error {err.max():.3g}"
    mu_err = np.abs(r.mu[ok] - ref.mu[ok]) / np.abs(ref.mu[ok])
    assert np.all(mu_err <= bound), f"{what}: mu error {mu_err.max():.3g}"
    if r.lam.shape[-1]:
        lam_scale = np.linalg.norm(ref.lam[ok], axis=-1) + np.abs(ref.mu[ok])
        err = np.linalg.norm(r.lam[ok].astype(np.float64) - ref.lam[ok], axis=-1)
        assert np.all(err <= bound * lam_scale), f"{what}: lam"
    # everything not OK is returned untouched
    np.testing.assert_array_equal(r.v[~ok], ref.v[~ok])


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "diag"])
@pytest.mark.parametrize(("m", "k"), KINDS)
@pytest.mark.parametrize("method", METHODS)
def test_float64_matches_reference(rng, m, k, dense, method):
    s = random_scene(rng, (40,), m=m, k=k, dense=dense)
    r = carom.impact(s.v, s.normal, method=method, **s.kwargs())
    ref = reference.impact(s.v, s.normal, **s.kwargs())
    assert r.v.dtype == np.float64
    _compare(r, ref, TOL64, f"{method} m={m} k={k}")
    # energy_error is measured on the returned values: rounding level for a good result
    assert np.all(np.abs(r.energy_error) <= (1e-13 if method == "reflect" else 1e-11))
    assert np.all(r.cond >= 1 - 1e-12)


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "diag"])
@pytest.mark.parametrize(("m", "k"), KINDS)
def test_extended_float64_matches_reference(rng, m, k, dense):
    s = random_scene(rng, (30,), m=m, k=k, dense=dense)
    r = carom.impact(s.v, s.normal, precision="extended", **s.kwargs())
    ref = reference.impact(s.v, s.normal, **s.kwargs())
    _compare(r, ref, TOL64, f"extended m={m} k={k}")
    w = carom.impact(s.v, s.normal, **s.kwargs())
    assert rel_err(r.dv, w.dv) <= TOL64


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "diag"])
@pytest.mark.parametrize(("m", "k"), KINDS)
@pytest.mark.parametrize(
    ("method", "precision", "tol"),
    [
        ("reflect", "working", TOL32),
        ("schur", "working", TOL32_WEAK),
        ("kkt", "working", TOL32_WEAK),
    ]
    + [(mt, "extended", TOL32_EXT) for mt in METHODS],
)
def test_float32_matches_reference(rng, m, k, dense, method, precision, tol):
    # G v = 0 exactly in float32, so that the float32 problem has one exact answer
    s32 = exact_admissible_scene(rng, (40,), m=m, k=k, dense=dense).astype(np.float32)
    r = carom.impact(s32.v, s32.normal, method=method, precision=precision, **s32.kwargs())
    for f in ("v", "dv", "mu", "lam", "energy_error", "cond"):
        assert getattr(r, f).dtype == np.float32, f
    # The oracle: the same float32 inputs, solved in float64 (the exact problem carom got).
    s64 = s32.astype(np.float64)
    ref = reference.impact(s64.v, s64.normal, admissible_tol=1e-3, **s64.kwargs())
    _compare(r, ref, tol, f"{method}/{precision} float32 m={m} k={k}")
    assert np.all(np.abs(r.energy_error) <= (1e-5 if method == "reflect" else 1e-4))


def _broadcast_oracle(v, normal, mm, g, e):
    """Independent per-impact solve over the NumPy-broadcast batch shape."""
    m = v.shape[-1]
    shapes = [v.shape[:-1], normal.shape[:-1], mm.shape[:-2], np.shape(e)]
    if g is not None:
        shapes.append(g.shape[:-2])
    b = np.broadcast_shapes(*shapes)
    vb = np.broadcast_to(v, b + (m,))
    nb = np.broadcast_to(normal, b + (m,))
    mb = np.broadcast_to(mm, b + (m, m))
    eb = np.broadcast_to(e, b)
    gb = None if g is None else np.broadcast_to(g, b + g.shape[-2:])
    out_v = np.empty(b + (m,))
    out_mu = np.empty(b)
    sep = np.empty(b, bool)
    for i in np.ndindex(*b):
        one = solve_one(vb[i], nb[i], mb[i], None if gb is None else gb[i], eb[i])
        out_v[i], out_mu[i], sep[i] = one.v, one.mu, one.separating
    return b, out_v, out_mu, sep


def _broadcast_cases(rng, m=5, k=2):
    cases = {}
    # one dense M for the whole batch, per-impact G, v and n
    s = random_scene(rng, (12,), m=m, k=k)
    cases["shared_M"] = (s.v, s.normal, {"mass_matrix": spd(rng, m)}, s.bilateral, s.restitution)
    # one G for the whole batch, per-impact diagonal masses
    g = rng.standard_normal((k, m))
    v = null_project(rng.standard_normal((12, m)), g)
    n = approaching(rng.standard_normal((12, m)), v)
    cases["shared_G"] = (v, n, {"mass": rng.uniform(0.5, 2, (12, m))}, g, 0.7)
    # shared v and n, per-impact dense M and restitution
    g = rng.standard_normal((k, m))
    v = null_project(rng.standard_normal(m), g)
    n = approaching(rng.standard_normal(m), v)
    cases["shared_v_n"] = (v, n, {"mass_matrix": spd(rng, m, (9,))}, g, rng.uniform(0, 1, 9))
    # partial broadcasting: (5,1) against (1,7) and (7,)
    g = rng.standard_normal((5, 1, k, m))
    v = null_project(rng.standard_normal((5, 1, m)), g)
    n = rng.standard_normal((1, 7, m))  # n·v of either sign: some impacts separate
    cases["partial"] = (v, n, {"mass": rng.uniform(0.5, 2, (7, m))}, g, rng.uniform(0, 1, (5, 7)))
    # batched M (3,1) with v (3,4) and a shared G
    g = rng.standard_normal((k, m))
    v = null_project(rng.standard_normal((3, 4, m)), g)
    n = approaching(rng.standard_normal((3, 4, m)), v)
    cases["M_3x1"] = (v, n, {"mass_matrix": spd(rng, m, (3, 1))}, g, 1.0)
    # only the restitution varies
    v = np.array([1.0, -0.5, 0.25, 0.0, 2.0])[:m]
    n = approaching(rng.standard_normal(m), v)
    cases["only_e"] = (v, n, {"mass": rng.uniform(0.5, 2, m)}, None, np.linspace(0, 1, 11))
    # leading singleton dimensions everywhere
    g = rng.standard_normal((1, k, m))
    v = null_project(rng.standard_normal((1, 1, m)), g)
    n = approaching(rng.standard_normal(m), v[0, 0])
    cases["singletons"] = (v, n, {"mass_matrix": spd(rng, m, (1,))}, g, np.array([[0.5]]))
    return cases


@pytest.mark.parametrize(
    "case",
    ["shared_M", "shared_G", "shared_v_n", "partial", "M_3x1", "only_e", "singletons"],
)
@pytest.mark.parametrize("method", METHODS)
def test_broadcasting_matches_independent_solve(rng, case, method):
    v, n, mkw, g, e = _broadcast_cases(rng)[case]
    mm = full_mass(**mkw)
    b, ov, omu, sep = _broadcast_oracle(v, n, mm, g, e)
    kw = dict(mkw, restitution=e)
    if g is not None:
        kw["bilateral"] = g
    r = carom.impact(v, n, method=method, **kw)
    assert r.shape == b
    assert r.v.shape == b + (v.shape[-1],)
    assert r.lam.shape == b + (0 if g is None else g.shape[-2],)
    np.testing.assert_array_equal(r.status == Status.SEPARATING, sep)
    np.testing.assert_array_equal(np.isin(r.status, [Status.OK, Status.SEPARATING]), True)
    assert rel_err(r.v, ov) <= TOL64
    ok = ~sep
    assert rel_err(r.mu[ok], omu[ok], axis=None) <= TOL64
    if ok.any():
        _compare(r, reference.impact(v, n, **kw), TOL64, case)


# ---------------------------------------------------------------------------------------
# Against 60-digit truth


def _truth_scenes(rng, count):
    """Benign single impacts, m ≤ 8, k ≤ 4, half of them with G v = 0 exactly."""
    out = []
    for i in range(count):
        m = int(rng.integers(1, 9))
        k = int(rng.integers(0, min(4, m - 1) + 1))
        dense = bool(i % 2)
        make = exact_admissible_scene if i % 4 >= 2 else random_scene
        out.append(make(rng, (), m=m, k=k, dense=dense))
    return out


def _truth_of(s: Scene):
    e = float(s.restitution)
    return truth.exact(s.v, s.normal, bilateral=s.bilateral, restitution=e, **s.mass_kw())


def test_reference_matches_truth(rng):
    worst = 0.0
    for s in _truth_scenes(rng, 30):
        t = _truth_of(s)
        r = reference.impact(s.v, s.normal, **s.kwargs())
        assert r.status == Status.OK
        err = truth.energy_norm_error(r.dv, t, **s.mass_kw())
        worst = max(worst, err)
        assert abs(float(r.mu) - t.mu) <= 1e-11 * abs(t.mu)
    assert worst <= 1e-11


@pytest.mark.parametrize(
    ("method", "precision", "tol"),
    [("reflect", "working", 1e-12), ("schur", "working", 1e-12), ("kkt", "working", 1e-12)]
    + [("reflect", "extended", 1e-15)],
)
def test_methods_match_truth(rng, method, precision, tol):
    for s in _truth_scenes(rng, 30):
        t = _truth_of(s)
        r = carom.impact(s.v, s.normal, method=method, precision=precision, **s.kwargs())
        assert r.status == Status.OK
        err = truth.energy_norm_error(r.dv, t, **s.mass_kw())
        assert err <= tol, (s.m, s.k, err)
        assert abs(float(r.mu) - t.mu) <= tol * abs(t.mu), (s.m, s.k)
        if s.k:
            lam_err = np.linalg.norm(r.lam - t.lam) / (np.linalg.norm(t.lam) + abs(t.mu))
            assert lam_err <= 10 * tol, (s.m, s.k, lam_err)
        # v⁺ = v + Δv rounded: the jump's error plus one rounding per component
        v_err = np.linalg.norm(r.v - t.v)
        assert v_err <= 10 * tol * np.linalg.norm(t.dv) + 2.3e-16 * np.linalg.norm(t.v)


def test_grazing_impact_jump_is_accurate(rng):
    """Design note: with a compensated n·v, Δv and μ stay accurate for grazing impacts
    (n·v ≈ −1e-12 |n||v|) although v⁺ = v + Δv cannot show the change."""
    for _ in range(10):
        m, k = 6, 2
        s = random_scene(rng, (), m=m, k=k, dense=True)
        v = s.v
        # normal nearly orthogonal to v (but not in the span of G)
        n0 = rng.standard_normal(m)
        n0 -= (n0 @ v) / (v @ v) * v
        n = n0 - 1e-12 * np.linalg.norm(n0) / np.linalg.norm(v) * v
        assert n @ v < 0
        t = truth.exact(v, n, mass_matrix=s.mass_matrix, bilateral=s.bilateral)
        r = carom.impact(v, n, mass_matrix=s.mass_matrix, bilateral=s.bilateral)
        assert r.status == Status.OK
        assert truth.energy_norm_error(r.dv, t, mass_matrix=s.mass_matrix) <= 1e-12
        assert abs(float(r.mu) - t.mu) <= 1e-12 * abs(t.mu)
