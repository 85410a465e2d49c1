"""``python -m carom precision``: error against run time for every method on the stress suite.

Runs auto (the default: reflect, escalating ill-conditioned impacts to extended precision),
reflect, schur, kkt, reflect with ``precision="extended"`` and the NumPy reference
(:mod:`carom.reference`) over every case of :data:`carom.stress.SUITE`, times each on a large
batch (best of a few repeats) and measures its errors against 60-digit truth on a subsample,
then writes ``DIR/work_precision.json`` (one record per case and method),
``DIR/work_precision.png`` (the work-precision diagram; needs matplotlib:
``pip install 'carom[plot]'``, else it is skipped) and prints a table.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from . import stress

#: label → (method for :func:`carom.stress.run`, precision)
METHODS: dict[str, tuple[str, str]] = {
    "auto (default)": ("auto", "working"),
    "reflect": ("reflect", "working"),
    "schur": ("schur", "working"),
    "kkt": ("kkt", "working"),
    "reflect+extended": ("reflect", "extended"),
    "reference": ("reference", "working"),
}

_STYLE = {
    "auto (default)": ("tab:red", "*"),
    "reflect": ("tab:blue", "o"),
    "schur": ("tab:orange", "s"),
    "kkt": ("tab:green", "^"),
    "reflect+extended": ("tab:purple", "D"),
    "reference": ("tab:gray", "v"),
}

#: The default method: drawn last, above the others, as a large hollow marker, so that the
#: method it agrees with (reflect, or reflect+extended where it escalates) shows through.
_DEFAULT = "auto (default)"


def _marker_style(method: str) -> dict:
    color, marker = _STYLE[method]
    if method == _DEFAULT:
        return dict(marker=marker, ms=15, mfc="none", mec=color, mew=1.5, zorder=4)
    return dict(marker=marker, color=color, ms=7, zorder=2)


#: Errors are drawn on [_FLOOR, 1]: exact answers at the floor, failures clipped at 1.
_FLOOR = 1e-17

DEFAULTS = {"size": 20000, "truth": 48, "repeats": 3}
QUICK = {"size": 300, "truth": 4, "repeats": 1}


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``precision`` subcommand."""
    p = subparsers.add_parser(
        "precision",
        help="work-precision diagram of every method on the stress suite",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", default="precision-out", help="output directory (default: %(default)s)")
    p.add_argument("--quick", action="store_true", help="tiny sizes, for tests")
    p.add_argument("--seed", type=int, default=0, help="seed of the generators (default: 0)")
    p.add_argument("--size", type=int, help=f"impacts per timed batch (default {DEFAULTS['size']})")
    p.add_argument(
        "--truth", type=int, help=f"impacts per case with 60-digit truth ({DEFAULTS['truth']})"
    )
    p.add_argument("--repeats", type=int, help=f"timing repeats, best kept ({DEFAULTS['repeats']})")
    p.add_argument("--threads", type=int, help="worker threads for carom (default: all cores)")
    p.add_argument(
        "--cases", nargs="+", choices=list(stress.SUITE), metavar="CASE", help="subset of cases"
    )
    p.add_argument(
        "--methods", nargs="+", choices=list(METHODS), metavar="METHOD", help="subset of methods"
    )
    p.set_defaults(run=run)
    return p


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _time(fn, repeats: int) -> tuple[float, object]:
    """Best wall time of ``repeats`` calls (after one warm-up call) and the last result."""
    out = fn()
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _finite_or_none(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def measure(
    case: stress.StressCase,
    *,
    methods: list[str] | None = None,
    repeats: int = 3,
    threads: int | None = None,
) -> list[dict]:
    """One record per method (names from :data:`METHODS`, default all) for ``case``."""
    records = []
    for name in methods or list(METHODS):
        method, precision = METHODS[name]
        rec = {
            "method": name,
            "case": case.name,
            "precision": precision,
            "dtype": case.dtype.name,
            "m": case.m,
            "k": case.k,
            "batch_size": case.size,
            "threads": 1 if method == "reference" else (threads or _cores()),
            "n_truth": len(case.truth_index),
            "target_error": case.targets.get("error"),
        }
        try:
            secs, result = _time(
                lambda method=method, precision=precision: stress.solve(
                    case, method, precision, threads
                ),
                repeats,
            )
            res = stress.run(case, method, precision, result=result)
        except Exception as exc:  # a method that cannot run this case at all
            rec.update(
                ns_per_impact=None,
                median_error=None,
                max_error=None,
                failed_fraction=1.0,
                error_message=f"{type(exc).__name__}: {exc}",
            )
            records.append(rec)
            continue
        s = res.summary()
        rec.update(
            ns_per_impact=secs / case.size * 1e9,
            median_error=_finite_or_none(s["median_error"]),
            max_error=_finite_or_none(s["max_error"]),
            max_mu_error=_finite_or_none(s["max_mu_error"]),
            max_energy=_finite_or_none(s["max_energy"]),
            median_cond=_finite_or_none(s["median_cond"]),
            failed_fraction=s["failed_fraction"],
            nonfinite=s["nonfinite"],
            statuses=s["statuses"],
        )
        t = rec["target_error"]
        rec["meets_target"] = bool(
            t is not None
            and rec["max_error"] is not None
            and rec["max_error"] <= t
            and rec["failed_fraction"] == 0
        )
        records.append(rec)
    return records


def _fmt(x, spec=".1e") -> str:
    return "—" if x is None else format(x, spec)


def table(records: list[dict]) -> str:
    """The records as a fixed-width text table."""
    head = (
        f"{'case':<20} {'method':<17} {'median err':>10} {'max err':>9} {'ns/impact':>9} "
        f"{'failed':>6} {'target':>7}  ok"
    )
    lines = [head, "-" * len(head)]
    last = None
    for r in records:
        if last is not None and r["case"] != last:
            lines.append("")
        last = r["case"]
        ok = "" if r["target_error"] is None else ("yes" if r.get("meets_target") else "no")
        if "error_message" in r:
            ok = r["error_message"][:40]
        lines.append(
            f"{r['case']:<20} {r['method']:<17} {_fmt(r['median_error']):>10} "
            f"{_fmt(r['max_error']):>9} {_fmt(r['ns_per_impact'], '.0f'):>9} "
            f"{r['failed_fraction']:>6.0%} {_fmt(r['target_error'], '.0e'):>7}  {ok}"
        )
    return "\n".join(lines)


def figure(records: list[dict]):
    """Work-precision diagram: one panel per case, one marker series per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    cases = list(dict.fromkeys(r["case"] for r in records))
    ncol = min(4, len(cases))
    nrow = math.ceil((len(cases) + 1) / ncol)  # one spare slot for the legend
    fig, axes = plt.subplots(
        nrow, ncol, figsize=(4.2 * ncol, 3.3 * nrow), squeeze=False, constrained_layout=True
    )
    flat = axes.ravel()
    ns = [r["ns_per_impact"] for r in records if r["ns_per_impact"]]
    xlo, xhi = (min(ns) / 2, max(ns) * 2) if ns else (1, 1e4)
    for ax, name in zip(flat, cases, strict=False):
        # the default method last: on top of the others
        rows = sorted(
            (r for r in records if r["case"] == name), key=lambda r: r["method"] == _DEFAULT
        )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(xlo, xhi)
        ax.set_ylim(_FLOOR / 3, 10)
        ax.axhspan(1, 10, color="0.92", zorder=0)
        ax.grid(True, which="major", alpha=0.3)
        target = rows[0]["target_error"]
        if target is not None:
            ax.axhline(target, color="crimson", ls="--", lw=1)
            ax.text(xlo * 1.1, target * 1.6, "target", color="crimson", fontsize=7)
        r0 = rows[0]
        title = f"{name}  (m={r0['m']}, k={r0['k']}, {r0['dtype']})"
        skipped, flagged = [], []
        for r in rows:
            color, _ = _STYLE[r["method"]]
            style = _marker_style(r["method"])
            z = style["zorder"]
            default = r["method"] == _DEFAULT
            x = r["ns_per_impact"]
            if x is None:
                skipped.append(r["method"])
                continue
            med, top = r["median_error"], r["max_error"]
            if med is not None:
                y0 = max(min(med, 1.0), _FLOOR)
                y1 = max(min(top, 1.0), _FLOOR)
                bar = dict(lw=1.2, alpha=0.9) if default else dict(lw=2, alpha=0.6)
                ax.plot([x, x], [y0, y1], color=color, zorder=z, **bar)
                ax.plot(x, y0, ls="none", gid=r["method"], **style)
                tick = dict(ms=16, mew=1.2) if default else dict(ms=12, mew=2)
                ax.plot(x, y1, marker="_", color=color, ls="none", zorder=z, **tick)
            if r["failed_fraction"] > 0 or med is None or top >= 1:
                ax.plot(
                    x, 1.0, marker="X", color=color, ms=10, mec="k", mew=0.8, ls="none", zorder=z
                )
            if r["failed_fraction"] > 0:
                flagged.append(f"{r['method']} {r['failed_fraction']:.0%}")
        notes = []
        if flagged:
            notes.append("flagged: " + ", ".join(flagged))
        if skipped:
            notes.append("could not run: " + ", ".join(skipped))
        ax.set_title("\n".join([title, *notes]) if notes else f"{title}\n", fontsize=8.5)
    for ax in flat[len(cases) :]:
        ax.axis("off")
    for ax in axes[:, 0]:
        ax.set_ylabel("error (energy norm, rel.)", fontsize=8)
    for ax in flat[: len(cases)]:
        ax.set_xlabel("ns per impact", fontsize=7, labelpad=1)
        ax.tick_params(labelsize=7)
    handles = []
    for name, (color, _) in _STYLE.items():
        style = {k: v for k, v in _marker_style(name).items() if k not in ("color", "zorder")}
        handles.append(Line2D([], [], color=color, lw=2, label=name, **style))
    handles += [
        Line2D([], [], color="k", marker="_", ms=12, mew=2, ls="none", label="max error"),
        Line2D(
            [],
            [],
            color="w",
            marker="X",
            mfc="0.5",
            mec="k",
            ms=10,
            label="error ≥ 1 or flagged impacts (clipped at 1)",
        ),
        Line2D([], [], color="crimson", ls="--", label="target (default method)"),
    ]
    legend_ax = flat[len(cases)]
    legend_ax.legend(
        handles=handles,
        loc="center",
        fontsize=9,
        frameon=False,
        title="marker: median error (the default on top, hollow)",
    )
    batch = records[0]["batch_size"]
    fig.suptitle(
        f"carom work-precision: error vs 60-digit truth (median marker, bar to max), "
        f"time per impact (batch {batch}, best of repeats); errors of 0 at {_FLOOR:g}",
        fontsize=11,
    )
    return fig


def plot(records: list[dict], path: Path) -> None:
    """Draw :func:`figure` into the PNG file ``path`` (needs matplotlib)."""
    import matplotlib.pyplot as plt

    fig = figure(records)
    fig.savefig(path, dpi=110)
    plt.close(fig)


#: What to install for the picture.
PLOT_EXTRA = "pip install 'carom[plot]'"


def _have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def run(args: argparse.Namespace) -> int:
    """Run the benchmark as configured by the parsed ``args``."""
    cfg = dict(QUICK if args.quick else DEFAULTS)
    for key in cfg:
        if getattr(args, key, None) is not None:
            cfg[key] = getattr(args, key)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    json_path, png_path = out / "work_precision.json", out / "work_precision.png"
    drawing = _have_matplotlib()
    if not drawing:
        print(
            f"matplotlib is not installed: writing {json_path} and the table, not the "
            f"picture {png_path} ({PLOT_EXTRA} to draw it)",
            flush=True,
        )
    labels = args.cases or list(stress.SUITE)
    methods = args.methods or list(METHODS)
    records: list[dict] = []
    t0 = time.perf_counter()
    for label in labels:
        case = stress.make(label, seed=args.seed, size=cfg["size"], n_truth=cfg["truth"])
        records += measure(case, methods=methods, repeats=cfg["repeats"], threads=args.threads)
        print(f"  {label}: done ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    json_path.write_text(json.dumps(records, indent=1) + "\n")
    if drawing:
        plot(records, png_path)
    print(table(records))
    wrote = f"{json_path} and {png_path}" if drawing else f"{json_path}"
    print(
        f"\n{len(records)} records, batch {cfg['size']}, truth {cfg['truth']} per case, "
        f"{time.perf_counter() - t0:.1f} s; wrote {wrote}"
    )
    if not drawing:
        print(f"skipped the picture {png_path}: matplotlib is not installed ({PLOT_EXTRA})")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m carom precision`` without the other subcommands."""
    parser = argparse.ArgumentParser(prog="python -m carom")
    sub = parser.add_subparsers(dest="command", required=True)
    add_parser(sub)
    args = parser.parse_args(["precision", *(sys.argv[1:] if argv is None else argv)])
    return int(args.run(args) or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
