"""carom.montecarlo: statistics right (against NumPy on the same samples, and coverage of
closed-form truths across seeds), reproducible bits, the samplers' laws, errors that name the
chunk, progress, kept outputs, and the CLI."""

from __future__ import annotations

import functools
import math
import os
import signal
import subprocess
import sys
import time
from statistics import NormalDist

import carom
import numpy as np
import pytest
from carom import montecarlo as mc
from carom.montecarlo import experiments
from carom.montecarlo._chunk import generator
from carom.montecarlo._statistics import t_cdf, t_quantile

WALL = experiments.wall()


def _samples(sample, n, chunk, seed=0):
    """The run's samples, chunk by chunk, drawn as the run draws them."""
    out = []
    for i in range(-(-n // chunk)):
        size = min(chunk, n - i * chunk)
        if isinstance(sample, mc.Impacts):
            out.append(sample.draw(sample.key(seed), i * chunk, size))
        else:
            out.append(sample(generator(seed, i), size))
    return out


def _fields(summary, name):
    s = summary[name]
    return s.count, s.missing, s.mean, s.var, s.min, s.max


def assert_same_summary(a, b):
    assert a.names == b.names
    for name in a:
        for x, y in zip(_fields(a, name), _fields(b, name), strict=True):
            assert np.array_equal(x, y, equal_nan=True), name
    assert a.status_counts == b.status_counts
    assert a.outcome_counts == b.outcome_counts


# -------------------------------------------------------------------------------------------
# the statistics against NumPy on the same samples


@pytest.mark.parametrize("chunk", [1000, 4096, 65536])
def test_statistics_match_numpy_on_the_run_samples(chunk):
    ex = experiments.particles(restitution=0.7)
    n = 20_000
    edges = np.linspace(-3, 3, 25)
    s = mc.run(ex.sample, n, chunk=chunk, bins=edges, progress=False, seed=5)
    parts = [carom.impact(**kw) for kw in _samples(ex.sample, n, chunk, seed=5)]
    status = np.concatenate([p.status for p in parts])
    ok = status == carom.Status.OK
    assert s.status_counts[carom.Status.OK] == ok.sum()
    assert sum(s.status_counts.values()) == n
    for name in ("v", "dv", "mu", "energy_error", "cond"):
        x = np.concatenate([np.asarray(getattr(p, name)) for p in parts])[ok]
        st = s[name]
        assert np.all(st.count == len(x))
        np.testing.assert_allclose(st.mean, x.mean(axis=0), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(st.var, x.var(axis=0, ddof=1), rtol=1e-11, atol=1e-30)
        assert np.array_equal(st.min, x.min(axis=0)) and np.array_equal(st.max, x.max(axis=0))
        h = st.histogram
        cols = x.reshape(len(x), -1)
        for j in range(cols.shape[1]):
            want, _ = np.histogram(cols[:, j], edges)
            got = h.counts.reshape(-1, len(edges) - 1)[j]
            assert np.array_equal(got, want), (name, j)
            assert np.ravel(h.under)[j] == np.sum(cols[:, j] < edges[0])
            assert np.ravel(h.over)[j] == np.sum(cols[:, j] > edges[-1])


def test_moments_hold_for_data_with_a_large_offset():
    # Shifted sums and Chan's merge: no cancellation for a mean far from zero.
    def sample(rng, size):
        return {"x": 1e8 + rng.standard_normal(size) * 1e-3}

    n = 50_000
    s = mc.run(sample, n, evaluate=lambda x: {"x": x}, chunk=3000, progress=False)
    x = np.concatenate([d["x"] for d in _samples(sample, n, 3000)])
    assert abs(s["x"].mean - x.mean()) <= 1e-7
    assert s["x"].std == pytest.approx(x.std(ddof=1), rel=1e-6)


def test_non_finite_values_are_left_out_and_counted():
    def observe_x(r):
        x = r["x"].copy()
        x[::7] = np.nan
        x[3::11] = np.inf
        return x

    n = 1000
    s = mc.run(
        lambda rng, size: {"x": rng.random(size)},
        n,
        evaluate=lambda x: {"x": x},
        observe={"x": observe_x},
        chunk=100,
        progress=False,
    )
    x = np.concatenate([observe_x(d) for d in _samples(lambda r, k: {"x": r.random(k)}, n, 100)])
    fin = np.isfinite(x)
    assert s["x"].count == fin.sum() and s["x"].missing == (~fin).sum()
    assert s["x"].mean == pytest.approx(x[fin].mean(), rel=1e-14)
    assert np.isfinite(s["x"].ci()[0])


def test_quantiles_are_close_in_rank():
    def sample(rng, size):
        return {"x": rng.standard_normal(size)}

    n = 200_000
    s = mc.run(sample, n, evaluate=lambda x: {"x": x}, chunk=20_000, quantiles=True, progress=False)
    x = np.sort(np.concatenate([d["x"] for d in _samples(sample, n, 20_000)]))
    for q in (0.001, 0.01, 0.1, 0.5, 0.9, 0.99, 0.999):
        rank = np.searchsorted(x, s["x"].quantile(q)) / n
        # the subsample's sampling error (~sqrt(q(1-q)/40960)) with room
        assert abs(rank - q) <= 5 * math.sqrt(q * (1 - q) / 40_960) + 1e-4, q
    assert s["x"].quantile([0.0, 1.0]).tolist() == pytest.approx([x[0], x[-1]], abs=0.05)
    with pytest.raises(ValueError, match="within"):
        s["x"].quantile(1.5)


def test_quantiles_from_the_histogram_without_a_digest():
    s = mc.run(
        lambda rng, size: {"x": rng.random(size)},
        100_000,
        evaluate=lambda x: {"x": x},
        bins=np.linspace(0, 1, 101),
        progress=False,
    )
    np.testing.assert_allclose(s["x"].quantile([0.1, 0.5, 0.9]), [0.1, 0.5, 0.9], atol=0.01)
    assert np.sum(s["x"].histogram.density * 0.01) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="quantiles=True"):
        mc.run(WALL.sample, 100, progress=False)["v"].quantile(0.5)
    with pytest.raises(ValueError, match="bins="):
        mc.run(WALL.sample, 100, progress=False)["v"].histogram  # noqa: B018


def test_auto_bins_cover_chunk_zero_and_count_the_rest():
    s = mc.run(WALL.sample, 50_000, bins=30, chunk=1000, progress=False)
    h = s["mu"].histogram
    assert len(h.edges) == 31
    assert h.counts.sum() + h.under + h.over == s["mu"].count


@pytest.mark.parametrize(
    ("p", "df", "want"),
    [
        (0.975, 1, 12.706204736174698),
        (0.975, 2, 4.302652729749464),
        (0.975, 10, 2.228138851986274),
        (0.995, 30, 2.749995653567046),
        (0.025, 5, -2.570581835636314),
        (0.975, 1e9, 1.959963984540054),
    ],
)
def test_student_t_quantiles(p, df, want):
    assert t_quantile(p, df) == pytest.approx(want, rel=1e-10)
    if df < 1e7:
        assert t_cdf(want, df) == pytest.approx(p, rel=1e-12)


# -------------------------------------------------------------------------------------------
# the statistics cover the truth


def _coverage(ex, names, runs, n, level):
    hits = {k: 0 for k in names}
    for seed in range(runs):
        s = mc.run(ex.sample, n, seed=seed, chunk=n // 3 + 1, progress=False)
        for comp in names:
            name, _, j = comp.partition("[")
            lo, hi = s[name].ci(level)
            j = int(j[:-1]) if j else None
            lo, hi = (lo[j], hi[j]) if j is not None else (lo, hi)
            hits[comp] += bool(lo <= ex.truth[comp] <= hi)
    return {k: v / runs for k, v in hits.items()}


@pytest.mark.parametrize("level", [0.9, 0.99])
@pytest.mark.parametrize("name", ["wall", "two-masses"])
def test_confidence_intervals_cover_the_closed_form_at_their_level(name, level):
    ex = experiments.ALL[name]()
    runs = 300
    rates = _coverage(ex, list(ex.truth), runs, 2000, level)
    sd = math.sqrt(level * (1 - level) / runs)
    for comp, rate in rates.items():
        assert abs(rate - level) <= 4 * sd + 1 / runs, (comp, rate)


def test_status_probabilities_match_the_closed_form():
    n = 400_000
    s = mc.run(WALL.sample, n, progress=False, seed=3)
    p = WALL.p_status["SEPARATING"]
    got = s.status_counts[carom.Status.SEPARATING] / n
    assert abs(got - p) <= 5 * math.sqrt(p * (1 - p) / n)


# -------------------------------------------------------------------------------------------
# reproducible bits


def test_same_seed_same_bits_and_other_seeds_differ():
    a = mc.run(WALL.sample, 30_000, seed=7, chunk=4000, progress=False)
    b = mc.run(WALL.sample, 30_000, seed=7, chunk=4000, progress=False)
    assert_same_summary(a, b)
    c = mc.run(WALL.sample, 30_000, seed=8, chunk=4000, progress=False)
    assert a["v"].mean != c["v"].mean
    # a sequence of ints is a seed too (e.g. an experiment and a repetition)
    d = mc.run(WALL.sample, 1000, seed=[7, 1], progress=False)
    assert d["v"].count > 0


def test_threads_change_no_bit():
    ex = experiments.broadcast()
    runs = [
        mc.run(
            ex.sample,
            20_000,
            evaluate=functools.partial(carom.impact, threads=t),
            chunk=5000,
            progress=False,
        )
        for t in (1, 2)
    ]
    assert_same_summary(*runs)


_MEMORY = """
import resource
from carom.montecarlo import experiments, run
ex = experiments.particles()
run(ex.sample, 300_000, progress=False, fused=False)  # the chunk-sized buffers made once
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
s = run(ex.sample, 4_000_000, progress=False, fused=False)
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
assert sum(s.status_counts.values()) == 4_000_000
print((after - before) / 1024)
"""


@pytest.mark.skipif(sys.platform != "linux", reason="ru_maxrss in KiB")
def test_memory_is_a_few_chunks_whatever_n():
    # 4·10⁶ impacts of m = 6 hold ~1 GB of operands and outputs; a run holds a few chunks
    out = subprocess.run(
        [sys.executable, "-c", _MEMORY], capture_output=True, text=True, timeout=300, check=True
    )
    assert float(out.stdout) < 100, out.stdout


def test_chunk_i_draws_from_the_spawned_stream():
    ss = np.random.SeedSequence(11).spawn(3)[2]
    want = np.random.Generator(np.random.PCG64(ss)).random(5)
    assert np.array_equal(generator(11, 2).random(5), want)


# -------------------------------------------------------------------------------------------
# the samplers' laws


def _ks(x, cdf):
    """Kolmogorov–Smirnov statistic, and the 0.1 % critical value."""
    x = np.sort(x)
    n = len(x)
    f = cdf(x)
    d = max(np.max(np.arange(1, n + 1) / n - f), np.max(f - np.arange(n) / n))
    return d, 1.95 / math.sqrt(n)


def _phi(x):
    return 0.5 * (1 + np.vectorize(math.erf)(x / math.sqrt(2)))


def test_normal_law():
    rng = np.random.default_rng(1)
    law = mc.Normal([1.0, -2.0], [0.5, 3.0])
    x = law.draw(rng, 20_000)
    assert x.shape == (20_000, 2)
    for j, (mu, sd) in enumerate([(1.0, 0.5), (-2.0, 3.0)]):
        d, crit = _ks(x[:, j], lambda t, mu=mu, sd=sd: _phi((t - mu) / sd))
        assert d < crit
    cov = np.array([[2.0, 0.6], [0.6, 1.0]])
    y = mc.Normal([0.0, 1.0], cov=cov).draw(rng, 200_000)
    np.testing.assert_allclose(np.cov(y.T), cov, atol=0.03)
    np.testing.assert_allclose(y.mean(axis=0), [0.0, 1.0], atol=0.01)
    # a singular covariance is a law too (a line)
    z = mc.Normal([0.0, 0.0], cov=[[1.0, 1.0], [1.0, 1.0]]).draw(rng, 100)
    np.testing.assert_allclose(z[:, 0], z[:, 1], atol=1e-12)


def test_uniform_and_log_uniform_laws():
    rng = np.random.default_rng(2)
    x = mc.Uniform(-1.0, 3.0).draw(rng, 20_000)
    d, crit = _ks(x, lambda t: (t + 1) / 4)
    assert d < crit and x.min() >= -1 and x.max() < 3
    y = mc.LogUniform(0.1, 10.0).draw(rng, 20_000)
    d, crit = _ks(y, lambda t: (np.log(t) - np.log(0.1)) / (np.log(10.0) - np.log(0.1)))
    assert d < crit and y.min() >= 0.1 and y.max() < 10.0


@pytest.mark.parametrize("m", [2, 3, 5])
def test_direction_law(m):
    rng = np.random.default_rng(m)
    u = mc.Direction(m).draw(rng, 20_000)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, rtol=1e-15)
    if m == 3:  # Archimedes: a coordinate of a uniform point on the sphere is U(-1, 1)
        d, crit = _ks(u[:, 2], lambda t: (t + 1) / 2)
    elif m == 2:  # the angle is uniform
        d, crit = _ks(np.arctan2(u[:, 1], u[:, 0]), lambda t: (t + np.pi) / (2 * np.pi))
    else:  # every direction alike: the mean vanishes, the second moment is I/m
        np.testing.assert_allclose(u.mean(axis=0), 0, atol=0.02)
        np.testing.assert_allclose(u.T @ u / len(u), np.eye(m) / m, atol=0.01)
        return
    assert d < crit


def test_direction_of_a_pair():
    u = mc.Direction(6, pair=([0, 1, 2], [3, 4, 5])).draw(np.random.default_rng(3), 1000)
    np.testing.assert_array_equal(u[:, :3], -u[:, 3:])
    np.testing.assert_allclose(np.linalg.norm(u[:, 3:], axis=1), 1.0, rtol=1e-15)


def test_impacts_project_velocities_onto_the_bilateral_rows_in_the_kinetic_metric():
    ex = experiments.broadcast()
    g = ex.sample.bilateral
    mm = ex.sample.operands["mass_matrix"]
    key = (12, 34)
    v = ex.sample.draw(key, 0, 500)["v"]
    assert np.abs(v @ g.T).max() <= 1e-12 * np.abs(v).max()
    # the removed part is M⁻¹Gᵀy: M (v_drawn − v) lies in the row space of G
    raw = mc.Impacts(v=ex.sample.operands["v"], normal=g[0], mass_matrix=mm).draw(key, 0, 500)
    r = (raw["v"] - v) @ mm.T
    resid = r - (r @ np.linalg.pinv(g)) @ g
    assert np.abs(resid).max() <= 1e-10 * np.abs(r).max()
    for s in (ex.sample, mc.Impacts(v=mc.Normal(np.zeros(12)), normal=g[0], mass_matrix=mm)):
        assert s.fusable
    # with masses per sample (diagonal) too
    imp = mc.Impacts(
        v=mc.Normal(np.zeros(4), 1.0),
        normal=[1.0, 0.0, 0.0, 0.0],
        mass=mc.LogUniform(0.1, 10.0 * np.ones(4)),
        bilateral=[[1.0, 1.0, 0.0, 0.0]],
    )
    kw = imp(np.random.default_rng(1), 300)
    assert np.abs(kw["v"][:, 0] + kw["v"][:, 1]).max() <= 1e-12
    # the same in NumPy (the law of a sampler the core cannot draw)
    kw = imp._numpy(np.random.default_rng(1), 300)
    assert np.abs(kw["v"][:, 0] + kw["v"][:, 1]).max() <= 1e-12


def test_sampler_and_law_errors_name_the_argument():
    with pytest.raises(ValueError, match="scale"):
        mc.Normal(0.0, -1.0)
    with pytest.raises(ValueError, match="cov"):
        mc.Normal([0.0, 0.0], cov=[[1.0, 2.0], [2.0, 1.0]])
    with pytest.raises(ValueError, match="low <= high"):
        mc.Uniform(1.0, 0.0)
    with pytest.raises(ValueError, match="0 < low"):
        mc.LogUniform(0.0, 1.0)
    with pytest.raises(ValueError, match="m must be"):
        mc.Direction(0)
    with pytest.raises(ValueError, match="exactly one"):
        mc.Impacts(v=[1.0], normal=[1.0])
    with pytest.raises(ValueError, match="bilateral"):
        mc.Impacts(v=[1.0, 0.0], normal=[1.0, 0.0], mass=[1.0, 1.0], bilateral=[1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        mc.Impacts(v=[np.nan], normal=[1.0], mass=[1.0])


# -------------------------------------------------------------------------------------------
# drawn in the core, and the fused path


@pytest.mark.parametrize("name", sorted(experiments.ALL))
@pytest.mark.parametrize(("n", "chunk"), [(20_000, 3000), (20_000, 65536), (6148, 2049)])
@pytest.mark.parametrize("sampler", ["core", "numpy"])
def test_reduced_in_the_core_gives_the_general_paths_bits(name, n, chunk, sampler):
    # Drawn by the core and fused, or drawn by NumPy and struck in the core: the bits of
    # carom.impact's outputs reduced (chunks of 2049 end in blocks of one impact).
    ex = experiments.ALL[name]()
    assert ex.sample.fusable
    sample = ex.sample if sampler == "core" else ex.sample._numpy
    kw = dict(seed=9, chunk=chunk, bins=12, progress=False)
    fast = mc.run(sample, n, **kw)
    general = mc.run(sample, n, fused=False, **kw)
    assert_same_summary(fast, general)
    for k in fast:
        assert np.array_equal(fast[k].histogram.counts, general[k].histogram.counts)
        assert np.array_equal(fast[k].histogram.edges, general[k].histogram.edges)


@pytest.mark.parametrize("name", sorted(experiments.ALL))
def test_a_chunk_read_in_place_or_checked_first_gives_the_same_bits(name, monkeypatch):
    # Arrays the core reads as they are go straight to it; others (here rows with a stride
    # between their entries) are checked and copied in Python first: the same bits.
    from carom import _core

    taken = []
    direct = _core.impact_reduce_direct

    def counted(*a):
        r = direct(*a)
        taken.append(r is not None)
        return r

    monkeypatch.setattr(_core, "impact_reduce_direct", counted)
    ex = experiments.ALL[name]()

    def strided(rng, size):
        out = {}
        for key, a in ex.sample._numpy(rng, size).items():
            if isinstance(a, np.ndarray) and a.ndim == 2:
                b = np.empty((a.shape[0], 2 * a.shape[1]))[:, ::2]
                b[...] = a
                a = b
            out[key] = a
        return out

    kw = dict(seed=4, chunk=3000, bins=8, progress=False)
    in_place = mc.run(ex.sample._numpy, 9000, **kw)
    assert taken and all(taken)
    taken.clear()
    checked = mc.run(strided, 9000, **kw)
    assert taken and not any(taken)
    assert_same_summary(in_place, checked)


def test_an_impact_is_drawn_by_its_index_alone():
    s = experiments.particles().sample
    key = s.key(5)
    whole = s.draw(key, 0, 100)
    tail = s.draw(key, 40, 60)
    for k in ("v", "normal", "mass"):
        assert np.array_equal(whole[k][40:], tail[k])
    assert s.key(5) != s.key(6)


def _core_draw(law, size=20_000, m=None, key=(1, 2)):
    """``size`` draws of ``law`` as the core draws a velocity of that law."""
    m = m or law.shape[0]
    s = mc.Impacts(v=law, normal=np.eye(m)[0], mass=np.ones(m))
    assert s.fusable
    return s.draw(key, 0, size)["v"]


def test_the_core_draws_the_stated_laws():
    x = _core_draw(mc.Normal([1.0, -2.0], [0.5, 3.0]))
    for j, (mu, sd) in enumerate([(1.0, 0.5), (-2.0, 3.0)]):
        d, crit = _ks(x[:, j], lambda t, mu=mu, sd=sd: _phi((t - mu) / sd))
        assert d < crit, j
    cov = np.array([[2.0, 0.6], [0.6, 1.0]])
    y = _core_draw(mc.Normal([0.0, 1.0], cov=cov), size=200_000)
    np.testing.assert_allclose(np.cov(y.T), cov, atol=0.03)
    u = _core_draw(mc.Uniform([-1.0, 0.0], [3.0, 1.0]))
    d, crit = _ks(u[:, 0], lambda t: (t + 1) / 4)
    assert d < crit and u[:, 0].min() >= -1 and u[:, 0].max() < 3
    g = _core_draw(mc.LogUniform([0.1, 1.0], [10.0, 2.0]))
    d, crit = _ks(g[:, 0], lambda t: (np.log(t) - np.log(0.1)) / (np.log(10.0) - np.log(0.1)))
    assert d < crit
    # Directions: every coordinate of a uniform point of the sphere of R³ is U(−1, 1)
    # (Archimedes), the angle on the circle is uniform, the sign on the line is even, and
    # above R³ the second moment is I/m.
    w = _core_draw(mc.Direction(3))
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0, rtol=1e-15)
    for j in range(3):
        d, crit = _ks(w[:, j], lambda t: (t + 1) / 2)
        assert d < crit, j
    c = _core_draw(mc.Direction(2))
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 1.0, rtol=1e-15)
    d, crit = _ks(np.arctan2(c[:, 1], c[:, 0]), lambda t: (t + np.pi) / (2 * np.pi))
    assert d < crit
    s1 = _core_draw(mc.Direction(1))[:, 0]
    assert set(np.unique(s1)) == {-1.0, 1.0}
    assert abs(np.mean(s1)) < 4.0 / np.sqrt(len(s1))
    h = _core_draw(mc.Direction(5), size=50_000)
    np.testing.assert_allclose(np.linalg.norm(h, axis=1), 1.0, rtol=1e-15)
    np.testing.assert_allclose(h.T @ h / len(h), np.eye(5) / 5, atol=0.01)
    p = _core_draw(mc.Direction(6, pair=([0, 1, 2], [3, 4, 5])))
    np.testing.assert_array_equal(p[:, :3], -p[:, 3:])
    d, crit = _ks(p[:, 4], lambda t: (t + 1) / 2)
    assert d < crit
    # restitution drawn per impact
    s = mc.Impacts(v=[-1.0], normal=[1.0], mass=[1.0], restitution=mc.Uniform(0.2, 0.4))
    e = s.draw((3, 4), 0, 20_000)["restitution"]
    d, crit = _ks(e, lambda t: (t - 0.2) / 0.2)
    assert e.shape == (20_000,) and d < crit


def test_an_elementwise_law_widens_to_its_operand():
    s = mc.Impacts(v=mc.Normal(np.zeros(3), 1.0), normal=[0.0, 0.0, 1.0], mass=mc.LogUniform(1, 4))
    mass = s.draw((5, 6), 0, 20_000)["mass"]
    assert mass.shape == (20_000, 3)
    assert abs(np.corrcoef(mass[:, 0], mass[:, 1])[0, 1]) < 0.03  # independent entries
    d, crit = _ks(mass[:, 2], lambda t: np.log(t) / np.log(4.0))
    assert d < crit
    with pytest.raises(ValueError, match=r"mass must have the shape \(3,\)"):
        mc.Impacts(v=mc.Normal(np.zeros(3)), normal=[0.0, 0.0, 1.0], mass=mc.Uniform([1, 2], 3))
    with pytest.raises(ValueError, match="normal must have the shape"):
        mc.Impacts(v=mc.Normal(np.zeros(3)), normal=mc.Direction(2), mass=[1.0, 1.0, 1.0])


def test_bad_impacts_in_a_run_are_counted_not_raised():
    degenerate = mc.Impacts(v=mc.Normal([0.0, 0.0]), normal=[0.0, 0.0], mass=[1.0, 1.0])
    s = mc.run(degenerate, 100, progress=False)
    assert s.status_counts[carom.Status.DEGENERATE] == 100 and s["v"].count.tolist() == [0, 0]
    assert np.isnan(s["v"].mean).all()
    negative = mc.Impacts(v=mc.Normal([-1.0]), normal=[1.0], mass=mc.Uniform(-1.0, 1.0))
    s = mc.run(negative, 10_000, progress=False)
    bad = s.status_counts[carom.Status.BAD_MASS]
    separating = s.status_counts[carom.Status.SEPARATING]
    assert 4500 < bad < 5500 and s["v"].count + bad + separating == 10_000


def test_a_law_of_ones_own_is_drawn_with_numpy():
    class Exponential(mc.Law):
        shape = (1,)

        def draw(self, rng, size):
            return -rng.exponential(1.0, (size, 1))

    s = mc.Impacts(v=Exponential(), normal=[1.0], mass=[1.0])
    assert not s.fusable
    r = mc.run(s, 10_000, progress=False)
    assert r["v"].count == 10_000 and r["v"].mean == pytest.approx(1.0, abs=0.05)
    assert_same_summary(r, mc.run(s, 10_000, progress=False))


# -------------------------------------------------------------------------------------------
# errors


def test_argument_errors_name_the_argument():
    with pytest.raises(ValueError, match="n must be > 0"):
        mc.run(WALL.sample, 0)
    with pytest.raises(TypeError, match="n must be an int"):
        mc.run(WALL.sample, 1.5)
    with pytest.raises(ValueError, match="chunk must be > 0"):
        mc.run(WALL.sample, 10, chunk=-1)
    with pytest.raises(TypeError, match="seed"):
        mc.run(WALL.sample, 10, seed="x")
    with pytest.raises(ValueError, match="seed"):
        mc.run(WALL.sample, 10, seed=-1)
    with pytest.raises(TypeError, match="sample"):
        mc.run(None, 10)
    with pytest.raises(TypeError, match="evaluate"):
        mc.run(WALL.sample, 10, evaluate=3)
    with pytest.raises(TypeError, match="observe"):
        mc.run(WALL.sample, 10, observe={"x": 3})
    with pytest.raises(ValueError, match="bins"):
        mc.run(WALL.sample, 10, bins=[1.0, 0.0])
    with pytest.raises(TypeError, match="client"):
        mc.run(WALL.sample, 10, client=object())


def test_a_failing_chunk_names_itself_and_its_cause():
    def sample(rng, size):
        kw = WALL.sample(rng, size)
        if rng is not None and size == 100 and sample.calls == 2:
            kw["v"] = kw["v"][:-1]
        sample.calls += 1
        return kw

    sample.calls = 0
    with pytest.raises(mc.ChunkError, match=r"chunk 2 \(samples 200..299\).*v") as e:
        mc.run(sample, 1000, chunk=100, progress=False)
    assert e.value.chunk == 2

    with pytest.raises(mc.ChunkError, match="chunk 0.*not a dict"):
        mc.run(lambda rng, size: [1, 2], 10, progress=False)

    def bad_observer(r):
        raise ZeroDivisionError("boom")

    with pytest.raises(mc.ChunkError, match=r"observe\['x'\] raised: ZeroDivisionError: boom") as e:
        mc.run(WALL.sample, 10, observe={"x": bad_observer}, progress=False)
    assert isinstance(e.value.__cause__, ZeroDivisionError)

    with pytest.raises(mc.ChunkError, match=r"'x' has shape \(3,\)"):
        mc.run(WALL.sample, 10, observe={"x": lambda r: np.zeros(3)}, progress=False)
    with pytest.raises(mc.ChunkError, match="dtype"):
        mc.run(WALL.sample, 10, observe={"x": lambda r: np.array(["a"] * 10)}, progress=False)

    with pytest.raises(mc.ChunkError, match="impact raised: ValueError") as e:
        mc.run(lambda rng, size: {"v": np.zeros((size, 2)), "normal": [1.0]}, 10, progress=False)
    assert isinstance(e.value.__cause__, ValueError)

    def sometimes(rng, size):
        sometimes.calls += 1
        return (
            {"x": rng.random(size), "y": rng.random(size)}
            if sometimes.calls < 3
            else {"x": rng.random(size)}
        )

    sometimes.calls = 0
    with pytest.raises(mc.ChunkError, match="same things"):
        mc.run(sometimes, 100, chunk=10, evaluate=lambda **kw: kw, progress=False)


# -------------------------------------------------------------------------------------------
# event-driven trials


def test_a_trial_can_be_an_event_driven_run():
    g, e = 9.81, 0.6

    def sample(rng, size):
        return {
            "q": rng.uniform(0.5, 2.0, (size, 1)),
            "v": np.zeros((size, 1)),
            "acceleration": [-g],
            "constraints": [carom.events.Plane([1.0], restitution=e)],
            "max_events": 10_000,
            "t_final": 100.0,
        }

    n = 3000
    s = mc.run(sample, n, evaluate=carom.events.simulate, chunk=1000, progress=False)
    assert s.outcome_counts[carom.events.Outcome.ZENO] == n
    assert s.status_counts is None
    h = np.concatenate([kw["q"][:, 0] for kw in _samples(sample, n, 1000)])
    t1 = np.sqrt(2 * h / g)
    rest = t1 + 2 * (g * t1) * e / (g * (1 - e))
    assert s["t"].mean == pytest.approx(rest.mean(), rel=1e-9)
    assert s["t"].max == pytest.approx(rest.max(), rel=1e-9)


# -------------------------------------------------------------------------------------------
# progress, tables, plots, kept outputs


def test_progress_callback_and_bar(capsys):
    seen = []
    mc.run(WALL.sample, 10_000, chunk=3000, progress=lambda d, n, t: seen.append((d, n, t)))
    assert [d for d, _, _ in seen] == [3000, 6000, 9000, 10_000]
    assert all(n == 10_000 for _, n, _ in seen)
    assert all(b[2] >= a[2] for a, b in zip(seen, seen[1:], strict=False))
    mc.run(WALL.sample, 10_000, chunk=3000, progress=True)
    err = capsys.readouterr().err
    assert "10.0k" in err or "10000" in err or "1e+04" in err


def test_tables_frames_and_plots(tmp_path):
    pd = pytest.importorskip("pandas")
    xr = pytest.importorskip("xarray")
    s = mc.run(experiments.two_masses().sample, 5000, bins=20, progress=False)
    df = s.to_frame()
    assert isinstance(df, pd.DataFrame) and "v[1]" in df.index
    assert df.loc["mu", "count"] == 5000
    ds = s.to_xarray()
    assert isinstance(ds, xr.Dataset) and ds["v_mean"].shape == (2,)
    assert int(ds["status_counts"].sel(status="OK")) == 5000
    text = s.table(truth=experiments.two_masses().truth)
    assert "v[0]" in text and "truth" in text and "OK=5000" in text
    fig = s.plot(tmp_path / "mc.png")
    assert (tmp_path / "mc.png").stat().st_size > 10_000
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_kept_outputs_are_every_sample_in_order(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    n = 2500
    s = mc.run(WALL.sample, n, chunk=1000, keep=tmp_path / "out", progress=False)
    table = pq.read_table(tmp_path / "out").to_pandas().sort_values("sample")
    assert list(table["sample"]) == list(range(n))
    parts = [carom.impact(**kw) for kw in _samples(WALL.sample, n, 1000)]
    v = np.concatenate([p.v[:, 0] for p in parts])
    assert np.array_equal(table["v[0]"].to_numpy(), v)
    assert (table["status"] == carom.Status.OK).sum() == s["v"].count
    with pytest.raises(FileExistsError, match="earlier run"):
        mc.run(WALL.sample, n, chunk=1000, keep=tmp_path / "out", progress=False)


# -------------------------------------------------------------------------------------------
# the command line


def test_cli_runs_an_experiment_and_prints_its_truth(capsys, tmp_path):
    from carom.__main__ import main

    assert (
        main(["montecarlo", "--n", "2e4", "--no-progress", "--plot", str(tmp_path / "p.png")]) == 0
    )
    out = capsys.readouterr().out
    assert "wall" in out and "truth" in out and "P(SEPARATING)" in out
    assert (tmp_path / "p.png").exists()
    assert main(["montecarlo", "two-masses", "--n", "1000", "--seed", "3", "--chunk", "100"]) == 0
    assert "chunk=100 (10 chunks)" in capsys.readouterr().out


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_ctrl_c_stops_a_run_cleanly():
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen(
        [sys.executable, "-m", "carom", "montecarlo", "--n", "1e12", "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert "wall" in p.stdout.readline()  # the run has started
    time.sleep(1.0)
    t0 = time.perf_counter()
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    assert time.perf_counter() - t0 < 10
    assert p.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err


# -------------------------------------------------------------------------------------------
# Dask


@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("dask.distributed")
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    )
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_dask_gives_the_local_summary(client, tmp_path):
    ex = experiments.particles()
    kw = dict(seed=4, chunk=7000, bins=16, quantiles=["mu"], progress=False)
    local = mc.run(ex.sample, 60_000, **kw)
    remote = mc.run(ex.sample, 60_000, client=client, keep=tmp_path / "k", **kw)
    assert_same_summary(local, remote)
    assert np.array_equal(local["v"].histogram.counts, remote["v"].histogram.counts)
    assert np.array_equal(local["mu"].quantile([0.1, 0.5]), remote["mu"].quantile([0.1, 0.5]))
    assert remote.workers == 2
    assert len(list((tmp_path / "k").glob("chunk-*.parquet"))) == remote.chunks


def test_dask_chunk_errors_arrive_promptly(client):
    def sample(rng, size):
        if size == 10 and rng.random() < 2:  # every chunk of 10 fails: the last one has 5
            raise RuntimeError("bad sampler")
        return WALL.sample(rng, size)

    t0 = time.perf_counter()
    with pytest.raises(mc.ChunkError, match="sample raised: RuntimeError: bad sampler"):
        mc.run(sample, 10_000, chunk=10, client=client, progress=False)
    assert time.perf_counter() - t0 < 30
    # the workers are fine afterwards
    ok = mc.run(WALL.sample, 1000, client=client, chunk=100, progress=False)
    assert ok["v"].count > 0


def test_the_cli_runs_on_a_scheduler(client, capsys):
    from carom.__main__ import main

    addr = client.scheduler.address
    assert main(["montecarlo", "--n", "5e4", "--scheduler", addr, "--no-progress"]) == 0
    assert "2 workers" in capsys.readouterr().out


def test_normal_dist_of_the_wall_truth():
    # the experiment's closed form against direct numerical integration
    mean, scale = -1.0, 0.3
    x = np.linspace(-4, 0, 400_001)
    pdf = np.exp(-0.5 * ((x - mean) / scale) ** 2) / (scale * math.sqrt(2 * math.pi))
    ev = np.trapezoid(x * pdf, x) / np.trapezoid(pdf, x)
    assert WALL.truth["v[0]"] == pytest.approx(-0.7 * ev, rel=1e-9)
    assert WALL.p_status["OK"] == pytest.approx(NormalDist(mean, scale).cdf(0.0))
