"""``python -m carom bench``: error against run time on the built-in scenes.

Three reports, each measured in one process so that the ratios are fair on a noisy machine
(every timing is the best of several runs):

* default: every method of carom (and the NumPy oracle :mod:`carom.reference`) on the
  scenes of :mod:`carom.scenes`, with the kinetic-energy-norm relative error of ``Δv``
  against 60-digit mpmath truth on a subsample of each batch;
* ``--peers``: carom (default method, float64, all cores) against hand-vectorised NumPy,
  a numba ``prange`` loop, ``jax.jit(jax.vmap(...))`` and Pinocchio's ``impulseDynamics``
  where installed, with the share of memory-copy bandwidth each carom run reaches, the
  split of carom's time between its Python layer and the core, and pass/fail against the
  targets of issue 4;
* ``--scaling``: time per impact against the number of coordinates ``m`` and the batch
  size, and the peak memory of a ten-million-impact batch.
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import json
import math
import os
import platform
import random
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import scenes as _scenes

# ============================================================================================
# command line


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``bench`` subcommand."""
    p = subparsers.add_parser(
        "bench",
        help="error against run time of carom's methods on the built-in scenes",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--quick", action="store_true", help="small batches, few repeats (seconds)")
    p.add_argument(
        "--threads", type=int, default=None, help="worker threads for carom (default: all)"
    )
    p.add_argument(
        "--size",
        type=int,
        default=None,
        help="impacts per scene (default 100000; robot scenes get a fifth)",
    )
    p.add_argument("--repeat", type=int, default=None, help="best of this many runs")
    p.add_argument(
        "--truth", type=int, default=None, help="impacts per scene checked against mpmath"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the scenes (default 0)")
    p.add_argument("--json", metavar="PATH", help="write the measurements as JSON records")
    p.add_argument(
        "--peers",
        action="store_true",
        help="carom against NumPy, numba, JAX, Pinocchio (issue 4 targets)",
    )
    p.add_argument(
        "--scaling", action="store_true", help="time per impact against m and batch size"
    )
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Entry point of ``python -m carom bench``."""
    if args.threads is not None and args.threads < 1:
        raise SystemExit("--threads must be >= 1")
    records: list[dict] = []
    t0 = time.perf_counter()
    print(_header(args))
    if not (args.peers or args.scaling):
        records += methods_table(args)
    if args.peers:
        records += peers_table(args)
    if args.scaling:
        records += scaling_table(args)
    print(f"\ntotal {time.perf_counter() - t0:.1f} s")
    if args.json:
        doc = {"meta": _meta(args), "records": records}
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=1, default=_jsonable)
        print(f"wrote {len(records)} records to {args.json}")
    return 0


# ============================================================================================
# timing and formatting helpers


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


def _fmt_err(x) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if x == 0:
        return "0"
    return f"{x:.1e}"


def _fmt_ratio(x) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x:.2f}x" if x < 10 else f"{x:.1f}x" if x < 100 else f"{x:.0f}x"


def _fmt_ns(sec_per_impact: float) -> str:
    ns = sec_per_impact * 1e9
    return f"{ns:.1f}" if ns < 100 else f"{ns:.0f}"


def _table(rows: list[list[str]], header: list[str], right: set[int] | None = None) -> str:
    right = set(range(2, len(header))) if right is None else right
    cols = list(zip(*([header] + rows), strict=True)) if rows else [[h] for h in header]
    width = [max(len(str(c)) for c in col) for col in cols]

    def line(cells):
        out = []
        for i, c in enumerate(cells):
            out.append(str(c).rjust(width[i]) if i in right else str(c).ljust(width[i]))
        return "  ".join(out).rstrip()

    sep = "  ".join("-" * w for w in width)
    return "\n".join([line(header), sep] + [line(r) for r in rows])


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def _threads_used(threads: int | None) -> int:
    if threads:
        return threads
    import carom

    try:
        return int(carom._core.default_threads())
    except Exception:  # pragma: no cover - an older core
        return os.cpu_count() or 1


def _header(args) -> str:
    import carom

    threads = _threads_used(args.threads)
    return (
        f"carom {carom.__version__} bench — numpy {np.__version__}, python "
        f"{platform.python_version()}, {os.cpu_count()} cpus, carom threads {threads}"
        + (", quick" if args.quick else "")
    )


def _meta(args) -> dict:
    import carom

    return {
        "carom": carom.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "threads": _threads_used(args.threads),
        "quick": bool(args.quick),
        "seed": args.seed,
        "argv": sys.argv[1:],
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }


def _call_kwargs(scene: _scenes.Scene, **opts) -> dict:
    kw = dict(scene.kwargs)
    kw.update({k: v for k, v in opts.items() if v is not None})
    return kw


# ============================================================================================
# 1. the methods table: error against run time


#: (label, method, precision); None marks the NumPy oracle.
METHODS: list[tuple[str, str | None, str | None]] = [
    ("auto (default)", "auto", "working"),
    ("reflect", "reflect", "working"),
    ("schur", "schur", "working"),
    ("kkt", "kkt", "working"),
    ("reflect+extended", "reflect", "extended"),
    ("numpy reference", None, None),
]


def bench_scenes(size: int, seed: int) -> list[_scenes.Scene]:
    """The scenes of the methods table, ``size`` impacts each (a fifth for dense M)."""
    dense = max(1, size // 5)
    return [
        _scenes.particles(size, m=6, k=0, seed=seed),
        _scenes.particles(size, m=6, k=1, seed=seed),
        _scenes.rigid_bodies(size, seed=seed),
        _scenes.robot(dense, m=12, k=4, seed=seed),
        _scenes.broadcast(size, m=12, seed=seed),
    ]


def _truths(scene: _scenes.Scene, idx: np.ndarray) -> list:
    from . import truth

    out = []
    for i in idx:
        v, kw = scene.problem(int(i))
        out.append(truth.exact(v, **kw))
    return out


def _errors(scene: _scenes.Scene, idx, truths, dv) -> list[float]:
    from . import truth

    errs = []
    for i, t in zip(idx, truths, strict=True):
        _, kw = scene.problem(int(i))
        mkw = {"mass": kw["mass"]} if "mass" in kw else {"mass_matrix": kw["mass_matrix"]}
        errs.append(truth.energy_norm_error(np.asarray(dv[int(i)], np.float64), t, **mkw))
    return errs


def methods_table(args) -> list[dict]:
    """Every method on every built-in scene: ns/impact, error against mpmath truth."""
    import carom
    from carom import reference

    size = args.size or (2_000 if args.quick else 100_000)
    repeat = args.repeat or (2 if args.quick else 3)
    n_truth = args.truth if args.truth is not None else (8 if args.quick else 24)
    budget = 1.0 if args.quick else 4.0
    print(
        f"\n== methods: best of {repeat}, error = kinetic-energy-norm relative error of Δv "
        f"against 60-digit mpmath on {n_truth} impacts per scene"
    )
    records = []
    rows = []
    for scene in bench_scenes(size, args.seed):
        idx = np.unique(np.linspace(0, scene.n - 1, min(n_truth, scene.n)).astype(np.int64))
        truths = _truths(scene, idx) if len(idx) else []
        results = []
        for label, method, precision in METHODS:
            if method is None:

                def fn(scene=scene):
                    return reference.impact(scene.v, **scene.kwargs)
            else:

                def fn(scene=scene, method=method, precision=precision):
                    return carom.impact(
                        scene.v,
                        **scene.kwargs,
                        method=method,
                        precision=precision,
                        threads=args.threads,
                    )

            sec, res = _best(fn, repeat, budget)
            errs = _errors(scene, idx, truths, res.dv) if len(idx) else []
            ok = float(np.mean(np.asarray(res.status) == 0))
            results.append((label, method, precision, sec, errs, ok))
            del res
        t_ref = next(r[3] for r in results if r[1] is None)
        for label, method, precision, sec, errs, ok in results:
            rec = {
                "table": "methods",
                "scene": scene.name,
                "m": scene.m,
                "k": scene.k,
                "method": label,
                "precision": precision or "working",
                "n": scene.n,
                "threads": _threads_used(args.threads) if method else 1,
                "seconds": sec,
                "ns_per_impact": sec / scene.n * 1e9,
                "mimpacts_per_s": scene.n / sec / 1e6,
                "err_median": float(np.median(errs)) if errs else None,
                "err_max": float(np.max(errs)) if errs else None,
                "n_truth": len(errs),
                "ok_fraction": ok,
                "speedup_vs_numpy_reference": t_ref / sec,
            }
            records.append(rec)
            rows.append(
                [
                    scene.name,
                    label,
                    f"{scene.n}",
                    _fmt_ns(sec / scene.n),
                    f"{scene.n / sec / 1e6:.2f}",
                    _fmt_err(rec["err_median"]),
                    _fmt_err(rec["err_max"]),
                    "" if ok == 1.0 else f"{ok:.3f}",
                    _fmt_ratio(t_ref / sec),
                ]
            )
        rows.append([""] * 9)
    header = [
        "scene",
        "method",
        "N",
        "ns/impact",
        "M impacts/s",
        "err median",
        "err max",
        "ok<1",
        "vs numpy ref",
    ]
    print(_table(rows[:-1], header))
    print(
        "(ok<1: fraction of impacts with status OK, shown only when not all; "
        "vs numpy ref: speed ratio against carom.reference)"
    )
    return records


# ============================================================================================
# 2. peers: hand-vectorised NumPy, numba, JAX, Pinocchio


class _Copier:
    """``np.copyto`` of ``mbytes`` MB, split over ``threads`` threads (NumPy releases the GIL
    for the copy), as a callable: the yardstick of the bandwidth shares, timed alongside
    carom. ``bytes`` counts what one call reads and writes."""

    def __init__(self, mbytes: int, threads: int = 1):
        from concurrent.futures import ThreadPoolExecutor

        n = mbytes * (1 << 20) // 8
        self.src = np.ones(n)
        self.dst = np.zeros(n)
        self.bytes = 2 * 8 * n
        self.threads = max(1, int(threads))
        cuts = np.linspace(0, n, self.threads + 1).astype(int)
        self.parts = [
            (self.dst[a:b], self.src[a:b]) for a, b in zip(cuts[:-1], cuts[1:], strict=True)
        ]
        self.pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None

    def __call__(self) -> None:
        if self.pool is None:
            np.copyto(self.dst, self.src)
            return
        for f in [self.pool.submit(np.copyto, d, s) for d, s in self.parts]:
            f.result()

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown()


def copy_bandwidth(mbytes: int = 512, repeat: int = 5, threads: int = 1) -> float:
    """Memory-copy bandwidth in bytes/s (read + write) of ``np.copyto`` on ``mbytes`` MB,
    split over ``threads`` threads: one core alone does not reach the machine's bandwidth
    (here two cores copy ~1.8x as fast as one). Copies of a few hundred MB or more: glibc's
    ``memcpy`` streams those past the caches, smaller ones it writes through them (half the
    bandwidth here at 128 MB)."""
    copier = _Copier(mbytes, threads)
    try:
        sec, _ = _best(copier, repeat)
    finally:
        copier.close()
    return copier.bytes / sec


def _bytes_per_impact(scene: _scenes.Scene, outputs: tuple[str, ...] | None = None) -> int:
    """Bytes carom reads and writes per impact: the per-impact inputs (shared operands are
    read once per batch) plus the outputs it writes (v, dv, mu, lam, energy_error, cond in
    float64 and a status byte; ``outputs`` restricts the optional ones)."""
    m, k = scene.m, scene.k
    nbytes = scene.v.itemsize * m
    for key, a in scene.kwargs.items():
        if key in ("restitution",) and np.ndim(a) == 0:
            continue
        if not scene.is_shared(key):
            a = np.asarray(a)
            nbytes += a.itemsize * (a.size // a.shape[0])
    opt = {"dv": m, "lam": k, "energy_error": 1, "cond": 1}
    if outputs is not None:
        opt = {key: w for key, w in opt.items() if key in outputs}
    nbytes += 8 * (m + 1 + sum(opt.values())) + 1  # v, mu, optional ones, status
    return nbytes


def _rel_rows(a, b) -> float:
    """Max over impacts of ‖a − b‖∞ / ‖b‖∞ (rows along the last axis)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    if a.size == 0:
        return 0.0
    if b.ndim == 1:
        a, b = a[:, None], b[:, None]
    num = np.max(np.abs(a - b), axis=-1)
    den = np.max(np.abs(b), axis=-1)
    return float(np.max(num / np.maximum(den, 1e-300)))


def _agreement(ours, theirs: dict) -> float:
    """Largest relative difference between carom's result and a peer's, over the fields
    the peer returns (``v``, ``dv``, ``mu``, ``lam``)."""
    diffs = []
    for key, val in theirs.items():
        if val is None:
            continue
        mine = getattr(ours, key)
        if mine is None:
            continue
        mine = np.asarray(mine).reshape(np.shape(val))
        diffs.append(_rel_rows(val, mine))
    return max(diffs) if diffs else math.nan


# ---- hand-vectorised NumPy: the same formula, written the way a NumPy user would


def numpy_formula(scene: _scenes.Scene) -> dict:
    """``v⁺, Δv, μ, λ`` by eqs. (2.2)–(2.4) in plain vectorised NumPy, specialised to the
    scene: diagonal masses without a factorisation, shared operands solved once."""
    v = scene.v
    kw = scene.kwargs
    e = kw.get("restitution", 1.0)
    n = np.asarray(kw["normal"])
    if "mass" in kw:
        mass = np.asarray(kw["mass"])
        minv_n = n / mass
        if scene.k == 0:
            nwn = np.einsum("ni,ni->n", n, minv_n)
            y = None
            wn = minv_n
        else:
            g = np.asarray(kw["bilateral"])
            minv_g = g / mass[:, None, :]
            a = np.einsum("nki,ni->nk", g, minv_n)
            if scene.k == 1:
                y = a / np.einsum("nki,nki->nk", g, minv_g)
            else:
                aa = g @ np.swapaxes(minv_g, 1, 2)
                y = np.linalg.solve(aa, a[..., None])[..., 0]
            wn = minv_n - np.einsum("nki,nk->ni", minv_g, y)
            nwn = np.einsum("ni,ni->n", n, wn)
        nv = np.einsum("ni,ni->n", n, v)
        mu = (1 + e) * nv / nwn
        dv = -mu[:, None] * wn
        lam = None if y is None else -mu[:, None] * y
        return {"v": v + dv, "dv": dv, "mu": mu, "lam": lam}
    mm = np.asarray(kw["mass_matrix"])
    g = np.asarray(kw["bilateral"]) if scene.k else np.zeros(mm.shape[:-2] + (0, scene.m))
    k = scene.k
    rhs = np.concatenate([np.swapaxes(g, -1, -2), n[..., None]], axis=-1)  # (.., m, k+1)
    x = np.linalg.solve(mm, rhs)
    minv_gt, minv_n = x[..., :k], x[..., k]
    aa = g @ minv_gt
    a = (g @ minv_n[..., None])[..., 0]
    y = np.linalg.solve(aa, a[..., None])[..., 0] if k else a
    wn = minv_n - (minv_gt @ y[..., None])[..., 0]
    nwn = np.sum(n * wn, axis=-1)
    if mm.ndim == 2:  # shared: everything above was done once
        nv = v @ n
        mu = (1 + e) * nv / nwn
        dv = -mu[:, None] * wn[None, :]
        lam = -mu[:, None] * y[None, :]
    else:
        nv = np.einsum("ni,ni->n", n, v)
        mu = (1 + e) * nv / nwn
        dv = -mu[:, None] * wn
        lam = -mu[:, None] * y
    return {"v": v + dv, "dv": dv, "mu": mu, "lam": lam}


# ---- numba: hand-written parallel loops


def _numba_kernels() -> dict:
    import numba
    from numba import njit, prange

    @njit(parallel=True, fastmath=False)
    def diag0(v, n, mass, e):
        nb, m = v.shape
        vp = np.empty_like(v)
        dv = np.empty_like(v)
        mu = np.empty(nb)
        for i in prange(nb):
            nv = 0.0
            nwn = 0.0
            for j in range(m):
                nv += n[i, j] * v[i, j]
                nwn += n[i, j] * n[i, j] / mass[i, j]
            mi = (1.0 + e) * nv / nwn
            mu[i] = mi
            for j in range(m):
                d = -mi * n[i, j] / mass[i, j]
                dv[i, j] = d
                vp[i, j] = v[i, j] + d
        return vp, dv, mu

    @njit(parallel=True, fastmath=False)
    def diag1(v, n, mass, g, e):
        nb, m = v.shape
        vp = np.empty_like(v)
        dv = np.empty_like(v)
        mu = np.empty(nb)
        lam = np.empty((nb, 1))
        for i in prange(nb):
            gg = 0.0
            gn = 0.0
            nn = 0.0
            nv = 0.0
            for j in range(m):
                w = 1.0 / mass[i, j]
                gj = g[i, 0, j]
                nj = n[i, j]
                gg += gj * gj * w
                gn += gj * nj * w
                nn += nj * nj * w
                nv += nj * v[i, j]
            y = gn / gg
            mi = (1.0 + e) * nv / (nn - gn * y)
            mu[i] = mi
            lam[i, 0] = -mi * y
            for j in range(m):
                d = -mi * (n[i, j] - g[i, 0, j] * y) / mass[i, j]
                dv[i, j] = d
                vp[i, j] = v[i, j] + d
        return vp, dv, mu, lam

    @njit(parallel=True, fastmath=False)
    def dense(v, n, mm, g, e):
        nb, m = v.shape
        k = g.shape[1]
        vp = np.empty_like(v)
        dv = np.empty_like(v)
        mu = np.empty(nb)
        lam = np.empty((nb, k))
        for i in prange(nb):
            rhs = np.empty((m, k + 1))
            for j in range(m):
                for r in range(k):
                    rhs[j, r] = g[i, r, j]
                rhs[j, k] = n[i, j]
            x = np.linalg.solve(mm[i], rhs)
            aa = np.empty((k, k))
            a = np.empty(k)
            for r in range(k):
                s = 0.0
                for j in range(m):
                    s += g[i, r, j] * x[j, k]
                a[r] = s
                for c in range(k):
                    s = 0.0
                    for j in range(m):
                        s += g[i, r, j] * x[j, c]
                    aa[r, c] = s
            y = np.linalg.solve(aa, a)
            nwn = 0.0
            nv = 0.0
            wn = np.empty(m)
            for j in range(m):
                s = x[j, k]
                for r in range(k):
                    s -= x[j, r] * y[r]
                wn[j] = s
                nwn += n[i, j] * s
                nv += n[i, j] * v[i, j]
            mi = (1.0 + e) * nv / nwn
            mu[i] = mi
            for r in range(k):
                lam[i, r] = -mi * y[r]
            for j in range(m):
                d = -mi * wn[j]
                dv[i, j] = d
                vp[i, j] = v[i, j] + d
        return vp, dv, mu, lam

    @njit(parallel=True, fastmath=False)
    def shared(v, n, wn, y, nwn, e):
        nb, m = v.shape
        k = y.shape[0]
        vp = np.empty_like(v)
        dv = np.empty_like(v)
        mu = np.empty(nb)
        lam = np.empty((nb, k))
        for i in prange(nb):
            nv = 0.0
            for j in range(m):
                nv += n[j] * v[i, j]
            mi = (1.0 + e) * nv / nwn
            mu[i] = mi
            for r in range(k):
                lam[i, r] = -mi * y[r]
            for j in range(m):
                d = -mi * wn[j]
                dv[i, j] = d
                vp[i, j] = v[i, j] + d
        return vp, dv, mu, lam

    return {
        "diag0": diag0,
        "diag1": diag1,
        "dense": dense,
        "shared": shared,
        "threads": numba.get_num_threads(),
    }


def _numba_runner(nb: dict, scene: _scenes.Scene):
    """A closure running the right numba kernel on the scene, and a warm-up scene."""
    kw = scene.kwargs
    e = float(kw.get("restitution", 1.0))
    n = np.asarray(kw["normal"])
    if "mass" in kw:
        if scene.k == 0:

            def fn():
                vp, dv, mu = nb["diag0"](scene.v, n, kw["mass"], e)
                return {"v": vp, "dv": dv, "mu": mu}

        elif scene.k == 1:

            def fn():
                vp, dv, mu, lam = nb["diag1"](scene.v, n, kw["mass"], kw["bilateral"], e)
                return {"v": vp, "dv": dv, "mu": mu, "lam": lam}

        else:
            return None
        return fn
    mm = np.asarray(kw["mass_matrix"])
    if mm.ndim == 3:

        def fn():
            vp, dv, mu, lam = nb["dense"](scene.v, n, mm, kw["bilateral"], e)
            return {"v": vp, "dv": dv, "mu": mu, "lam": lam}

        return fn
    g = np.asarray(kw["bilateral"])

    def fn():
        # the shared operands solved once in NumPy, then the per-impact loop in numba
        k = g.shape[0]
        x = np.linalg.solve(mm, np.concatenate([g.T, n[:, None]], axis=1))
        y = np.linalg.solve(g @ x[:, :k], g @ x[:, k])
        wn = x[:, k] - x[:, :k] @ y
        vp, dv, mu, lam = nb["shared"](scene.v, n, wn, y, float(n @ wn), e)
        return {"v": vp, "dv": dv, "mu": mu, "lam": lam}

    return fn


# ---- JAX: jit(vmap(one impact))


def _jax_funcs() -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    def diag0(v, n, mass, e):
        wn = n / mass
        mu = (1 + e) * jnp.dot(n, v) / jnp.dot(n, wn)
        dv = -mu * wn
        return v + dv, dv, mu

    def diag_g(v, n, mass, g, e):  # g (k, m)
        minv_g = g / mass
        minv_n = n / mass
        y = jnp.linalg.solve(g @ minv_g.T, g @ minv_n)
        wn = minv_n - minv_g.T @ y
        mu = (1 + e) * jnp.dot(n, v) / jnp.dot(n, wn)
        dv = -mu * wn
        return v + dv, dv, mu, -mu * y

    def dense(v, n, mm, g, e):
        k = g.shape[0]
        x = jnp.linalg.solve(mm, jnp.concatenate([g.T, n[:, None]], axis=1))
        y = jnp.linalg.solve(g @ x[:, :k], g @ x[:, k])
        wn = x[:, k] - x[:, :k] @ y
        mu = (1 + e) * jnp.dot(n, v) / jnp.dot(n, wn)
        dv = -mu * wn
        return v + dv, dv, mu, -mu * y

    return {
        "jax": jax,
        "jnp": jnp,
        "diag0": jax.jit(jax.vmap(diag0, in_axes=(0, 0, 0, None))),
        "diag_g": jax.jit(jax.vmap(diag_g, in_axes=(0, 0, 0, 0, None))),
        "dense": jax.jit(jax.vmap(dense, in_axes=(0, 0, 0, 0, None))),
        "shared": jax.jit(jax.vmap(dense, in_axes=(0, None, None, None, None))),
    }


def _jax_runner(jx: dict, scene: _scenes.Scene):
    jnp = jx["jnp"]
    kw = scene.kwargs
    e = float(kw.get("restitution", 1.0))
    v = jnp.asarray(scene.v)
    n = jnp.asarray(kw["normal"])
    names = ("v", "dv", "mu", "lam")
    if "mass" in kw:
        mass = jnp.asarray(kw["mass"])
        if scene.k == 0:
            f, args = jx["diag0"], (v, n, mass, e)
        else:
            f, args = jx["diag_g"], (v, n, mass, jnp.asarray(kw["bilateral"]), e)
    else:
        mm = jnp.asarray(kw["mass_matrix"])
        g = jnp.asarray(kw["bilateral"])
        f = jx["dense"] if mm.ndim == 3 else jx["shared"]
        args = (v, n, mm, g, e)

    def fn():
        out = f(*args)
        for o in out:
            o.block_until_ready()
        return dict(zip(names, out, strict=False))

    return fn


# ---- Pinocchio: impulseDynamics on a 32-dof humanoid


@dataclass
class _PinProblem:
    model: object
    data: object
    q: np.ndarray  # (N, nq)
    jac: np.ndarray  # (N, k+1, nv): [G; nᵀ]
    scene: _scenes.Scene


def _pinocchio_problem(n: int, seed: int) -> _PinProblem:
    """Pinocchio's random humanoid (nv = 32): the left foot in 6-D contact (k = 6 bilateral
    rows), the right foot striking the ground (n = the vertical row of its Jacobian), at
    ``n`` random configurations; carom gets the same M (crba), G, n and v."""
    import pinocchio as pin

    model = pin.buildSampleModelHumanoidRandom()
    data = model.createData()
    rng = np.random.default_rng([seed, 32])
    jl = model.getJointId("lleg6_joint")
    jr = model.getJointId("rleg6_joint")
    nv = model.nv
    qs = np.empty((n, model.nq))
    mm = np.empty((n, nv, nv))
    g = np.empty((n, 6, nv))
    normal = np.empty((n, nv))
    q0 = pin.neutral(model)
    for i in range(n):
        q = pin.integrate(model, q0, rng.uniform(-0.6, 0.6, nv))
        qs[i] = q
        m_ = np.array(pin.crba(model, data, q))
        mm[i] = np.triu(m_) + np.triu(m_, 1).T
        pin.computeJointJacobians(model, data, q)
        g[i] = pin.getJointJacobian(model, data, jl, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        normal[i] = pin.getJointJacobian(model, data, jr, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[2]
    v = _scenes._admissible_approaching(rng, normal, g)
    kw = {"normal": normal, "mass_matrix": mm, "bilateral": g, "restitution": 1.0}
    scene = _scenes.Scene(
        "humanoid m=32 k=6",
        "Pinocchio random humanoid, left foot in contact, right foot strikes",
        v,
        kw,
        nv,
        6,
    )
    jac = np.concatenate([g, normal[:, None, :]], axis=1)
    return _PinProblem(model, data, qs, jac, scene)


def _pinocchio_impls(pp: _PinProblem) -> dict:
    """Timed loops over Pinocchio's impulseDynamics, one call per impact."""
    import pinocchio as pin

    model, data, qs, jac, vs = pp.model, pp.data, pp.q, pp.jac, pp.scene.v
    n = vs.shape[0]
    out_v = np.empty_like(vs)
    out_imp = np.empty((n, jac.shape[1]))

    def full():
        for i in range(n):
            out_v[i] = pin.impulseDynamics(model, data, qs[i], vs[i], jac[i], 1.0, 0.0)
            out_imp[i] = data.impulse_c
        # M Δv = Jᵀ impulse, carom's M Δv + Gᵀλ + n μ = 0: impulse = −(λ, μ)
        return {"v": out_v, "lam": -out_imp[:, :-1], "mu": -out_imp[:, -1]}

    def crba():
        for i in range(n):
            pin.crba(model, data, qs[i])

    def given():
        # the variant that takes M from an earlier crba: one configuration, n calls
        pin.crba(model, data, qs[0])
        for _ in range(n):
            pin.impulseDynamics(model, data, vs[0], jac[0], 1.0, 0.0)

    return {
        "pinocchio impulseDynamics(q, ...)": full,
        "  of which crba(q)": crba,
        "pinocchio impulseDynamics(M given)": given,
    }


# ---- carom's own split: Python layer against core


@contextlib.contextmanager
def _record_core_calls(log: list):
    """Record every call carom.impact makes into carom._core (name, args), so that the core
    can be timed alone on exactly the arguments the Python layer prepared."""
    from . import _core

    saved = {}
    for name in dir(_core):
        f = getattr(_core, name)
        if name.startswith("impact") and callable(f):
            saved[name] = f

            def wrap(*a, _f=f, _name=name, **k):
                log.append((_name, _f, a, k))
                return _f(*a, **k)

            setattr(_core, name, wrap)
    try:
        yield
    finally:
        for name, f in saved.items():
            setattr(_core, name, f)


def _core_only(call: Callable[[], object]) -> Callable[[], object] | None:
    """A function replaying the core call(s) that ``call`` makes, without the Python layer."""
    log: list = []
    with _record_core_calls(log):
        call()
    if not log:
        return None

    def replay():
        out = None
        for _name, f, a, k in log:
            out = f(*a, **k)
        return out

    return replay


# ---- the peers table


@dataclass
class _Case:
    key: str
    label: str
    make: Callable[[], _scenes.Scene]
    np_ratio: float | None = None  # target: carom at least this many times NumPy
    bw_share: float | None = None  # target: share of copy bandwidth
    vs_numba: bool = False  # target: not slower than numba


def _supports_outputs() -> bool:
    import carom

    try:
        return "outputs" in inspect.signature(carom.impact).parameters
    except (TypeError, ValueError):  # pragma: no cover
        return False


def _peer_modules() -> dict:
    """Which peers are importable (without importing the heavy ones yet). The environment
    variable ``CAROM_BENCH_DISABLE`` (comma-separated names) treats peers as absent."""
    import importlib.util

    off = {x.strip() for x in os.environ.get("CAROM_BENCH_DISABLE", "").split(",")}
    return {
        name: name not in off and importlib.util.find_spec(name) is not None
        for name in ("numba", "jax", "pinocchio")
    }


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


def peers_table(args) -> list[dict]:
    """carom against hand-vectorised NumPy, numba, JAX and Pinocchio on the issue-4 scenes."""
    import carom
    from carom import reference

    q = args.quick
    f = 50 if q else 1
    repeat = args.repeat or (2 if q else 5)
    budget = 2.0 if q else 30.0
    seed = args.seed
    threads = args.threads
    have = _peer_modules()
    print(
        f"\n== peers (one process; each implementation timed round-robin with the others, "
        f"best of {repeat} rounds)"
    )
    notes = [f"{name}: not installed (or disabled), skipped" for name, ok in have.items() if not ok]

    # The yardstick uses the cores carom uses: one thread's copy is well below the
    # machine's bandwidth (printed too, for comparison with earlier figures).
    used = _threads_used(threads)
    copy_mb = 64 if q else 512
    bw1 = copy_bandwidth(copy_mb, 3 if q else 5)
    bw = max(bw1, copy_bandwidth(copy_mb, 3 if q else 5, used)) if used > 1 else bw1
    print(
        f"memory-copy bandwidth (np.copyto, read + write): {bw / 1e9:.1f} GB/s on {used} "
        f"thread(s), {bw1 / 1e9:.1f} GB/s on one (before the scenes; the scenes with a "
        f"bandwidth target time the copy again in their own rounds)"
    )
    # The yardstick of the scenes with a bandwidth target, timed in the same round-robin as
    # carom: the machine's bandwidth drifts by 10 % and more between minutes here, and a
    # share against a figure taken minutes earlier moved with it.
    copier = _Copier(copy_mb, used)
    copy_name = f"memory copy ({copy_mb} MB np.copyto, {used} thread(s))"

    nb = jx = None
    if have["numba"]:
        try:
            nb = _numba_kernels()
            if threads:
                import numba

                numba.set_num_threads(threads)
        except Exception as exc:  # pragma: no cover - broken install
            notes.append(f"numba: failed to set up ({exc!r}), skipped")
    if have["jax"]:
        try:
            jx = _jax_funcs()
        except Exception as exc:  # pragma: no cover
            notes.append(f"jax: failed to set up ({exc!r}), skipped")

    cases = [
        _Case(
            "p0",
            "particles m=6 diag k=0",
            lambda: _scenes.particles(10**6 // f, 6, 0, seed),
            6.0,
            0.70,
            True,
        ),
        _Case(
            "p1",
            "particles m=6 diag k=1",
            lambda: _scenes.particles(10**6 // f, 6, 1, seed),
            8.0,
            0.40,
            True,
        ),
        _Case(
            "dense",
            "dense M per impact m=12 k=4",
            lambda: _scenes.robot(10**5 // f, 12, 4, seed),
            10.0,
        ),
        _Case(
            "bcast",
            "shared M,G,n broadcast m=12",
            lambda: _scenes.broadcast(2 * 10**6 // f, 12, seed),
            3.0,
            0.30,
        ),
        _Case("m32", "robot-like dense M m=32 k=6", lambda: None),
    ]
    outputs_ok = _supports_outputs()
    records: list[dict] = []
    rows: list[list[str]] = []
    split_rows: list[list[str]] = []
    verdicts: list[tuple[str, str, str, bool | None]] = []

    def add(case_label, n, impl, sec, agree=None, share=None, ratio=None):
        records.append(
            {
                "table": "peers",
                "scene": case_label,
                "impl": impl,
                "n": n,
                "seconds": sec,
                "ns_per_impact": sec / n * 1e9,
                "mimpacts_per_s": n / sec / 1e6,
                "carom_speedup": ratio,
                "bandwidth_share": share,
                "agreement": agree,
            }
        )
        rows.append(
            [
                case_label,
                impl,
                str(n),
                _fmt_ns(sec / n),
                f"{n / sec / 1e6:.2f}",
                _fmt_ratio(ratio) if ratio is not None else "",
                f"{100 * share:.0f}%" if share is not None else "",
                _fmt_err(agree) if agree is not None else "",
            ]
        )

    for case in cases:
        label = case.label
        pp = None
        if case.key == "m32":
            npin = 4000 // (10 if q else 1)
            if have["pinocchio"]:
                pp = _pinocchio_problem(npin, seed)
                scene = pp.scene
            else:
                scene = _scenes.robot(npin, 32, 6, seed)
                label += " (planar chain)"
        else:
            scene = case.make()
        n = scene.n

        def call_carom(scene=scene):
            return carom.impact(scene.v, **scene.kwargs, threads=threads)

        impls: dict[str, Callable] = {"carom": call_carom}
        core = _core_only(call_carom)
        if core is not None:
            impls["carom core call alone"] = core
        sub = ("dv", "lam")
        if outputs_ok:

            def call_sub(scene=scene, sub=sub):
                return carom.impact(scene.v, **scene.kwargs, threads=threads, outputs=sub)

            impls["carom outputs=v,dv,mu,lam"] = call_sub
        if n > 1 and "out" in inspect.signature(carom.impact).parameters:
            reused = call_carom()  # buffers reused across calls, as in a Monte Carlo loop

            def call_out(scene=scene, reused=reused):
                return carom.impact(scene.v, **scene.kwargs, threads=threads, out=reused)

            impls["carom out= (reused buffers)"] = call_out
        if case.bw_share is not None:
            impls[copy_name] = copier
        impls["numpy (vectorised formula)"] = lambda scene=scene: numpy_formula(scene)
        if nb is not None:
            fn = _numba_runner(nb, scene)
            if fn is not None:
                _numba_runner(nb, scene.take(slice(0, min(n, 64))))()  # compile
                impls[f"numba prange ({nb['threads']} threads)"] = fn
        if jx is not None and case.key != "m32":
            fn = _jax_runner(jx, scene)
            fn()  # compile for these shapes
            impls["jax jit(vmap)"] = fn
        if pp is not None:
            impls.update(_pinocchio_impls(pp))

        agree: dict[str, float | None] = {}
        keep: dict = {}

        def first(name, out, agree=agree, keep=keep):
            if name == "carom":
                keep["ours"] = out
            elif isinstance(out, dict) and "ours" in keep:
                agree[name] = _agreement(keep["ours"], out)

        best = _interleaved(impls, repeat, budget, first)
        ours = keep.pop("ours")
        # the oracle (slow): on at most 1e5 impacts, timed apart
        if case.key != "m32":
            sub_n = min(n, 20_000 if q else 100_000)
            small = scene.take(slice(0, sub_n))
            t_ref, res = _best(lambda s=small: reference.impact(s.v, **s.kwargs), 2, budget)
            ref_agree = _rel_rows(res.dv, np.asarray(ours.dv)[:sub_n])
            del res
        del ours

        t_c = best["carom"]
        # This scene's yardstick: the copy timed in its rounds, else the one taken first.
        case_bw = copier.bytes / best[copy_name] if copy_name in best else bw
        share = _bytes_per_impact(scene) * n / t_c / case_bw
        add(label, n, "carom", t_c, None, share, 1.0)
        t_core = best.get("carom core call alone", math.nan)
        split_rows.append(
            [
                label,
                _fmt_ns(t_c / n),
                _fmt_ns(t_core / n),
                _fmt_ns((t_c - t_core) / n),
                f"{_bytes_per_impact(scene)}",
            ]
        )
        for name, sec in best.items():
            if name in ("carom", "carom core call alone"):
                continue
            shr = None
            if name == copy_name:
                # As the time the copy takes for carom's bytes: share 100 %.
                sec = _bytes_per_impact(scene) * n / case_bw
                name = f"memory copy of carom's bytes ({case_bw / 1e9:.1f} GB/s)"
                shr = 1.0
                records.append({"table": "bandwidth", "scene": label, "copy_bytes_per_s": case_bw})
            if name.startswith("carom outputs"):
                shr = _bytes_per_impact(scene, sub) * n / sec / case_bw
            add(label, n, name, sec, agree.get(name), shr, sec / t_c)
        if case.key != "m32":
            add(
                label,
                sub_n,
                "carom.reference (oracle)",
                t_ref,
                ref_agree,
                None,
                t_ref * n / sub_n / t_c,
            )
        rows.append([""] * 8)

        # verdicts
        t_np = best["numpy (vectorised formula)"]
        t_nb = next((t for k, t in best.items() if k.startswith("numba")), None)
        if case.np_ratio is not None:
            r = t_np / t_c
            verdicts.append(
                (label, f">= {case.np_ratio:g}x NumPy", _fmt_ratio(r), r >= case.np_ratio)
            )
        if case.vs_numba:
            if t_nb is None:
                verdicts.append((label, "not slower than numba", "numba absent", None))
            else:
                r = t_nb / t_c
                verdicts.append((label, "not slower than numba", _fmt_ratio(r), r >= 1.0))
        if case.bw_share is not None:
            verdicts.append(
                (
                    label,
                    f">= {100 * case.bw_share:.0f}% of copy bandwidth",
                    f"{100 * share:.0f}%",
                    share >= case.bw_share,
                )
            )
        if case.key == "m32":
            if pp is None:
                verdicts.append((label, ">= 2x Pinocchio", "pinocchio absent", None))
            else:
                r = best["pinocchio impulseDynamics(M given)"] / t_c
                verdicts.append((label, ">= 2x Pinocchio (M given)", _fmt_ratio(r), r >= 2))
                r = best["pinocchio impulseDynamics(q, ...)"] / t_c
                verdicts.append((label, "   (vs impulseDynamics with crba)", _fmt_ratio(r), r >= 2))
        del scene, impls, pp

    # ---- one impact from Python
    label = "one impact from Python m=6"
    one = _scenes.particles(1, 6, 0, seed)
    v1 = np.ascontiguousarray(one.v[0])
    n1 = np.ascontiguousarray(one.kwargs["normal"][0])
    m1 = np.ascontiguousarray(one.kwargs["mass"][0])

    def call_one():
        return carom.impact(v1, n1, mass=m1)

    t1 = _per_call(call_one)
    core1 = _core_only(call_one)
    t1c = _per_call(core1) if core1 else math.nan
    add(label, 1, "carom.impact (1-D arrays)", t1, None, None, 1.0)
    add(label, 1, "  of which the core call", t1c)
    split_rows.append([label, _fmt_ns(t1), _fmt_ns(t1c), _fmt_ns(t1 - t1c), ""])
    lists = (v1.tolist(), n1.tolist(), m1.tolist())
    t1l = _per_call(lambda: carom.impact(lists[0], lists[1], mass=lists[2]))
    add(label, 1, "carom.impact (Python lists)", t1l, None, None, t1l / t1)
    sc1 = one.take(slice(0, 1))
    t1n = _per_call(lambda: numpy_formula(sc1))
    add(label, 1, "numpy formula, batch of 1", t1n, None, None, t1n / t1)
    verdicts.append((label, "<= 3 µs per call", f"{t1 * 1e6:.2f} µs", t1 <= 3e-6))

    copier.close()
    header = ["scene", "implementation", "N", "ns/impact", "M/s", "carom x", "copy bw", "agree"]
    print(_table(rows, header, right={2, 3, 4, 5, 6, 7}))
    print(
        "(carom x: how many times faster carom is than that row; copy bw: carom's bytes in + "
        "out per impact × impacts/s as a share of the copy bandwidth; agree: max relative "
        "difference from carom's v, dv, mu, lam)"
    )
    print("\ncarom's time split (ns/impact): the Python layer = carom.impact − the core call alone")
    print(
        _table(
            split_rows,
            ["scene", "carom.impact", "core", "python layer", "bytes/impact"],
            right={1, 2, 3, 4},
        )
    )
    for r in split_rows:
        records.append(
            {
                "table": "split",
                "scene": r[0],
                "carom_ns": r[1],
                "core_ns": r[2],
                "python_ns": r[3],
                "bytes_per_impact": r[4],
            }
        )
    print("\ntargets (issue 4)")
    vrows = []
    for scene_label, target, got, ok in verdicts:
        vrows.append(
            [scene_label, target, got, "skip" if ok is None else ("PASS" if ok else "FAIL")]
        )
        records.append(
            {"table": "targets", "scene": scene_label, "target": target, "got": got, "pass": ok}
        )
    print(_table(vrows, ["scene", "target", "measured", ""], right={2}))
    records.append({"table": "bandwidth", "copy_bytes_per_s": bw, "one_thread_bytes_per_s": bw1})
    for note in notes:
        print("note:", note)
    return records


# ============================================================================================
# 3. scaling


_RSS_SCRIPT = textwrap.dedent(
    """
    import json, resource, sys, time
    import numpy as np
    import carom
    from carom import scenes

    def rss_now():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * resource.getpagesize()

    def rss_peak():
        # VmHWM: this process image's own high-water mark. (getrusage's ru_maxrss would do,
        # but Linux carries the parent's RSS at fork over into the child's ru_maxrss.)
        try:
            with open("/proc/self/status") as f:
                for line in f:
                    if line.startswith("VmHWM:"):
                        return int(line.split()[1]) * 1024
        except OSError:
            pass
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

    n, reps = int(sys.argv[1]), int(sys.argv[2])
    base = scenes.particles(n // reps, 6, 0, 0)
    arrays = {}
    for key, a in (("v", base.v), ("normal", base.kwargs["normal"]),
                   ("mass", base.kwargs["mass"])):
        big = np.empty((n, 6))
        for i in range(reps):  # filled in place: no temporaries of the full size
            big[i * a.shape[0]:(i + 1) * a.shape[0]] = a
        arrays[key] = big
    del base, a
    before = rss_now()
    peak_before = rss_peak()
    t = time.perf_counter()
    r = carom.impact(arrays["v"], arrays["normal"], mass=arrays["mass"])
    sec = time.perf_counter() - t
    peak = rss_peak()
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    out = sum(a.nbytes for a in (r.v, r.dv, r.mu, r.lam, r.status, r.energy_error, r.cond)
              if a is not None)
    print(json.dumps({"n": n, "seconds": sec, "rss_before": before,
                      "rss_peak_before": peak_before, "rss_peak": peak, "ru_maxrss": maxrss,
                      "inputs": sum(a.nbytes for a in arrays.values()), "outputs": out}))
    """
)


def scaling_table(args) -> list[dict]:
    """ns/impact against m (diagonal and dense, k = 0 and m/4) and against batch size."""
    import carom

    q = args.quick
    repeat = args.repeat or (2 if q else 3)
    threads = args.threads
    records: list[dict] = []
    ms = [2, 4, 8, 16] if q else [2, 4, 8, 16, 32, 64]
    print(f"\n== scaling with m (carom default method, float64, best of {repeat})")
    rows = []
    for m in ms:
        row = [str(m)]
        for kind in ("particles", "robot"):
            for k in (0, m // 4):
                work = m * m if kind == "robot" else m
                n = int(np.clip((2e5 if q else 4e6) / work, 200, 2 * 10**5 if q else 10**6))
                gen = _scenes.particles if kind == "particles" else _scenes.robot
                scene = gen(n, m, k, args.seed)
                sec, _ = _best(
                    lambda s=scene: carom.impact(s.v, **s.kwargs, threads=threads), repeat, 2.0
                )
                row.append(_fmt_ns(sec / n))
                records.append(
                    {
                        "table": "scaling-m",
                        "kind": kind,
                        "m": m,
                        "k": k,
                        "n": n,
                        "ns_per_impact": sec / n * 1e9,
                    }
                )
        rows.append(row)
    print(
        _table(
            rows,
            ["m", "diag k=0", "diag k=m/4", "dense k=0", "dense k=m/4"],
            right={0, 1, 2, 3, 4},
        )
    )
    print("(ns/impact; diagonal = scenes.particles, dense = scenes.robot, M per impact)")

    # ---- batch size
    top = 10**5 if q else 10**7
    print(f"\n== scaling with batch size (particles m=6 k=0, best of {repeat})")
    base = _scenes.particles(min(top, 10**6), 6, 0, args.seed)
    rows = []
    sizes = [10**e for e in range(0, int(math.log10(top)) + 1)]
    for n in sizes:
        if n <= base.n:
            scene = base.take(slice(0, n))
        else:
            reps = n // base.n
            kw = dict(base.kwargs)
            kw["normal"] = np.tile(base.kwargs["normal"], (reps, 1))
            kw["mass"] = np.tile(base.kwargs["mass"], (reps, 1))
            scene = _scenes.Scene(base.name, base.description, np.tile(base.v, (reps, 1)), kw, 6, 0)

        def call(s=scene):
            return carom.impact(s.v, **s.kwargs, threads=threads)

        if n <= 10**4:
            sec = _per_call(call, repeat=repeat, min_time=0.05)
        else:
            sec, _ = _best(call, repeat, 4.0)
        rows.append([str(n), _fmt_ns(sec / n), f"{n / sec / 1e6:.2f}", f"{sec * 1e6:.1f}"])
        records.append(
            {"table": "scaling-n", "n": n, "seconds": sec, "ns_per_impact": sec / n * 1e9}
        )
        del scene
    one = base.take(slice(0, 1))
    v1, kw1 = one.problem(0)
    kw1 = {key: np.ascontiguousarray(val) for key, val in kw1.items() if key != "restitution"}
    sec = _per_call(lambda: carom.impact(np.ascontiguousarray(v1), **kw1), repeat=repeat)
    rows.insert(1, ["1 (1-D)", _fmt_ns(sec), f"{1 / sec / 1e6:.2f}", f"{sec * 1e6:.1f}"])
    records.append({"table": "scaling-n", "n": 1, "one_d": True, "seconds": sec})
    print(_table(rows, ["N", "ns/impact", "M impacts/s", "µs/call"], right={0, 1, 2, 3}))
    print(
        "(N = 1 is a batch of shape (1, 6); 1 (1-D) passes 1-D arrays: one impact, Python "
        "numbers back)"
    )

    # ---- threads
    scene = base
    rows = []
    for th in (1, 2):
        sec, _ = _best(lambda th=th, s=scene: carom.impact(s.v, **s.kwargs, threads=th), repeat)
        rows.append([str(th), _fmt_ns(sec / scene.n)])
        records.append(
            {
                "table": "scaling-threads",
                "threads": th,
                "n": scene.n,
                "ns_per_impact": sec / scene.n * 1e9,
            }
        )
    print(f"\nthreads (particles m=6 k=0, N={scene.n})")
    print(_table(rows, ["threads", "ns/impact"], right={0, 1}))
    del base, scene

    # ---- peak memory of a big batch, in a fresh process
    n = 10**5 if q else 10**7
    reps = 1 if q else 100  # a base batch of 1e5, tiled: the generator's temporaries stay small
    try:
        res = subprocess.run(
            [sys.executable, "-c", _RSS_SCRIPT, str(n), str(reps)],
            capture_output=True,
            text=True,
            check=True,
            timeout=300,
        )
        info = json.loads(res.stdout.strip().splitlines()[-1])
        gb = 1e9
        extra = info["rss_peak"] - info["rss_before"]
        if info["rss_peak_before"] >= info["rss_peak"]:  # the high-water mark predates the call
            extra = math.nan
        print(
            f"\npeak RSS, {n} impacts m=6 (fresh process): {info['rss_peak'] / gb:.2f} GB; "
            f"RSS before the call {info['rss_before'] / gb:.2f} GB (inputs "
            f"{info['inputs'] / gb:.2f} GB), so the call added "
            + (f"{extra / gb:.2f} GB" if math.isfinite(extra) else "(hidden by an earlier peak)")
            + f" for {info['outputs'] / gb:.2f} GB of outputs; it took {info['seconds']:.2f} s = "
            f"{info['seconds'] / n * 1e9:.0f} ns/impact"
        )
        info["table"] = "rss"
        records.append(info)
    except (subprocess.SubprocessError, ValueError, IndexError) as exc:
        print(f"\npeak RSS measurement failed: {exc!r}")
    return records
