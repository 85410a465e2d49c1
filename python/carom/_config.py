"""``carom.show_config()``: which SIMD level runs, and why."""

from __future__ import annotations

import platform
import sys

import numpy as np

from . import _core


def show_config(mode: str = "stdout") -> dict | None:
    """Print (``mode="stdout"``) or return (``mode="dicts"``) how this carom runs here.

    The SIMD level its kernels run (``portable``, ``avx2`` or ``avx512``) and why: the best
    this CPU runs, unless ``CAROM_SIMD`` names another; the levels this build holds (every
    x86-64 build holds all three, chosen at run time) and the baseline features it was
    compiled with throughout. Every level gives the same bits. A build this CPU cannot run,
    or a ``CAROM_SIMD`` level that cannot run, is refused when carom is imported
    (``ImportError`` naming why), never with an illegal instruction.
    """
    if mode not in ("stdout", "dicts"):
        raise ValueError(f"mode must be 'stdout' or 'dicts', got {mode!r}")
    simd = dict(_core.simd_config())
    info = {
        "carom": {"version": _version()},
        "simd": simd,
        "threads": _core.default_threads(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "machine": platform.machine(),
    }
    if mode == "dicts":
        return info
    level, asked = simd["level"], simd["asked"]
    why = f"CAROM_SIMD={asked}" if asked else "the best this CPU runs"
    print(f"carom {info['carom']['version']} (python {info['python']}, numpy {info['numpy']})")
    print(
        f"  simd level: {level} ({why}); blocks of {simd['lanes_float64']} float64 or "
        f"{simd['lanes_float32']} float32 impacts"
    )
    print(
        f"  this build: {', '.join(simd['build_levels'])} (baseline: "
        f"{' '.join(simd['build_features']) or 'the target default'})"
    )
    print(f"  this CPU ({info['machine']}): up to {simd['cpu_level']}")
    print(f"  threads: {info['threads']} (rayon's default; threads= per call)")
    return None


def _version() -> str:
    from . import __version__

    return __version__
