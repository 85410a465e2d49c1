"""``carom.show_config()`` names the SIMD level that runs; ``CAROM_SIMD`` forces a level this
CPU runs, or is refused at import with the reason (never an illegal instruction); and every
level gives the same bits."""

import hashlib
import os
import subprocess
import sys

import carom
import pytest

LEVELS = ("portable", "avx2", "avx512")


def _run(simd: str | None, code: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "CAROM_SIMD"}
    if simd is not None:
        env["CAROM_SIMD"] = simd
    return subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )


def _import(simd: str | None) -> subprocess.CompletedProcess:
    return _run(simd, "import carom; print(carom.show_config('dicts')['simd']['level'])")


def _runnable() -> list[str]:
    simd = carom.show_config("dicts")["simd"]
    top = LEVELS.index(simd["cpu_level"])
    return [lv for lv in LEVELS[: top + 1] if lv in simd["build_levels"]]


def test_show_config_names_the_level_and_why(capsys):
    info = carom.show_config("dicts")
    simd = info["simd"]
    assert simd["level"] in LEVELS and simd["build_level"] in LEVELS
    assert simd["cpu_level"] in LEVELS
    assert set(simd["build_levels"]) <= set(LEVELS) and "portable" in simd["build_levels"]
    assert LEVELS.index(simd["build_level"]) <= LEVELS.index(simd["cpu_level"])
    # A block is one register of the level: 16, 32 or 64 bytes.
    width = {"portable": 16, "avx2": 32, "avx512": 64}[simd["level"]]
    assert simd["lanes_float64"] * 8 == simd["lanes_float32"] * 4 == width
    assert set(simd["build_features"]) <= set(simd["cpu_features"])
    assert info["threads"] >= 1
    assert carom.show_config() is None
    out = capsys.readouterr().out
    assert f"simd level: {simd['level']}" in out
    assert f"up to {simd['cpu_level']}" in out
    with pytest.raises(ValueError, match="mode"):
        carom.show_config("json")


def test_unasked_the_best_level_runs():
    simd = carom.show_config("dicts")["simd"]
    if simd["asked"]:
        pytest.skip("CAROM_SIMD is set for this run")
    assert simd["level"] == _runnable()[-1]
    for asked in (None, ""):
        r = _import(asked)
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == _runnable()[-1]


def test_every_level_this_cpu_runs_is_honoured_by_name():
    for level in _runnable():
        for asked in (level, f" {level}\n"):
            r = _import(asked)
            assert r.returncode == 0, r.stderr
            assert r.stdout.strip() == level


@pytest.mark.parametrize("asked", ["avx", "AVX512 please", "sse2"])
def test_an_unknown_level_is_refused_at_import_naming_the_levels(asked):
    r = _import(asked)
    assert r.returncode != 0
    assert "ImportError" in r.stderr and "is not a level" in r.stderr
    assert "portable, avx2, avx512" in r.stderr


def test_a_level_this_cpu_cannot_run_is_refused_at_import():
    above = [lv for lv in LEVELS if lv not in _runnable()]
    if not above:
        pytest.skip("this CPU runs every level")
    for level in above:
        r = _import(level)
        assert r.returncode != 0, level
        assert "ImportError" in r.stderr
        assert "cannot run it" in r.stderr or "no " + level in r.stderr, r.stderr


# Every batch path (particles with and without a bilateral row, dense and diagonal-with-rows
# blocks, a shared geometry), both dtypes, awkward operands among them: a digest of every
# output's bits.
_DIGEST = """
import hashlib, numpy as np, carom
from carom import scenes
h = hashlib.sha256()
batches = [
    scenes.particles(1003, m=6, k=0, seed=1),
    scenes.particles(1003, m=3, k=1, seed=2),
    scenes.particles(517, m=17, k=1, seed=3),
    scenes.particles(301, m=6, k=2, seed=8),
    scenes.robot(509, seed=4),
    scenes.rigid_bodies(255, seed=5),
    scenes.broadcast(1001, m=12, k=3, seed=6),
    scenes.broadcast(333, m=4, k=0, seed=7),
]
for b in batches:
    for dtype in (np.float64, np.float32):
        kw = {k: np.asarray(x, dtype) if np.ndim(x) else x for k, x in b.kwargs.items()}
        v = np.array(b.v, dtype)
        v[::97] *= 1e150 if dtype == np.float64 else 1e18
        for method in ("auto", "reflect"):
            r = carom.impact(v, **kw, method=method)
            for name in ("v", "dv", "mu", "lam", "status", "energy_error", "cond"):
                h.update(np.ascontiguousarray(getattr(r, name)).tobytes())
print(h.hexdigest())
"""


def test_every_level_gives_the_same_bits():
    levels = _runnable()
    digests = {}
    for level in levels:
        r = _run(level, _DIGEST)
        assert r.returncode == 0, r.stderr
        digests[level] = r.stdout.strip()
    assert len(set(digests.values())) == 1, digests
    assert len(digests[levels[0]]) == len(hashlib.sha256().hexdigest())


# Event-driven runs of every kind of table, with and without gravity, elastic and not: the
# loop compiled for each small m and for any m, with FMA and without.
_EVENTS = """
import hashlib, numpy as np
from carom.events import Plane, simulate, systems
h = hashlib.sha256()
runs = [
    systems.stadium(40, seed=1).simulate(max_events=300, log="states"),
    systems.sinai(40, seed=2).simulate(max_events=300, log="states"),
    systems.ellipse(40, seed=3).simulate(max_events=300, log="states"),
    systems.disks_in_box(4, 8, radius=0.1, seed=4).simulate(max_events=200, log="states"),
    systems.disks_in_box(2, 8, radius=0.1, seed=5).simulate(max_events=200, log="states"),
    systems.galperin(4).simulate(max_events=10**6, log="states"),
    systems.bouncing_ball(restitution=0.8).simulate(max_events=10**4, log="states"),
    simulate([[0.3, 0.5, 0.2]], [[0.7, -0.2, 0.4]], acceleration=[-9.81, 0.0, 0.0],
             constraints=[Plane(np.eye(3)[j] * s, o, restitution=0.9 if j == 0 else 1.0)
                          for j in range(3) for s, o in ((1.0, 0.0), (-1.0, -1.0))],
             t_final=5.0, log="states"),
]
for r in runs:
    for x in (r.q, r.v, r.t, r.events, r.outcome, r.energy_error, r.log.time, r.log.mu,
              r.log.constraint, r.log.q, r.log.v):
        h.update(np.ascontiguousarray(x).tobytes())
print(h.hexdigest())
"""


def test_every_level_gives_the_same_event_runs():
    digests = {}
    for level in _runnable():
        r = _run(level, _EVENTS)
        assert r.returncode == 0, r.stderr
        digests[level] = r.stdout.strip()
    assert len(set(digests.values())) == 1, digests
