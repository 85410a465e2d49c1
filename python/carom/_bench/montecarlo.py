"""``bench --montecarlo``: what a Monte Carlo run of :mod:`carom.montecarlo` costs beside the
bare impacts, timed side by side in one process (round-robin rounds).

For each experiment, on the same chunks: ``carom.impact`` alone on pre-drawn samples; the run's
general path on those pre-drawn samples (its overhead: observing, reducing, merging); the run
with the same laws drawn by NumPy in a sampler of the user's (the general path as a user
would write it); the fused path (drawn, struck and reduced in the core); and, with
dask.distributed installed, the whole run on a two-process ``LocalCluster`` against the same
run locally."""

from __future__ import annotations

import importlib.util
import os
import time

from .. import impact
from ..montecarlo import experiments, run
from ..montecarlo._run import CHUNK
from .timing import interleaved


def _presampled(ex, n, chunk):
    key = ex.sample.key(0)
    return [ex.sample.draw(key, i, min(chunk, n - i)) for i in range(0, n, chunk)]


def montecarlo_table(args) -> list[dict]:
    quick = args.quick
    n = args.size or (200_000 if quick else 2_000_000)
    chunk = CHUNK
    repeat = args.repeat or (3 if quick else 7)
    rows: list[dict] = []
    print(f"\nMonte Carlo runs (carom.montecarlo): n = {n:,}, chunk = {chunk:,}")
    print(
        f"{'experiment':12s} {'impact alone':>13s} {'run, drawn':>11s} {'overhead':>9s} "
        f"{'NumPy sampler':>14s} {'fused':>9s} {'fused vs NumPy':>15s} {'vs impact':>10s}"
    )
    for name in ("particles", "broadcast", "wall"):
        ex = experiments.ALL[name]()
        chunks = _presampled(ex, n, chunk)

        def bare(chunks=chunks):
            for kw in chunks:
                impact(**kw)

        def drawn(chunks=chunks):
            it = iter(chunks)
            return run(lambda rng, size, it=it: next(it), n, chunk=chunk, progress=False)

        def numpy_sampler(ex=ex):
            return run(ex.sample._numpy, n, chunk=chunk, progress=False)

        def fused(ex=ex):
            return run(ex.sample, n, chunk=chunk, progress=False)

        impls = {"bare": bare, "drawn": drawn, "numpy": numpy_sampler, "fused": fused}
        t = {k: min(v) for k, v in interleaved(impls, repeat, 60.0).items()}
        row = {
            "experiment": name,
            "n": n,
            "impact_ns": t["bare"] / n * 1e9,
            "run_drawn_ns": t["drawn"] / n * 1e9,
            "overhead": t["drawn"] / t["bare"] - 1,
            "run_numpy_ns": t["numpy"] / n * 1e9,
            "fused_ns": t["fused"] / n * 1e9,
            "fused_vs_numpy": t["numpy"] / t["fused"],
            "fused_vs_impact": t["fused"] / t["bare"],
        }
        rows.append(row)
        print(
            f"{name:12s} {row['impact_ns']:10.1f} ns {row['run_drawn_ns']:8.1f} ns "
            f"{100 * row['overhead']:8.1f}% {row['run_numpy_ns']:11.1f} ns "
            f"{row['fused_ns']:6.1f} ns {row['fused_vs_numpy']:14.2f}× "
            f"{row['fused_vs_impact']:9.2f}×"
        )
    print(
        "targets: the run's overhead over the bare impacts <= 10 % (sampling excluded); the "
        "fused path >= 5× the run with a NumPy sampler, and within 2× of the bare impacts"
    )
    off = {x.strip() for x in os.environ.get("CAROM_BENCH_DISABLE", "").split(",")}
    if "dask" not in off and importlib.util.find_spec("distributed") is not None:
        rows += _dask_rows(args, quick)
    return rows


def _dask_rows(args, quick) -> list[dict]:
    from dask.distributed import Client, LocalCluster

    n = 2_000_000 if quick else 100_000_000
    ex = experiments.wall()
    with (
        LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        Client(cluster) as client,
    ):
        run(ex.sample, 200_000, client=client, progress=False)  # workers warm
        times = {}
        for where in ("local", "dask", "local", "dask"):
            t = time.perf_counter()
            run(ex.sample, n, client=client if where == "dask" else None, progress=False)
            times.setdefault(where, []).append(time.perf_counter() - t)
    loc, dk = min(times["local"]), min(times["dask"])
    print(
        f"\nDask, 2-process LocalCluster, wall, n = {n:,}: local {n / loc / 1e6:.2f} M/s, "
        f"Dask {n / dk / 1e6:.2f} M/s = {100 * loc / dk:.0f} % of local (target >= 80 %)"
    )
    return [{"experiment": "wall dask", "n": n, "local_rate": n / loc, "dask_rate": n / dk}]
