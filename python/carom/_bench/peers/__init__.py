"""The peers carom is timed against, one module each, and how results are compared.

:mod:`.numpy_formula` (hand-vectorised NumPy), :mod:`.numba_prange` (parallel loops),
:mod:`.jax_vmap` (``jit(vmap(...))``) and :mod:`.pinocchio_humanoid` (``impulseDynamics``);
:mod:`.report` times them against carom. Only NumPy is required: the others are imported
when :func:`available` finds them.
"""

from __future__ import annotations

import importlib.util
import math
import os

import numpy as np


def rel_rows(a, b) -> float:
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


def agreement(ours, theirs: dict) -> float:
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
        diffs.append(rel_rows(val, mine))
    return max(diffs) if diffs else math.nan


def available() -> dict[str, bool]:
    """Which peers are importable (without importing the heavy ones yet). The environment
    variable ``CAROM_BENCH_DISABLE`` (comma-separated names) treats peers as absent."""
    off = {x.strip() for x in os.environ.get("CAROM_BENCH_DISABLE", "").split(",")}
    return {
        name: name not in off and importlib.util.find_spec(name) is not None
        for name in ("numba", "jax", "pinocchio")
    }
