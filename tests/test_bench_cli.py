"""``python -m carom bench``: the table prints, the JSON records parse; peers are optional."""

from __future__ import annotations

import importlib.util
import json
import os
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest
from carom import scenes
from carom._bench import bandwidth, peers
from carom._bench.peers import numpy_formula
from carom._bench.tables import fmt_ns


def _run(*argv, timeout=120, disable=None):
    env = dict(os.environ)
    if disable:
        env["CAROM_BENCH_DISABLE"] = disable
    return subprocess.run(
        [sys.executable, "-m", "carom", "bench", *argv],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        check=False,
    )


def _table_rows(out: str, first_header: str) -> list[list[str]]:
    """The rows of the fixed-width table whose header line starts with ``first_header``,
    cells split on runs of two or more spaces (blank separator rows dropped)."""
    lines = out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(first_header))
    rows = []
    for line in lines[start + 2 :]:
        if line.startswith("("):
            break
        if line.strip():
            rows.append(re.split(r"\s{2,}", line.strip()))
    return rows


def test_bench_quick_prints_table_and_writes_json(tmp_path):
    path = tmp_path / "bench.json"
    res = _run("--quick", "--json", str(path))
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert "m: degrees of freedom" in out and "k: bilateral constraint rows" in out
    doc = json.loads(path.read_text())
    assert set(doc) == {"meta", "records"}
    recs = [r for r in doc["records"] if r["table"] == "methods"]
    names = {"particles m=6 k=0", "particles m=6 k=1", "rigid bodies m=6 k=2", "robot m=12 k=4"}
    assert names <= {r["scene"] for r in recs}
    methods = {"auto (default)", "reflect", "schur", "kkt", "reflect+extended", "numpy reference"}
    assert {r["method"] for r in recs} == methods
    assert len(recs) == 5 * 6
    printed = {(row[0], row[3]): row for row in _table_rows(out, "scene ")}
    assert len(printed) == len(recs)
    for r in recs:
        assert r["ns_per_impact"] == pytest.approx(r["seconds"] / r["n"] * 1e9)
        assert r["mimpacts_per_s"] == pytest.approx(r["n"] / r["seconds"] / 1e6)
        ref = next(x for x in recs if x["scene"] == r["scene"] and x["method"] == "numpy reference")
        assert r["speedup_vs_numpy_reference"] == pytest.approx(ref["seconds"] / r["seconds"])
        assert r["err_max"] is not None and r["err_max"] < 1e-12  # benign scenes
        assert r["ok_fraction"] == 1.0
        assert r["n_truth"] == 8
        # the printed row says the record's m, k, N and time per impact
        row = printed[(r["scene"], r["method"])]
        assert row[1:3] == [str(r["m"]), str(r["k"])], row
        assert row[4] == str(r["n"]) and row[5] == fmt_ns(r["seconds"] / r["n"]), row
    scene = {r["scene"]: r for r in recs}
    assert (scene["rigid bodies m=6 k=2"]["m"], scene["rigid bodies m=6 k=2"]["k"]) == (6, 2)
    assert (scene["robot m=12 k=4"]["m"], scene["robot m=12 k=4"]["k"]) == (12, 4)


def test_bench_options_threads_size(tmp_path):
    path = tmp_path / "bench.json"
    argv = ("--quick", "--threads", "1", "--size", "300", "--truth", "2", "--repeat", "1")
    res = _run(*argv, "--json", str(path))
    assert res.returncode == 0, res.stderr
    assert "carom threads 1" in res.stdout
    doc = json.loads(path.read_text())
    assert doc["meta"]["threads"] == 1 and doc["meta"]["quick"] is True
    for r in doc["records"]:
        assert r["n"] == (60 if r["scene"].startswith("robot") else 300), r  # dense M: a fifth
        assert r["threads"] == 1 and r["n_truth"] == 2, r


def test_main_entry_point_in_process(capsys):
    from carom.__main__ import main

    assert main(["bench", "--quick", "--size", "200", "--truth", "1", "--repeat", "1"]) == 0
    assert "reflect+extended" in capsys.readouterr().out


def test_numpy_formula_agrees_with_carom():
    import carom

    for s in (
        scenes.particles(300),
        scenes.particles(300, k=1),
        scenes.particles(300, m=9, k=3),
        scenes.rigid_bodies(300),
        scenes.robot(100),
        scenes.broadcast(300),
    ):
        r = carom.impact(s.v, **s.kwargs)
        assert peers.agreement(r, numpy_formula.solve(s)) < 1e-10, s.name


def test_bytes_per_impact():
    s = scenes.particles(10)
    # v, normal, mass in; v, dv, mu, energy_error, cond out (8 bytes each) + status byte
    assert bandwidth.bytes_per_impact(s) == 8 * 18 + 8 * 15 + 1
    b = scenes.broadcast(10)  # shared M, G, n: only v is read per impact
    assert bandwidth.bytes_per_impact(b) == 8 * 12 + 8 * (2 * 12 + 4 + 3) + 1


def test_copier_copies_every_byte_it_counts():
    """The yardstick copies all of its buffer, whatever the threads, and counts each byte
    read and written."""
    for threads in (1, 3):
        copier = bandwidth.Copier(1, threads)
        try:
            copier.src[:] = np.arange(copier.src.size)
            copier()
            assert np.array_equal(copier.dst, copier.src)
            assert copier.bytes == 2 * copier.src.nbytes == 2 * (1 << 20)
        finally:
            copier.close()
    bw = bandwidth.copy_bandwidth(2, 2, threads=2)
    assert bw.bytes == 2 * 2 * (1 << 20) and bw.threads == 2
    assert bw.bytes_per_s == bw.bytes / bw.seconds
    assert bw.record(scene="x")["copy_bytes_per_s"] == bw.bytes_per_s


@pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="numba not installed")
def test_numba_kernels_agree():
    import carom
    from carom._bench.peers import numba_prange

    # (the dense kernel, np.linalg inside prange, takes ~15 s to compile: left to --peers)
    for s in (scenes.particles(200), scenes.particles(200, k=1), scenes.broadcast(100)):
        r = carom.impact(s.v, **s.kwargs)
        out = numba_prange.runner(s)()
        assert peers.agreement(r, out) < 1e-10, s.name


@pytest.mark.skipif(importlib.util.find_spec("jax") is None, reason="jax not installed")
def test_jax_funcs_agree():
    import carom
    from carom._bench.peers import jax_vmap

    jx = jax_vmap.compiled()
    for s in (scenes.particles(200), scenes.particles(200, k=1), scenes.broadcast(100)):
        r = carom.impact(s.v, **s.kwargs)
        out = jax_vmap.runner(jx, s)()
        out = {k: np.asarray(v) for k, v in out.items()}
        assert peers.agreement(r, out) < 1e-10, s.name


def test_peers_quick_runs_without_peers(tmp_path):
    """The --peers report runs, and notes the skipped peers, when none is installed."""
    path = tmp_path / "peers.json"
    res = _run("--peers", "--quick", "--json", str(path), disable="numba,jax,pinocchio")
    assert res.returncode == 0, res.stderr
    assert "copy bandwidth" in res.stdout and "\nspeed targets\n" in res.stdout
    assert not re.search(r"issue|main job", res.stdout, re.IGNORECASE)
    for name in ("numba", "jax", "pinocchio"):
        assert f"{name}: not installed" in res.stdout
    doc = json.loads(path.read_text())
    tables = {r["table"] for r in doc["records"]}
    assert {"peers", "targets", "bandwidth", "split"} <= tables
    impls = {r["impl"] for r in doc["records"] if r["table"] == "peers"}
    assert "carom" in impls and "numpy (vectorised formula)" in impls
    assert not any("numba" in i or "jax" in i or "pinocchio" in i for i in impls)
    for r in doc["records"]:
        if r["table"] == "peers" and r["agreement"] is not None:
            assert r["agreement"] < 1e-9, r
    # The bandwidth printed and recorded is the bytes one copy moves (64 MB read and written
    # with --quick) over its best time.
    bws = [r for r in doc["records"] if r["table"] == "bandwidth"]
    for r in bws:
        assert r["copy_bytes"] == 2 * 64 * (1 << 20), r
        assert r["copy_bytes_per_s"] == pytest.approx(r["copy_bytes"] / r["copy_seconds"]), r
    before = [r for r in bws if "scene" not in r]
    many, one = before[0], before[1]
    assert one["copy_threads"] == 1
    assert (
        f"memory-copy bandwidth (np.copyto, read + write): {many['copy_bytes_per_s'] / 1e9:.1f} "
        f"GB/s on {many['copy_threads']} thread(s), {one['copy_bytes_per_s'] / 1e9:.1f} GB/s on one"
    ) in res.stdout
    # Every scene's yardstick: the copy timed in its own rounds where it has a bandwidth
    # target, else the one taken before the scenes.
    scene_bw = {r["scene"]: r for r in bws if "scene" in r}
    own = {s for s, r in scene_bw.items() if r["when"] == "in the scene's rounds"}
    assert own == {
        "particles m=6 diag k=0",
        "particles m=6 diag k=1",
        "shared M,G,n broadcast m=12",
    }
    peer_rows = [r for r in doc["records"] if r["table"] == "peers"]
    assert {r["scene"] for r in peer_rows} == set(scene_bw) | {"one impact from Python m=6"}
    for scene, yard in scene_bw.items():
        if scene not in own:
            assert yard["copy_bytes_per_s"] == many["copy_bytes_per_s"], scene
        rows = {r["impl"]: r for r in peer_rows if r["scene"] == scene}
        c = rows["carom"]
        # a share is the row's bytes per impact × impacts/s over the scene's copy bandwidth
        for r in rows.values():
            if r["bandwidth_share"] is not None:
                moved = r["bytes_per_impact"] * r["n"] / r["seconds"]
                assert r["bandwidth_share"] == pytest.approx(moved / yard["copy_bytes_per_s"]), r
        if scene in own:
            # the copy's row: carom's bytes at the copy's speed, a share of 100 %
            copy = next(r for name, r in rows.items() if name.startswith("memory copy"))
            assert copy["bandwidth_share"] == 1.0
            assert copy["bytes_per_impact"] == c["bytes_per_impact"]
            assert c["bandwidth_share"] == pytest.approx(copy["seconds"] / c["seconds"]), scene
    # a row's "carom x" is its time per impact over carom's
    for r in peer_rows:
        if r["carom_speedup"] is not None:
            c = next(x for x in peer_rows if x["scene"] == r["scene"] and x["carom_speedup"] == 1.0)
            assert r["carom_speedup"] == pytest.approx(r["ns_per_impact"] / c["ns_per_impact"]), r
            assert r["ns_per_impact"] == pytest.approx(r["seconds"] / r["n"] * 1e9), r
    # carom's time split: the Python layer is a positive difference, or below the noise.
    splits = [r for r in doc["records"] if r["table"] == "split"]
    assert {r["scene"] for r in splits} >= {"particles m=6 diag k=0", "one impact from Python m=6"}
    for r in splits:
        assert r["noise_ns"] >= 0, r
        if r["python_ns"] is not None:
            assert r["python_ns"] > r["noise_ns"], r
            assert r["python_ns"] == pytest.approx(r["carom_ns"] - r["core_ns"]), r
        else:
            assert r["carom_ns"] - r["core_ns"] <= r["noise_ns"] * (1 + 1e-12), r
    assert "python layer" in res.stdout


def test_split_never_reports_a_negative_python_layer():
    """The core alone timed slower than the whole call is noise, not a negative layer."""
    from carom._bench.split import Split

    noisy = Split.of(total_runs=[1.00, 1.30], core_runs=[1.05, 1.06])
    assert noisy.python is None and noisy.noise == pytest.approx(0.30)
    slower_core = Split.of(total_runs=[1.00], core_runs=[1.20])
    assert slower_core.python is None and slower_core.noise == pytest.approx(0.20)
    clear = Split.of(total_runs=[3.0, 3.01], core_runs=[2.0, 2.02])
    assert clear.python == pytest.approx(1.0) and clear.noise == pytest.approx(0.02)


def test_core_call_is_the_call_carom_impact_makes():
    """The bench's core-alone call returns what carom.impact returns, bit for bit, on the
    direct path (C-contiguous arrays) and on the general path (strided rows, lists)."""
    import carom
    from carom._bench.split import core_call

    robot = scenes.robot(20)  # its normals are rows of a wider array: the general path
    assert not robot.kwargs["normal"].flags.c_contiguous
    for s in (scenes.particles(50), scenes.particles(1), robot, scenes.broadcast(30)):
        want = carom.impact(s.v, **s.kwargs)
        got = core_call(s.v, **s.kwargs)()
        for name, a, b in zip(want._fields, want, got, strict=True):
            assert np.array_equal(np.ravel(a), np.ravel(b)), (s.name, name)
    v, kw = scenes.particles(1).problem(0)
    want = carom.impact(v.tolist(), kw["normal"].tolist(), mass=kw["mass"].tolist())
    got = core_call(v.tolist(), kw["normal"].tolist(), mass=kw["mass"].tolist())()
    assert np.array_equal(want.v, got[0]) and float(want.mu) == float(np.ravel(got[2])[0])


def test_help_and_reports_speak_of_the_product():
    """No project-internal words (issue numbers, "main job") in what a user reads."""
    from carom import __main__, stress
    from carom._bench.peers import report

    texts = [
        subprocess.run(
            [sys.executable, "-m", "carom", *argv, "--help"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        for argv in ((), ("bench",), ("precision",))
    ]
    texts += [__main__.__doc__, report.__doc__, stress.__doc__, json.dumps(stress.SUITE)]
    for text in texts:
        assert not re.search(r"issue|main job", text, re.IGNORECASE), text
    assert "speed targets" in texts[1]
    # nor in the package's comments
    root = pathlib.Path(stress.__file__).parent
    for path in root.rglob("*.py"):
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            assert not re.search(r"issue[- ]\d|the issue's|main job", line, re.I), (path, i)


def test_scaling_quick_times_one_impact_as_arrays_and_as_lists(tmp_path):
    path = tmp_path / "scaling.json"
    res = _run("--scaling", "--quick", "--json", str(path))
    assert res.returncode == 0, res.stderr
    doc = json.loads(path.read_text())
    ones = [r for r in doc["records"] if r["table"] == "scaling-one"]
    assert [(r["m"], r["k"], r["dense"]) for r in ones] == [
        (2, 0, False),
        (6, 0, False),
        (6, 1, True),
    ]
    printed = {row[0]: row for row in _table_rows(res.stdout, "impact ")}
    for r in ones:
        assert r["lists_over_arrays"] == pytest.approx(r["lists_seconds"] / r["arrays_seconds"])
        assert printed[r["impact"]] == [
            r["impact"],
            f"{r['arrays_seconds'] * 1e6:.2f}",
            f"{r['lists_seconds'] * 1e6:.2f}",
            f"{r['lists_over_arrays']:.2f}x",
        ]
    sizes = [r for r in doc["records"] if r["table"] == "scaling-n" and "ns_per_impact" in r]
    assert [r["n"] for r in sizes] == [1, 10, 100, 1000, 10**4, 10**5]
    for r in sizes:
        assert r["ns_per_impact"] == pytest.approx(r["seconds"] / r["n"] * 1e9)
    assert {r["m"] for r in doc["records"] if r["table"] == "scaling-m"} == {2, 4, 8, 16}


def test_events_quick_runs_without_peers():
    res = _run("--events", "--quick", timeout=300, disable="numba,billiards")
    assert res.returncode == 0, res.stderr
    assert "numba: not installed" in res.stdout and "billiards: not installed" in res.stdout
    for system in ("ellipse", "stadium", "Galperin", "disks in a box"):
        line = next(x for x in res.stdout.splitlines() if system in x and "ns" in x)
        assert re.search(r"\d+\.\d+ ns +\d+\.\d+ M/s/core", line), line
    # the Python loop is always there: carom in the core beats it
    line = next(x for x in res.stdout.splitlines() if x.startswith("stadium"))
    ratio = float(re.search(r"Python loop +([\d.]+)×", line).group(1))
    assert ratio > 1


@pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="numba not installed")
def test_numba_event_loops_agree():
    from carom._bench.peers import numba_events as nb
    from carom.events import systems

    s = systems.ellipse(50, seed=2)
    np.testing.assert_allclose(
        nb.ellipse(s.q, s.v, 2.0, 1.0, 20), s.simulate(max_events=20).q, atol=1e-8
    )
    s = systems.stadium(50, seed=2)
    np.testing.assert_allclose(
        nb.stadium(s.q, s.v, 1.0, 1.0, 10), s.simulate(max_events=10).q, atol=1e-8
    )
    assert nb.galperin(100.0**3) == systems.galperin(4).facts["collisions"]
    s = systems.disks_in_box(4, 10, radius=0.1, seed=2)
    np.testing.assert_allclose(
        nb.disks(s.q, s.v, 0.1, 1.0, 10), s.simulate(max_events=10).q, atol=1e-8
    )


def test_montecarlo_quick_reports_overhead_and_dask(tmp_path):
    out = tmp_path / "mc.json"
    res = _run("--montecarlo", "--quick", "--size", "100000", "--json", str(out), timeout=300)
    assert res.returncode == 0, res.stderr
    for name in ("particles", "broadcast", "wall"):
        line = next(x for x in res.stdout.splitlines() if x.startswith(name))
        assert re.search(r"ns +-?\d+\.\d+%", line), line
    recs = {r["experiment"]: r for r in json.loads(out.read_text())["records"]}
    for name in ("particles", "broadcast", "wall"):
        r = recs[name]
        assert r["run_drawn_ns"] > 0 and r["impact_ns"] > 0
        assert r["overhead"] == pytest.approx(r["run_drawn_ns"] / r["impact_ns"] - 1)
        assert r["fused_vs_numpy"] == pytest.approx(r["run_numpy_ns"] / r["fused_ns"])
    if importlib.util.find_spec("distributed") is not None:
        assert "of local" in res.stdout and recs["wall dask"]["dask_rate"] > 0


def test_numba_is_compiled_for_carom_level_unless_the_caller_chose():
    code = (
        "import os; from carom._bench.peers.report import _numba_cpu_for_carom_level as f; "
        "print(f(), os.environ.get('NUMBA_CPU_NAME'))"
    )

    def ask(simd, **env):
        keep = {k: v for k, v in os.environ.items() if k not in ("CAROM_SIMD", "NUMBA_CPU_NAME")}
        r = subprocess.run(
            [sys.executable, "-c", code],
            env={**keep, "CAROM_SIMD": simd, **env},
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        assert r.returncode == 0, r.stderr
        return r.stdout.split()

    assert ask("portable") == ["x86-64-v2", "x86-64-v2"]
    assert ask("portable", NUMBA_CPU_NAME="znver3") == ["None", "znver3"]
