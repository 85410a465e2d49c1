"""``bench --events``: carom's event-driven runs beside the loops a user would write — numba
(one system's loop, ``prange`` over the systems), a Python loop calling ``carom.impact``, and
the PyPI ``billiards`` package where it runs the same system — timed in one process, as
impacts per second per core and ratios (peer's time per impact over carom's)."""

from __future__ import annotations

import importlib.util
import math
import os

import numpy as np

from .. import impact
from ..events import systems
from .timing import best


def _cores(threads: int | None) -> int:
    return threads or os.cpu_count() or 1


def _python_loop_stadium(q, v, events, half=1.0, radius=1.0):
    """One point in the stadium, the event times in Python, each impact by carom.impact."""
    x, y = float(q[0]), float(q[1])
    vel = np.array(v, dtype=np.float64)
    mass = np.ones(2)
    for _ in range(events):
        vx, vy = vel
        t, normal = math.inf, None
        if vy != 0.0:
            ts = ((radius if vy > 0 else -radius) - y) / vy
            if ts > 1e-12 and abs(x + vx * ts) <= half:
                t, normal = ts, (0.0, -math.copysign(1.0, vy))
        for cx in (-half, half):
            dx = x - cx
            aa, bb, cc = vx * vx + vy * vy, 2 * (dx * vx + y * vy), dx * dx + y * y - radius**2
            disc = bb * bb - 4 * aa * cc
            if disc < 0:
                continue
            r = -0.5 * (bb + math.copysign(math.sqrt(disc), bb))
            tc = max(r / aa, cc / r)
            if 1e-12 < tc < t and (x + vx * tc - cx) * cx >= 0:
                t, normal = tc, (cx - x - vx * tc, -(y + vy * tc))
        x, y = x + vx * t, y + vy * t
        vel = impact(vel, normal, mass=mass).v
    return x, y


def _billiards_galperin(digits):
    from billiards import Billiard, InfiniteWall

    b = Billiard(obstacles=[InfiniteWall((0, -1), (0, 1), inside="right")])
    b.add_ball((1, 0), (0, 0), radius=0.1, mass=1)
    b.add_ball((3, 0), (-1, 0), radius=0.1, mass=100.0 ** (digits - 1))
    return len(b.evolve(1e9))


def events_table(args) -> list[dict]:
    """Run the comparison and print its table; returns the measurements as records."""
    quick = args.quick
    cores = _cores(args.threads)
    n = 2_000 if quick else 20_000
    bounces = 200 if quick else 1_000
    repeat = args.repeat or (1 if quick else 3)
    off = {x.strip() for x in os.environ.get("CAROM_BENCH_DISABLE", "").split(",")}
    have_numba = "numba" not in off and importlib.util.find_spec("numba") is not None
    have_billiards = "billiards" not in off and importlib.util.find_spec("billiards") is not None
    numba_cpu = None
    if have_numba:
        from .peers.report import _numba_cpu_for_carom_level

        numba_cpu = _numba_cpu_for_carom_level()
        from .peers import numba_events as nb
    rows: list[dict] = []

    def record(name, impacts, carom_s, peers, used=cores):
        per_core = impacts / carom_s / used
        row = {"system": name, "impacts": impacts, "carom_s": carom_s, "per_core": per_core}
        row.update({f"{k}_ratio": v for k, v in peers.items()})
        rows.append(row)
        ratios = "  ".join(f"{k} {v:6.2f}×" for k, v in peers.items())
        ns = carom_s / impacts * 1e9
        print(f"{name:28s} {ns:8.1f} ns  {per_core / 1e6:6.2f} M/s/core  {ratios}")

    print(f"\n## event-driven runs (carom on {cores} threads; ratios: peer's time over carom's)")
    for name, have in (("numba", have_numba), ("billiards", have_billiards)):
        if not have:
            print(f"{name}: not installed")
    if numba_cpu:
        print(f"numba: compiled for {numba_cpu}, carom's SIMD level")
    print(f"{'system':28s} {'carom':>11s}  {'per core':>14s}  peers")
    for name, make, peer in (
        ("ellipse (a=2, b=1)", lambda: systems.ellipse(n, seed=1), "ellipse"),
        ("stadium (length 2, r=1)", lambda: systems.stadium(n, seed=1), "stadium"),
    ):
        s = make()
        t, run = best(lambda s=s: s.simulate(max_events=bounces, threads=args.threads), repeat)
        impacts = int(run.events.sum())
        peers = {}
        if have_numba:
            fn = nb.ellipse if peer == "ellipse" else nb.stadium
            extra = (2.0, 1.0) if peer == "ellipse" else (1.0, 1.0)
            fn(s.q[:2], s.v[:2], *extra, 2)
            tn, _ = best(lambda fn=fn, s=s, extra=extra: fn(s.q, s.v, *extra, bounces), repeat)
            peers["numba"] = tn / t
        if peer == "stadium":
            few = 200 if quick else 2_000
            tp, _ = best(lambda s=s, few=few: _python_loop_stadium(s.q[0], s.v[0], few), 1)
            peers["Python loop"] = (tp / few) / (t / impacts)
        record(name, impacts, t, peers)

    digits = 6 if quick else 8
    s = systems.galperin(digits)
    t, run = best(lambda: s.simulate(max_events=10**12), repeat)
    peers = {}
    if have_numba:
        nb.galperin(100.0)
        tn, count = best(lambda: nb.galperin(100.0 ** (digits - 1)), repeat)
        peers["numba"] = tn / t
    if have_billiards:
        bd = 3 if quick else 4
        tb, count = best(lambda: _billiards_galperin(bd), 1)
        peers["billiards (PyPI)"] = (tb / count) / (t / int(run.events))
    record(f"Galperin, {digits} digits (1 system)", int(run.events), t, peers, used=1)

    few = 4
    s = systems.galperin(few, n, seed=1)
    t, run = best(lambda: s.simulate(max_events=10**12, threads=args.threads), repeat)
    peers = {}
    if have_numba:
        nb.galperin_batch(s.q[:2, 0].copy(), 100.0)
        x1 = s.q[:, 0].copy()
        tn, _ = best(lambda: nb.galperin_batch(x1, 100.0 ** (few - 1)), repeat)
        peers["numba"] = tn / t
    record(f"Galperin, {few} digits, {n} systems", int(run.events.sum()), t, peers)

    s = systems.disks_in_box(4, n // 4, radius=0.1, seed=1)
    t, run = best(lambda: s.simulate(max_events=bounces // 2, threads=args.threads), repeat)
    peers = {}
    if have_numba:
        nb.disks(s.q[:2], s.v[:2], 0.1, 1.0, 2)
        tn, _ = best(lambda: nb.disks(s.q, s.v, 0.1, 1.0, bounces // 2), repeat)
        peers["numba"] = tn / t
    record("4 disks in a box", int(run.events.sum()), t, peers)
    print(
        "(M/s/core: impacts per second per core; Galperin is one system on one core. "
        "DynamicalBilliards.jl reports ~22 M bounces/s per core for one point.)"
    )
    return rows
