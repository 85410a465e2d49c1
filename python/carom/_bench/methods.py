"""The methods table: error against run time of every method on the built-in scenes."""

from __future__ import annotations

import numpy as np

from .. import scenes as _scenes
from .tables import fmt_err, fmt_ns, fmt_ratio, table
from .timing import best, threads_used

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
    from .. import truth

    out = []
    for i in idx:
        v, kw = scene.problem(int(i))
        out.append(truth.exact(v, **kw))
    return out


def _errors(scene: _scenes.Scene, idx, truths, dv) -> list[float]:
    from .. import truth

    errs = []
    for i, t in zip(idx, truths, strict=True):
        _, kw = scene.problem(int(i))
        mkw = {"mass": kw["mass"]} if "mass" in kw else {"mass_matrix": kw["mass_matrix"]}
        errs.append(truth.energy_norm_error(np.asarray(dv[int(i)], np.float64), t, **mkw))
    return errs


def _run_methods(scene: _scenes.Scene, args, repeat: int, budget: float, idx, truths):
    """Each method of :data:`METHODS` on ``scene``: (label, method, precision, seconds,
    errors against truth on the impacts ``idx``, fraction of impacts OK)."""
    import carom
    from carom import reference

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

        sec, res = best(fn, repeat, budget)
        errs = _errors(scene, idx, truths, res.dv) if len(idx) else []
        ok = float(np.mean(np.asarray(res.status) == 0))
        results.append((label, method, precision, sec, errs, ok))
        del res
    return results


HEADER = [
    "scene",
    "m",
    "k",
    "method",
    "N",
    "ns/impact",
    "M impacts/s",
    "err median",
    "err max",
    "ok<1",
    "vs numpy ref",
]

LEGEND = (
    "(m: degrees of freedom (coordinates); k: bilateral constraint rows kept through the "
    "impact; ok<1: fraction of impacts with status OK, shown only when not all; "
    "vs numpy ref: speed ratio against carom.reference)"
)


def methods_table(args) -> list[dict]:
    """Every method on every built-in scene: ns/impact, error against mpmath truth."""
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
        results = _run_methods(scene, args, repeat, budget, idx, truths)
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
                "threads": threads_used(args.threads) if method else 1,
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
                    str(scene.m),
                    str(scene.k),
                    label,
                    f"{scene.n}",
                    fmt_ns(sec / scene.n),
                    f"{scene.n / sec / 1e6:.2f}",
                    fmt_err(rec["err_median"]),
                    fmt_err(rec["err_max"]),
                    "" if ok == 1.0 else f"{ok:.3f}",
                    fmt_ratio(t_ref / sec),
                ]
            )
        rows.append([""] * len(HEADER))
    print(table(rows[:-1], HEADER, right={1, 2} | set(range(4, len(HEADER)))))
    print(LEGEND)
    return records
