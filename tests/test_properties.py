"""Hypothesis property tests: the invariants on random well-conditioned scenes of random
size and scale, and robustness (never raise, finite results or a flag) on arbitrary input."""

from __future__ import annotations

import carom
import numpy as np
from carom import Status, reference
from conftest import exact_dot, exact_kinetic, full_mass, random_scene
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp


@st.composite
def scenes(draw, max_batch=6):
    seed = draw(st.integers(0, 2**32 - 1))
    m = draw(st.integers(1, 8))
    k = draw(st.integers(0, min(4, m - 1)))
    dense = draw(st.booleans())
    batch = draw(st.integers(1, max_batch))
    elastic = draw(st.booleans())
    rng = np.random.default_rng(seed)
    s = random_scene(rng, (batch,), m=m, k=k, dense=dense, restitution=1.0 if elastic else None)
    # the problem is invariant to the scale of n, of M, of each row of G (and linear in v):
    # draw scales far from 1 to exercise the pre-scaling
    sn, sm, sv = (2.0 ** draw(st.integers(-60, 60)) * draw(st.floats(1, 2)) for _ in range(3))
    s.normal = s.normal * sn
    s.v = s.v * sv
    if dense:
        s.mass_matrix = s.mass_matrix * sm
    else:
        s.mass = s.mass * sm
    if k:
        s.bilateral = s.bilateral * 10.0 ** rng.uniform(-30, 30, (batch, k, 1))
    return s


@given(s=scenes())
def test_invariants_hold(s):
    r = carom.impact(s.v, s.normal, **s.kwargs())
    assert np.all(r.status == Status.OK)
    mm = full_mass(s.mass, s.mass_matrix)
    e = np.broadcast_to(s.restitution, r.mu.shape)
    g = s.bilateral if s.k else np.zeros(r.mu.shape + (0, s.m))
    for i in range(r.mu.shape[0]):
        c = max(1.0, float(r.cond[i]))
        v, vp, n = s.v[i], r.v[i], s.normal[i]
        scale = np.linalg.norm(n) * np.linalg.norm(v)
        # n·v⁺ = −e n·v
        assert abs(float(exact_dot(n, vp) + e[i] * exact_dot(n, v))) <= 1e-14 * c * scale
        # G v⁺ = 0
        for j in range(s.k):
            gv = float(exact_dot(g[i, j], vp))
            assert abs(gv) <= 1e-14 * c * np.linalg.norm(g[i, j]) * np.linalg.norm(v)
        # energy: kept for e = 1, lost as predicted otherwise
        t0 = exact_kinetic(v, mm[i])
        t1 = exact_kinetic(vp, mm[i])
        loss = -(1 - e[i]) * float(r.mu[i]) * float(exact_dot(n, v))
        assert abs(float(t1 - t0) - loss) <= 1e-14 * c * float(t0)
        # M Δv + Gᵀλ + n μ = 0
        terms = [mm[i] @ r.dv[i], g[i].T @ r.lam[i], n * r.mu[i]]
        size = max(np.abs(t).max() for t in terms)
        assert np.abs(sum(terms)).max() <= 1e-13 * c * size
    assert np.all(np.abs(r.energy_error) <= 1e-13 * np.maximum(1, r.cond))


@given(s=scenes())
def test_agrees_with_reference_and_extended(s):
    kw = s.kwargs()
    r = carom.impact(s.v, s.normal, **kw)
    ref = reference.impact(s.v, s.normal, **kw)
    ext = carom.impact(s.v, s.normal, precision="extended", **kw)
    np.testing.assert_array_equal(r.status, ref.status)
    np.testing.assert_array_equal(ext.status, ref.status)
    bound = 1e-10 * np.maximum(1, ref.cond)
    for got in (r, ext):
        err = np.linalg.norm(got.dv - ref.dv, axis=-1) / np.linalg.norm(ref.dv, axis=-1)
        assert np.all(err <= bound)
        assert np.all(np.abs(got.mu - ref.mu) <= bound * np.abs(ref.mu))
    # extended is at least as close to working as working is to the reference
    err = np.linalg.norm(r.dv - ext.dv, axis=-1) / np.linalg.norm(ext.dv, axis=-1)
    assert np.all(err <= 1e-12 * np.maximum(1, r.cond))


@given(s=scenes(max_batch=3))
def test_map_reproduces_impact(s):
    kw = s.kwargs()
    p = carom.impact_map(s.normal, **kw)
    r = carom.impact(s.v, s.normal, **kw)
    pv = np.einsum("nij,nj->ni", p, s.v)
    err = np.linalg.norm(pv - r.v, axis=-1) / np.linalg.norm(s.v, axis=-1)
    # P has entries up to ~|n||Wn|/(nᵀWn): measured against the size of the product terms
    size = np.einsum("nij,nj->ni", np.abs(p), np.abs(s.v)).max(-1) / np.linalg.norm(s.v, axis=-1)
    assert np.all(err <= 1e-13 * np.maximum(1, size) * np.maximum(1, r.cond))


@given(s=scenes(max_batch=4), method=st.sampled_from(["schur", "kkt"]))
def test_comparison_methods_agree_on_benign_scenes(s, method):
    kw = s.kwargs()
    r = carom.impact(s.v, s.normal, **kw)
    other = carom.impact(s.v, s.normal, method=method, **kw)
    np.testing.assert_array_equal(other.status, r.status)
    err = np.linalg.norm(other.dv - r.dv, axis=-1) / np.linalg.norm(r.dv, axis=-1)
    assert np.all(err <= 1e-9 * np.maximum(1, r.cond) ** 2)


# ---------------------------------------------------------------------------------------
# robustness on arbitrary finite input


def _arrays(shape, dtype, lo, hi):
    lo, hi = float(dtype(lo)), float(dtype(hi))
    values = st.floats(
        min_value=lo,
        max_value=hi,
        allow_nan=False,
        allow_infinity=False,
        width=dtype().itemsize * 8,
    )
    signed = st.one_of(values, values.map(lambda x: -x), st.just(0.0))
    return hnp.arrays(dtype, shape, elements=signed)


@st.composite
def raw_problems(draw):
    dtype = draw(st.sampled_from([np.float64, np.float32]))
    # magnitudes chosen so that the true v⁺, μ, λ are representable (μ ~ |v| m / |n|)
    lo, hi = (1e-20, 1e20) if dtype == np.float32 else (1e-150, 1e150)
    m = draw(st.integers(1, 5))
    k = draw(st.integers(0, m - 1))
    batch = draw(st.integers(1, 4))
    v = draw(_arrays((batch, m), dtype, lo, hi))
    n = draw(_arrays((batch, m), dtype, 1e-3, 1e3))
    dense = draw(st.booleans())
    # masses within 1e±6 (with zeros and negatives): the true result then stays
    # representable (|Δv| ≲ |v| sqrt(max m / min m)), so a non-finite output is a bug
    if dense:
        mass = draw(_arrays((batch, m, m), dtype, 1e-3, 1e3))
        if draw(st.booleans()):  # symmetric, often positive definite
            mass = mass @ np.swapaxes(mass, -1, -2)
        mkw = {"mass_matrix": mass}
    else:
        mkw = {"mass": np.abs(draw(_arrays((batch, m), dtype, 1e-6, 1e6)))}
    g = draw(_arrays((batch, k, m), dtype, 1e-3, 1e3)) if k else None
    e = draw(st.floats(0, 1))
    return v, n, mkw, g, e


@given(problem=raw_problems(), method=st.sampled_from(["reflect", "schur", "kkt"]))
def test_arbitrary_finite_input_never_raises(problem, method):
    v, n, mkw, g, e = problem
    finite = all(np.all(np.isfinite(a)) for a in [v, n, *mkw.values()])
    r = carom.impact(v, n, bilateral=g, restitution=e, method=method, **mkw)
    assert set(np.unique(r.status)) <= {int(s) for s in Status}
    flagged = r.status != Status.OK
    np.testing.assert_array_equal(r.v[flagged], v[flagged])
    assert np.all(r.dv[flagged] == 0) and np.all(r.mu[flagged] == 0)
    assert np.all(r.lam[flagged] == 0) and np.all(r.cond[flagged] == 0)
    if finite:
        assert np.all(r.status != Status.NONFINITE)
        ok = ~flagged
        for f in ("v", "dv", "mu", "lam", "cond"):
            assert np.all(np.isfinite(getattr(r, f)[ok])), f
        assert np.all(r.mu[ok] < 0)
