"""Formatting of the reports: numbers, fixed-width tables, the header line, JSON metadata."""

from __future__ import annotations

import math
import os
import platform
import sys
import time

import numpy as np

from .timing import threads_used


def fmt_err(x) -> str:
    """An error to two digits, ``-`` for none, ``0`` for zero."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if x == 0:
        return "0"
    return f"{x:.1e}"


def fmt_ratio(x) -> str:
    """A speed ratio to three significant digits (at most), with an ``x``."""
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x:.2f}x" if x < 10 else f"{x:.1f}x" if x < 100 else f"{x:.0f}x"


def fmt_ns(sec_per_impact: float) -> str:
    """Seconds per impact as nanoseconds, one decimal below 100."""
    ns = sec_per_impact * 1e9
    return f"{ns:.1f}" if ns < 100 else f"{ns:.0f}"


def table(rows: list[list[str]], header: list[str], right: set[int] | None = None) -> str:
    """Fixed-width columns; those in ``right`` (default: all but the first two) aligned
    right."""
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


def jsonable(x):
    """``json.dump``'s ``default=``: NumPy scalars and arrays as Python ones."""
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def header(args) -> str:
    """The first line of every report: versions, cpus, carom's threads and SIMD level."""
    import carom

    threads = threads_used(args.threads)
    simd = carom.show_config("dicts")["simd"]
    why = f"CAROM_SIMD={simd['asked'].strip()}" if simd["asked"] else "this CPU's best"
    return (
        f"carom {carom.__version__} bench — numpy {np.__version__}, python "
        f"{platform.python_version()}, {os.cpu_count()} cpus, carom threads {threads}, "
        f"simd {simd['level']} ({why}; the CPU runs up to {simd['cpu_level']})"
        + (", quick" if args.quick else "")
    )


def meta(args) -> dict:
    """The ``meta`` record of the JSON output: versions, machine, options, time."""
    import carom

    return {
        "carom": carom.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "threads": threads_used(args.threads),
        "simd": carom.show_config("dicts")["simd"]["level"],
        "quick": bool(args.quick),
        "seed": args.seed,
        "argv": sys.argv[1:],
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
