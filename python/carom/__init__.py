"""carom: impact maps of mechanical systems with one-sided constraints.

The jump in velocity when a one-sided constraint becomes active, after V. I. Kirgetov,
"On the purely elastic impact of material systems" (PMM 24(5), 1960), generalised to a
coefficient of restitution, computed in Rust over large NumPy batches.

>>> import carom
>>> r = carom.impact([1.0, 0.0], [-1.0, 1.0], mass=[1.0, 1.0])  # paper §6b
>>> r.v.tolist()
[0.0, 1.0]
"""

from __future__ import annotations

import os as _os

from . import _core, reference
from ._config import show_config
from ._impact import impact, impact_map
from ._result import Impact
from ._status import Status

__all__ = [
    "Impact",
    "Status",
    "events",
    "impact",
    "impact_map",
    "montecarlo",
    "reference",
    "release_buffers",
    "scenes",
    "show_config",
    "stress",
    "truth",
]
__version__ = "0.1.0"


def release_buffers() -> int:
    """Free the result memory carom keeps for reuse; returns the bytes released.

    The larger result arrays of a call (16 KiB and up) — an impact's results, an event run's
    log — once nothing refers to them any more, are kept (at most 512 MiB in all) so that the
    next call of about the same size writes into them instead of into fresh memory, whose
    first touch the operating system makes slow.
    """
    return _core.release_buffers()


_LAZY = ("events", "montecarlo", "scenes", "stress", "truth")


def __getattr__(name: str):
    # The heavier submodules (mpmath behind stress and truth) load on first use.
    if name in _LAZY:
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'carom' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


if hasattr(_os, "register_at_fork"):
    # rayon's worker threads do not survive fork(): a forked child runs serially.
    _os.register_at_fork(after_in_child=_core._after_fork)
