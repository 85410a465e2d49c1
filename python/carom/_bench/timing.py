"""Timing helpers: best of several runs, per-call loops, round-robin rounds."""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable


def best(fn: Callable[[], object], repeat: int, budget: float = math.inf):
    """Best wall time of ``fn()`` over ``repeat`` runs (at least 2 if ``repeat`` >= 2, stop
    early once ``budget`` seconds are spent) and the last result. The previous result is
    dropped before each run, so big outputs are not held twice."""
    fastest = math.inf
    out = None
    start = time.perf_counter()
    for i in range(max(1, repeat)):
        out = None
        t = time.perf_counter()
        out = fn()
        fastest = min(fastest, time.perf_counter() - t)
        if i >= 1 and time.perf_counter() - start > budget:
            break
    return fastest, out


def _loop_count(fn: Callable[[], object], min_time: float) -> tuple[int, float]:
    """Calls of ``fn`` per timed loop so that a loop lasts ``min_time``, and that loop's time
    per call."""
    n = 1
    while True:
        t = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t
        if dt >= min_time or n >= 1 << 22:
            return n, dt / n
        n *= 4


def _loop(fn: Callable[[], object], n: int) -> float:
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def per_call(fn: Callable[[], object], repeat: int = 5, min_time: float = 0.05) -> float:
    """Seconds per call of a fast ``fn``: loops of calls, best of ``repeat`` loops."""
    n, first = _loop_count(fn, min_time)
    return min([first] + [_loop(fn, n) for _ in range(repeat - 1)])


def interleaved(
    impls: dict[str, Callable[[], object]],
    repeat: int,
    budget: float,
    first: Callable[[str, object], None] = lambda name, out: None,
) -> dict[str, list[float]]:
    """Wall times of every run of each implementation, timed round-robin (one run of each
    per round) so that a change of load on a shared machine hits every implementation alike.
    The first round runs them in the order given, each later one in a shuffled order
    (seeded): a numba ``prange`` leaves its workers spinning for milliseconds, which slows
    whatever runs right after it. After its first run each result goes to
    ``first(name, result)`` and is then dropped. Stops after ``repeat`` rounds, or after 2
    once ``budget`` seconds are spent."""
    runs: dict[str, list[float]] = {name: [] for name in impls}
    names = list(impls)
    order = random.Random(len(names))
    start = time.perf_counter()
    for r in range(max(1, repeat)):
        for name in names if r == 0 else order.sample(names, len(names)):
            fn = impls[name]
            t = time.perf_counter()
            out = fn()
            runs[name].append(time.perf_counter() - t)
            if r == 0:
                first(name, out)
            del out
        if r >= 1 and time.perf_counter() - start > budget:
            break
    return runs


def interleaved_per_call(
    impls: dict[str, Callable[[], object]], repeat: int = 5, min_time: float = 0.05
) -> dict[str, list[float]]:
    """Seconds per call of fast implementations, side by side: each gets a loop of calls
    lasting about ``min_time``, and every round times one loop of each, in a shuffled order
    (seeded), as :func:`interleaved` does for single runs."""
    counts = {name: _loop_count(fn, min_time)[0] for name, fn in impls.items()}
    loops = {name: (lambda fn=fn, n=counts[name]: _loop(fn, n)) for name, fn in impls.items()}
    runs: dict[str, list[float]] = {name: [] for name in impls}
    names = list(impls)
    order = random.Random(len(names))
    for r in range(max(1, repeat)):
        for name in names if r == 0 else order.sample(names, len(names)):
            runs[name].append(loops[name]())
    return runs


def threads_used(threads: int | None) -> int:
    """The worker threads carom runs on for ``threads=threads``."""
    if threads:
        return threads
    from .. import _core

    return int(_core.default_threads())
