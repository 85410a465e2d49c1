"""Built-in Monte Carlo experiments, each with what a run needs and, where there is one, the
closed-form answer: ``python -m carom montecarlo [name]`` runs them.

>>> from carom.montecarlo import experiments, run
>>> ex = experiments.wall()
>>> s = run(ex.sample, 10_000, progress=False)
>>> lo, hi = s["v"].ci(0.999)
>>> bool(lo[0] < ex.truth["v[0]"] < hi[0])
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from statistics import NormalDist

import numpy as np

from ._samplers import Direction, Impacts, LogUniform, Normal, Uniform


@dataclass(frozen=True)
class Experiment:
    """A sampler with its description and the exact values of some statistics (``truth``:
    the expected value of each named component, the status probabilities in ``p_status``)."""

    name: str
    description: str
    sample: object
    truth: dict = field(default_factory=dict)
    p_status: dict = field(default_factory=dict)


def wall(mean: float = -1.0, scale: float = 0.3, e_low: float = 0.5, e_high: float = 0.9):
    """A particle on a line strikes a wall (``φ = x ≥ 0``, ``n = 1``, unit mass) with velocity
    ``v ~ N(mean, scale²)`` and restitution ``e ~ U(e_low, e_high)``, independent.

    An impact happens when ``v < 0`` (probability ``Φ(−mean/scale)``; otherwise SEPARATING),
    and then ``v⁺ = −e v``, ``Δv = μ = ∓(1 + e) v``. Over the impacts,
    ``E[v | v < 0] = mean − scale φ(a)/Φ(−a)``, ``a = mean/scale``, so
    ``E[v⁺] = −E[e] E[v | v < 0]``, ``E[Δv] = −(1 + E[e]) E[v | v < 0] = −E[μ]``.
    """
    nd = NormalDist()
    a = mean / scale
    p_hit = nd.cdf(-a)
    ev = mean - scale * math.exp(-a * a / 2) / math.sqrt(2 * math.pi) / p_hit
    ee = (e_low + e_high) / 2
    sample = Impacts(
        v=Normal([mean], [scale]), normal=[1.0], mass=[1.0], restitution=Uniform(e_low, e_high)
    )
    return Experiment(
        "wall",
        f"a unit mass strikes a wall: v ~ N({mean}, {scale}²), e ~ U({e_low}, {e_high})",
        sample,
        {
            "v[0]": -ee * ev,
            "dv[0]": -(1 + ee) * ev,
            "mu": (1 + ee) * ev,
        },
        {"OK": p_hit, "SEPARATING": 1 - p_hit},
    )


def two_masses(m1: float = 1.0, m2: float = 3.0, e_low: float = 0.2, e_high: float = 1.0):
    """Two masses on a line, ``x₁ ≤ x₂`` (``n = (−1, 1)``, paper §6b with restitution):
    ``v₁ ~ U(1, 2)``, ``v₂ ~ U(−2, −1)`` (always approaching), ``e ~ U(e_low, e_high)``.

    ``v₁⁺ = v₁ − (1 + e) m₂/(m₁ + m₂) (v₁ − v₂)``, ``v₂⁺ = v₂ + (1 + e) m₁/(m₁ + m₂) (v₁ − v₂)``;
    ``e`` independent of the velocities, so the means are these with every variable replaced
    by its mean.
    """
    ee, e1, e2 = (e_low + e_high) / 2, 1.5, -1.5
    mt = m1 + m2
    sample = Impacts(
        v=Uniform([1.0, -2.0], [2.0, -1.0]),
        normal=[-1.0, 1.0],
        mass=[m1, m2],
        restitution=Uniform(e_low, e_high),
    )
    return Experiment(
        "two-masses",
        f"masses {m1} and {m2} on a line collide: v1 ~ U(1, 2), v2 ~ U(-2, -1), "
        f"e ~ U({e_low}, {e_high})",
        sample,
        {
            "v[0]": e1 - (1 + ee) * m2 / mt * (e1 - e2),
            "v[1]": e2 + (1 + ee) * m1 / mt * (e1 - e2),
            "mu": -(1 + ee) * (e1 - e2) * m1 * m2 / mt,
        },
        {"OK": 1.0},
    )


def particles(restitution: float = 1.0):
    """Two particles in space (m = 6) meet along a uniform direction ``d̂``
    (``n = (−d̂, d̂)``): masses log-uniform over two decades per coordinate, velocities
    standard normal (about half of them approaching; the rest SEPARATING)."""
    sample = Impacts(
        v=Normal(np.zeros(6), 1.0),
        normal=Direction(6, pair=([0, 1, 2], [3, 4, 5])),
        mass=LogUniform(0.1, 10.0),
        restitution=restitution,
    )
    return Experiment(
        "particles",
        "two particles in space collide (m = 6): log-uniform masses, normal velocities, a "
        "uniform line of centres",
        sample,
        {},
        {"OK": 0.5, "SEPARATING": 0.5},
    )


def broadcast(m: int = 12, k: int = 4):
    """One robot pose (``carom.scenes.broadcast``: a planar chain with shared ``M``, ``G``,
    ``n``) struck with velocities ``v ~ N(0, I)`` projected onto ``G v = 0`` in the kinetic
    metric (about half approaching)."""
    from .. import scenes

    s = scenes.broadcast(1, m=m, k=k)
    sample = Impacts(
        v=Normal(np.zeros(m), 1.0),
        normal=s.kwargs["normal"],
        mass_matrix=s.kwargs["mass_matrix"],
        bilateral=s.kwargs.get("bilateral"),
    )
    return Experiment(
        "broadcast",
        f"one pose of a {m}-joint chain with {k} bilateral rows, random velocities",
        sample,
        {},
        {"OK": 0.5, "SEPARATING": 0.5},
    )


ALL = {"wall": wall, "two-masses": two_masses, "particles": particles, "broadcast": broadcast}
