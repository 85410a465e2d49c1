"""Determinism across thread counts and batch chunkings, and fork safety."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
import warnings
from contextlib import contextmanager

import carom
import numpy as np
import pytest
from carom import Status
from conftest import RESULT_FIELDS, assert_bits_equal, random_scene

N_BIG = 6000  # several chunks whatever the chunk size (2048 at most)


def _big_scene(rng, dense, k, m=6, shared=False):
    s = random_scene(rng, (N_BIG,), m=m, k=k, dense=dense)
    if shared:
        one = random_scene(rng, (), m=m, k=k, dense=dense)
        s.mass = None if dense else one.mass
        s.mass_matrix = one.mass_matrix if dense else None
        s.bilateral = one.bilateral
        s.normal = one.normal
        rows = rng.standard_normal((N_BIG, m))
        if k:
            q, _ = np.linalg.qr(one.bilateral.T, mode="complete")
            rows = rows[:, : m - k] @ q[:, k:].T
        s.v = rows  # n·v of either sign: half of them separate
    else:
        s.normal[::97] *= -1
    # sprinkle flagged impacts, so that chunks mix statuses
    s.v[5::113, 0] = np.nan
    return s


SCENES = [
    pytest.param(True, 0, False, id="dense-k0"),
    pytest.param(True, 3, False, id="dense-k3"),
    pytest.param(False, 0, False, id="diag-k0"),
    pytest.param(False, 1, False, id="diag-k1"),
    pytest.param(False, 2, False, id="diag-k2"),
    pytest.param(True, 2, True, id="dense-k2-shared"),
    pytest.param(False, 1, True, id="diag-k1-shared"),
]


@pytest.mark.parametrize(("dense", "k", "shared"), SCENES)
@pytest.mark.parametrize("method", ["reflect", "schur", "kkt", "extended"])
def test_same_bits_for_any_thread_count(rng, dense, k, shared, method):
    s = _big_scene(rng, dense, k, shared=shared)
    kw = s.kwargs()
    if method == "extended":
        kw["precision"] = "extended"
    else:
        kw["method"] = method
    results = [carom.impact(s.v, s.normal, threads=t, **kw) for t in (None, 1, 2, 3)]
    for r in results[1:]:
        for f in RESULT_FIELDS:
            assert_bits_equal(getattr(r, f), getattr(results[0], f), f)
    assert np.any(results[0].status == Status.OK)
    assert np.any(results[0].status == Status.NONFINITE)


@pytest.mark.parametrize(("dense", "k", "shared"), SCENES)
def test_same_bits_for_any_chunking(rng, dense, k, shared):
    s = _big_scene(rng, dense, k, shared=shared)
    full = carom.impact(s.v, s.normal, **s.kwargs())

    def sub(sl):
        kw = s.kwargs()
        for key in ("mass", "mass_matrix", "bilateral", "restitution"):
            a = kw.get(key)
            if a is not None and np.ndim(a) and np.shape(a)[0] == N_BIG:
                kw[key] = a[sl]
        normal = s.normal[sl] if s.normal.ndim == 2 else s.normal
        return carom.impact(s.v[sl], normal, **kw)

    for sl in (slice(1000, 3001), slice(7, None, 3), slice(N_BIG - 5, None), slice(17, 19)):
        r = sub(sl)
        for f in RESULT_FIELDS:
            assert_bits_equal(getattr(r, f), getattr(full, f)[sl], f"{sl} {f}")
    # one impact alone (the single-impact path)
    for i in (0, 2049, N_BIG - 1):
        r = sub(slice(i, i + 1))
        for f in RESULT_FIELDS:
            assert_bits_equal(getattr(r, f), getattr(full, f)[i : i + 1], f"[{i}] {f}")


def test_impact_map_same_bits_for_any_thread_count(rng):
    s = random_scene(rng, (3000,), m=5, k=2, dense=True)
    maps = [carom.impact_map(s.normal, threads=t, **s.kwargs()) for t in (None, 1, 2)]
    for p in maps[1:]:
        assert_bits_equal(p, maps[0], "P")
    part = carom.impact_map(s.normal[100:200], **{k: a[100:200] for k, a in s.kwargs().items()})
    assert_bits_equal(part, maps[0][100:200], "P slice")


# ---------------------------------------------------------------------------------------
# fork


def _work(seed):
    rng = np.random.default_rng(seed)
    s = random_scene(rng, (20000,), m=6, k=2, dense=False)
    r = carom.impact(s.v, s.normal, **s.kwargs())
    p = carom.impact_map(s.normal[:5000], **{k: a[:5000] for k, a in s.kwargs().items()})
    return float(np.sum(r.v)), float(np.sum(p))


def _child(queue, seed):
    queue.put(_work(seed))


FORK_TIMEOUT = 20.0


@contextmanager
def _quiet_fork():
    """Other libraries loaded in the same test process (JAX, for the peer benchmarks) warn
    from their at-fork hooks; with warnings as errors those hooks would raise."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.simplefilter("ignore", DeprecationWarning)
        yield


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_multiprocessing_fork_child_does_not_hang():
    want = _work(1)  # starts the worker threads in the parent first
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=_child, args=(queue, 1))
    with _quiet_fork():
        proc.start()
    proc.join(FORK_TIMEOUT)
    hung = proc.is_alive()
    if hung:
        proc.kill()
        proc.join()
    assert not hung, f"forked child still running after {FORK_TIMEOUT} s"
    assert proc.exitcode == 0
    assert queue.get(timeout=5) == want


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.parametrize("call", ["impact", "impact_map", "impact_threads2"])
def test_os_fork_child_does_not_hang(rng, call):
    s = random_scene(rng, (20000,), m=6, k=1, dense=False)
    kw = s.kwargs()
    carom.impact(s.v, s.normal, **kw)  # the pool is running in the parent
    carom.impact_map(s.normal, **kw)
    read, write = os.pipe()
    with _quiet_fork():
        pid = os.fork()
    if pid == 0:  # child
        code = 1
        try:
            os.close(read)
            if call == "impact":
                out = carom.impact(s.v, s.normal, **kw).v
            elif call == "impact_threads2":
                out = carom.impact(s.v, s.normal, threads=2, **kw).v
            else:
                out = carom.impact_map(s.normal, **kw)
            os.write(write, np.float64(np.sum(out)).tobytes())
            code = 0
        finally:
            os._exit(code)
    os.close(write)
    deadline = time.monotonic() + FORK_TIMEOUT
    status = None
    while time.monotonic() < deadline:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        time.sleep(0.05)
    else:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        os.close(read)
        pytest.fail(f"carom.{call} in a forked child hung (> {FORK_TIMEOUT} s)")
    data = os.read(read, 8)
    os.close(read)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
    if call == "impact_map":
        want = np.sum(carom.impact_map(s.normal, **kw))
    else:
        want = np.sum(carom.impact(s.v, s.normal, **kw).v)
    assert np.frombuffer(data, np.float64)[0] == want
