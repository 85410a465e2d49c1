"""What an event-driven run returns: each system's final state and how its run ended, and the
log of its impacts if asked for."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np


class Outcome(enum.IntEnum):
    """How a system's run ended."""

    #: At ``t_final``: the state there.
    T_FINAL = 0
    #: Right after its ``max_events``-th impact: the state just after it.
    MAX_EVENTS = 1
    #: No constraint will ever be struck again: the state just after its last impact, or at
    #: ``t_final`` if one was given.
    FREE = 2
    #: At the accumulation point of infinitely many impacts in finite time (a ball bouncing
    #: under gravity with ``e < 1``), at rest on the constraint.
    ZENO = 3
    #: At an impact carom flags (its status in the log): the state just before it.
    FLAGGED = 4


@dataclass(frozen=True, eq=False)
class Log:
    """The impacts of a run, one row each, by system and then by time.

    ``system``: the system's flat index in the batch (``np.unravel_index(system,
    run.shape)`` for its position); ``time``; ``constraint``: index into the run's
    ``constraints``; ``mu``: the impulse multiplier of the impact (eq. 2.2, for the
    constraint's gradient as carom takes it); ``status``: the impact's :class:`carom.Status`
    (``OK`` but for a run's last, flagged impact). With ``log="states"``, ``q`` (the
    position at the impact) and ``v`` (the velocity just after it), rows of ``m``.
    """

    system: np.ndarray
    time: np.ndarray
    constraint: np.ndarray
    mu: np.ndarray
    status: np.ndarray
    q: np.ndarray | None = None
    v: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.time)

    def of(self, system: int) -> Log:
        """The rows of one system (by its flat index)."""
        lo, hi = np.searchsorted(self.system, [system, system + 1])
        cut = slice(int(lo), int(hi))
        return Log(
            self.system[cut],
            self.time[cut],
            self.constraint[cut],
            self.mu[cut],
            self.status[cut],
            None if self.q is None else self.q[cut],
            None if self.v is None else self.v[cut],
        )

    def to_frame(self):
        """The log as a pandas DataFrame (``q_j``/``v_j`` columns with states)."""
        import pandas as pd

        cols = {
            "system": self.system,
            "time": self.time,
            "constraint": self.constraint,
            "mu": self.mu,
            "status": self.status,
        }
        for name, a in (("q", self.q), ("v", self.v)):
            if a is not None:
                for j in range(a.shape[1]):
                    cols[f"{name}{j}"] = a[:, j]
        return pd.DataFrame(cols)


@dataclass(frozen=True, eq=False)
class Run:
    """The end of each system's run (arrays of the batch's shape, ``(..., m)`` for states).

    ``q``, ``v``: the final state; ``t``: the time each system reached; ``events``: impacts
    per system; ``outcome``: how each run ended (:class:`Outcome` values); ``energy_error``:
    the relative drift of kinetic plus potential energy beyond what restitution took,
    ``(E_end − E_start + E_restitution) / |E_start|``; ``log``: the impacts (``log=True``),
    else ``None``; ``constraints``: as given.
    """

    q: np.ndarray
    v: np.ndarray
    t: np.ndarray
    events: np.ndarray
    outcome: np.ndarray
    energy_error: np.ndarray
    log: Log | None
    constraints: tuple

    @property
    def shape(self) -> tuple[int, ...]:
        """The batch's shape."""
        return self.t.shape

    def outcome_counts(self) -> dict[Outcome, int]:
        """How many systems ended each way."""
        counts = np.bincount(self.outcome.ravel(), minlength=len(Outcome))
        return {o: int(counts[o]) for o in Outcome}

    def __repr__(self) -> str:
        counts = {o.name: c for o, c in self.outcome_counts().items() if c}
        return (
            f"Run(systems={self.t.size}, impacts={int(self.events.sum())}, outcomes={counts}, "
            f"logged={None if self.log is None else len(self.log)})"
        )
