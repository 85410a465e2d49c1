"""Event-driven runs: systems flying freely between impacts, reflected by their one-sided
constraints, every impact resolved by carom's impact map — batched over many systems in the
Rust core.

>>> import carom.events as ev
>>> run = ev.simulate([0.5, 0.0], [1.0, 0.0], constraints=[ev.Plane([-1.0, 0.0], -1.0)],
...                   t_final=2.0)
>>> run.q.tolist(), run.events.tolist()   # off the wall x ≤ 1 at t = 0.5, back to x = −0.5
([-0.5, 0.0], 1)
"""

from . import systems
from ._constraints import Capsule, Constraint, Distance, Inside, Plane
from ._run import Log, Outcome, Run
from ._simulate import simulate

__all__ = [
    "Capsule",
    "Constraint",
    "Distance",
    "Inside",
    "Log",
    "Outcome",
    "Plane",
    "Run",
    "simulate",
    "systems",
]
