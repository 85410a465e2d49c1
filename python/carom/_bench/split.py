"""carom's time split: its Python layer against the core call it makes.

The core is timed alone by calling the entry point that ``carom.impact`` calls, with the
arguments it passes: the caller's arrays for ``carom._core.impact_direct`` when that takes
them as they are, else the arrays as :func:`carom._inputs.prepare` converts them for the
general path (``carom._core.impact_f64`` / ``impact_f32``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import _core
from .._impact import core_args
from .._inputs import prepare

#: Every optional output (dv, lam, energy_error, cond), as ``carom.impact`` asks by default.
_ALL_OUTPUTS = (True, True, True, True)


def core_call(
    v,
    normal,
    *,
    mass=None,
    mass_matrix=None,
    bilateral=None,
    restitution=1.0,
    threads: int | None = None,
) -> Callable[[], object]:
    """The core call that ``carom.impact(v, normal, ..., threads=threads)`` makes (default
    method, precision and outputs), as a function of no arguments."""
    direct = (v, normal, mass, mass_matrix, bilateral, restitution, "auto", "working")
    direct += (threads, None, _ALL_OUTPUTS, None)
    if _core.impact_direct(*direct) is not None:
        return lambda: _core.impact_direct(*direct)
    p = prepare(
        v, normal, mass=mass, mass_matrix=mass_matrix, bilateral=bilateral, restitution=restitution
    )
    args = (*core_args(p, threads=threads or 0), _ALL_OUTPUTS)
    run = _core.impact_f32 if p.dtype == np.float32 else _core.impact_f64
    return lambda: run(*args)


@dataclass(frozen=True)
class Split:
    """carom's time against its core's alone, from the runs of each timed side by side.

    ``python`` is the Python layer, ``total − core`` of the best runs, when it is larger than
    ``noise`` (else ``None``: the layer is too small to measure here). ``noise`` bounds what
    the measurement can resolve: the larger gap between either's best and next-best run, or
    the amount by which the core alone came out slower than the whole, if it did.
    """

    total: float
    core: float
    noise: float

    @classmethod
    def of(cls, total_runs: list[float], core_runs: list[float]) -> Split:
        total, core = min(total_runs), min(core_runs)

        def gap(runs: list[float]) -> float:
            s = sorted(runs)
            return s[1] - s[0] if len(s) > 1 else 0.0

        return cls(total, core, max(gap(total_runs), gap(core_runs), core - total))

    @property
    def python(self) -> float | None:
        d = self.total - self.core
        return d if d > self.noise else None
