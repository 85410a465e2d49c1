"""Timing helpers: best of several runs, per-call loops, round-robin rounds."""

from __future__ import annotations

import math
import os
import random
import time
from collections.abc import Callable


def _best(fn: Callable[[], object], repeat: int, budget: float = math.inf):
    """Best wall time of ``fn()`` over ``repeat`` runs (at least 2 if ``repeat`` >= 2, stop
    early once ``budget`` seconds are spent) and the last result. The previous result is
    dropped before each run, so big outputs are not held twice."""
    best = math.inf
    out = None
    start = time.perf_counter()
    for i in range(max(1, repeat)):
        out = None
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
        if i >= 1 and time.perf_counter() - start > budget:
            break
    return best, out


def _per_call(fn: Callable[[], object], repeat: int = 5, min_time: float = 0.05) -> float:
    """Seconds per call of a fast ``fn``: loops of calls, best of ``repeat`` loops."""
    n = 1
    while True:
        t = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t
        if dt >= min_time or n >= 1 << 22:
            break
        n *= 4
    best = dt / n
    for _ in range(repeat - 1):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t) / n)
    return best


def _interleaved(impls: dict, repeat: int, budget: float, first: Callable) -> dict:
    """Best time of each implementation, timed round-robin (one run of each per round), so
    that a change of load on a shared machine hits every implementation alike. The first
    round runs them in the order given, each later one in a shuffled order (seeded), so
    that none always runs right after the same other: a numba ``prange`` leaves its
    OpenMP workers spinning for milliseconds, which slowed whatever ran next by ~15 %
    (measured on the dense scene; a rotation keeps the neighbours and did not help, a
    pause after every run slowed every implementation).
    After its first run each result goes to ``first(name, result)`` and is then dropped.
    Stops after ``repeat`` rounds, or after 2 once ``budget`` seconds are spent."""
    best = dict.fromkeys(impls, math.inf)
    names = list(impls)
    order = random.Random(len(names))
    start = time.perf_counter()
    for r in range(max(1, repeat)):
        for name in names if r == 0 else order.sample(names, len(names)):
            fn = impls[name]
            t = time.perf_counter()
            out = fn()
            best[name] = min(best[name], time.perf_counter() - t)
            if r == 0:
                first(name, out)
            del out
        if r >= 1 and time.perf_counter() - start > budget:
            break
    return best


def _threads_used(threads: int | None) -> int:
    if threads:
        return threads
    import carom

    try:
        return int(carom._core.default_threads())
    except Exception:  # pragma: no cover - an older core
        return os.cpu_count() or 1
