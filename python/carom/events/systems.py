"""The classic systems of event-driven mechanics, ready to run, with their closed-form facts.

Each builder returns a :class:`System`: starting states ``q``, ``v`` (a batch of ``n`` random
starts where the system has them, drawn from ``seed``) and the keyword arguments of
:func:`carom.events.simulate` (masses, constraints, acceleration, bilateral rows);
``system.simulate(t_final=…, max_events=…, log=…)`` runs it. The billiards are a unit-speed
point in a table, its start uniform in the table and its direction uniform on the circle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._constraints import Capsule, Distance, Inside, Plane
from ._run import Run
from ._simulate import simulate


@dataclass(frozen=True, eq=False)
class System:
    """A system to run: starting states and the arguments of :func:`simulate`, and the facts
    its theory states (``facts``)."""

    name: str
    q: np.ndarray
    v: np.ndarray
    kwargs: dict
    facts: dict = field(default_factory=dict)

    def simulate(self, **options) -> Run:
        """:func:`carom.events.simulate` of this system (``t_final``, ``max_events``, ``log``,
        ``threads`` as there)."""
        return simulate(self.q, self.v, **self.kwargs, **options)


def galperin(digits: int, n: int | None = None, *, split: bool = False, seed: int = 0) -> System:
    """Galperin's blocks: a small block (mass 1) at rest between a wall and a big one (mass
    ``100**(digits − 1)``) at ``x = 2`` moving towards it at unit speed. The blocks collide
    with each other and the small one with the wall ``⌈π/θ⌉ − 1`` times, θ = arctan √(m/M):
    the first ``digits`` digits of π (G. Galperin, *Playing pool with π*, Regular and Chaotic
    Dynamics 8, 2003). In the kinetic metric the point reflects in a wedge of angle θ.

    Coordinates ``(x₁, x₂)`` on a line, constraints ``x₁ ≥ 0`` (the wall) and ``x₂ ≥ x₁``;
    the small block at ``x₁ = 1``, or with ``n``, a batch of ``n`` starts with ``x₁`` uniform
    in ``(0.1, 1.9)`` (the same count for each). ``split``: the big block as two halves
    ``(x₂, x₃)`` welded by the bilateral row ``v₂ = v₃`` (the same count).
    """
    if digits < 1:
        raise ValueError(f"digits must be at least 1, got {digits}")
    big = 100.0 ** (digits - 1)
    theta = math.atan(math.sqrt(1.0 / big))
    facts = {"collisions": math.ceil(math.pi / theta) - 1, "theta": theta}
    x1 = 1.0 if n is None else np.random.default_rng(seed).uniform(0.1, 1.9, n)
    if not split:
        q = np.stack(np.broadcast_arrays(x1, 2.0), axis=-1)
        return System(
            "galperin",
            q,
            np.broadcast_to([0.0, -1.0], q.shape).copy(),
            {
                "mass": np.array([1.0, big]),
                "constraints": (Plane([1.0, 0.0]), Plane([-1.0, 1.0])),
            },
            facts,
        )
    q = np.stack(np.broadcast_arrays(x1, 2.0, 2.0), axis=-1)
    return System(
        "galperin (split)",
        q,
        np.broadcast_to([0.0, -1.0, -1.0], q.shape).copy(),
        {
            "mass": np.array([1.0, big / 2, big / 2]),
            "bilateral": np.array([[0.0, 1.0, -1.0]]),
            "constraints": (Plane([1.0, 0.0, 0.0]), Plane([-1.0, 1.0, 0.0])),
        },
        facts,
    )


def three_balls(masses=(1.0, 1.0, 1.0), velocities=(1.0, 0.0, 0.0), gaps=(1.0, 1.0)) -> System:
    """Three point balls on a line, ``x₁ ≤ x₂ ≤ x₃`` (constraints ``x₂ − x₁ ≥ 0``,
    ``x₃ − x₂ ≥ 0``), with elastic impacts: a finite sequence of collisions whose final
    velocities are rational functions of the masses and starting velocities."""
    x = np.array([0.0, gaps[0], gaps[0] + gaps[1]])
    return System(
        "three balls",
        x,
        np.array(velocities, dtype=np.float64),
        {
            "mass": np.array(masses, dtype=np.float64),
            "constraints": (Plane([-1.0, 1.0, 0.0]), Plane([0.0, -1.0, 1.0])),
        },
    )


def newtons_cradle(balls: int = 5, *, moving: int = 1, speed: float = 1.0) -> System:
    """Newton's cradle as balls of diameter 1 touching on a line (``x_{i+1} − x_i ≥ 1``), the
    first ``moving`` of them coming in at ``speed``, at a distance 1 from the rest. Under
    :func:`simulate`'s rule (one contact at a time, in order) the impulse passes down the
    line: the last ``moving`` balls leave at ``speed`` and the others stop — the textbook
    outcome, which a simultaneous-impact law would not give for every mass ratio."""
    if not 1 <= moving < balls:
        raise ValueError("moving must be at least 1 and fewer than the balls")
    x = np.arange(balls, dtype=np.float64)
    x[:moving] -= 1.0
    v = np.zeros(balls)
    v[:moving] = speed
    cons = []
    for i in range(balls - 1):
        n = np.zeros(balls)
        n[i], n[i + 1] = -1.0, 1.0
        cons.append(Plane(n, 1.0))
    final = np.zeros(balls)
    final[balls - moving :] = speed
    return System(
        "newton's cradle",
        x,
        v,
        {"mass": np.ones(balls), "constraints": tuple(cons)},
        {"final_velocity": final},
    )


def bouncing_ball(
    height: float = 1.0, *, gravity: float = 9.81, restitution: float = 0.9
) -> System:
    """A ball dropped from ``height`` onto the floor ``y ≥ 0`` under ``gravity``. With
    ``e < 1`` it bounces infinitely often in finite time: it lands first at
    ``t₁ = √(2h/g)`` with speed ``v₁ = g t₁``, and the flights after that shrink by ``e``, so
    it comes to rest at ``t₁ + 2 v₁ e / (g (1 − e))``."""
    t1 = math.sqrt(2 * height / gravity)
    v1 = gravity * t1
    facts = {"first_impact": t1}
    if restitution < 1:
        facts["rest_time"] = t1 + 2 * v1 * restitution / (gravity * (1 - restitution))
    return System(
        "bouncing ball",
        np.array([height]),
        np.array([0.0]),
        {
            "acceleration": np.array([-gravity]),
            "constraints": (Plane([1.0], 0.0, restitution=restitution),),
        },
        facts,
    )


def _starts(inside, box, n, seed, margin=1e-3):
    """``n`` points uniform in a table (rejection from its bounding box) and unit velocities
    in uniform directions."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
    pts = np.empty((0, 2))
    while len(pts) < n:
        c = rng.uniform(lo, hi, (2 * n + 16, 2))
        pts = np.concatenate([pts, c[inside(c, margin)]])
    ang = rng.uniform(0, 2 * np.pi, n)
    return pts[:n], np.stack([np.cos(ang), np.sin(ang)], -1)


def _billiard(name, n, seed, inside, box, constraints, facts=None) -> System:
    q, v = _starts(inside, box, 1 if n is None else n, seed)
    if n is None:
        q, v = q[0], v[0]
    return System(name, q, v, {"constraints": tuple(constraints)}, facts or {})


def circle(n: int | None = None, *, radius: float = 1.0, seed: int = 0) -> System:
    """A point in a circle. Integrable: the angular momentum ``L = q × v`` is kept, every
    chord subtends the same central angle ``2 arccos(|L| / (R |v|))``, so the k-th impact is
    at the polar angle ``φ₁ + sign(L) (k − 1) · 2 arccos(|L| / (R |v|))``."""
    return _billiard(
        "circle",
        n,
        seed,
        lambda p, e: np.hypot(*p.T) < radius * (1 - e),
        ([-radius] * 2, [radius] * 2),
        [Inside([0, 1], center=0.0, semi_axes=radius)],
    )


def ellipse(n: int | None = None, *, a: float = 2.0, b: float = 1.0, seed: int = 0) -> System:
    """A point in the ellipse ``(x/a)² + (y/b)² ≤ 1``. Integrable: the product of the angular
    momenta about the two foci ``(±√(a² − b²), 0)`` is kept (Joachimsthal's integral)."""
    return _billiard(
        "ellipse",
        n,
        seed,
        lambda p, e: (p[:, 0] / a) ** 2 + (p[:, 1] / b) ** 2 < (1 - e) ** 2,
        ([-a, -b], [a, b]),
        [Inside([0, 1], center=[0.0, 0.0], semi_axes=[a, b])],
        {"foci": ((-math.sqrt(a * a - b * b), 0.0), (math.sqrt(a * a - b * b), 0.0))},
    )


def stadium(
    n: int | None = None, *, length: float = 2.0, radius: float = 1.0, seed: int = 0
) -> System:
    """Bunimovich's stadium: two half-disks of ``radius`` joined by straight sides of
    ``length`` — the points within ``radius`` of a segment. Chaotic (ergodic and mixing)."""
    half = length / 2

    def inside(p, e):
        x = np.clip(p[:, 0], -half, half)
        return np.hypot(p[:, 0] - x, p[:, 1]) < radius * (1 - e)

    return _billiard(
        "stadium",
        n,
        seed,
        inside,
        ([-half - radius, -radius], [half + radius, radius]),
        [Capsule([0, 1], [-half, 0.0], [half, 0.0], radius=radius)],
    )


def _box(half: float):
    """The square ``|x|, |y| ≤ half`` as four planes."""
    return [Plane(n, -half) for n in ([1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0])]


def sinai(n: int | None = None, *, side: float = 2.0, radius: float = 0.5, seed: int = 0) -> System:
    """Sinai's billiard: the square of ``side`` about the origin with a disk of ``radius``
    at its centre taken out (four planes and a distance). Chaotic (dispersing)."""
    half = side / 2

    def inside(p, e):
        return (np.abs(p).max(axis=1) < half * (1 - e)) & (np.hypot(*p.T) > radius * (1 + e))

    return _billiard(
        "sinai",
        n,
        seed,
        inside,
        ([-half] * 2, [half] * 2),
        [*_box(half), Distance([0, 1], radius=radius, center=[0.0, 0.0])],
    )


def polygon(vertices, n: int | None = None, *, seed: int = 0) -> System:
    """A point in the convex polygon of ``vertices`` (counter-clockwise), one plane per side."""
    p = np.asarray(vertices, dtype=np.float64)
    cons = []
    for i in range(len(p)):
        a, b = p[i], p[(i + 1) % len(p)]
        normal = np.array([-(b - a)[1], (b - a)[0]])  # inward for counter-clockwise
        cons.append(Plane(normal, normal @ a))
    normals = np.array([c.normal for c in cons])
    offsets = np.array([float(c.offset) for c in cons])
    scale = np.linalg.norm(normals, axis=1)

    def inside(x, e):
        depth = (x @ normals.T - offsets) / scale
        return np.all(depth > e * np.ptp(p, axis=0).max(), axis=1)

    return _billiard("polygon", n, seed, inside, (p.min(axis=0), p.max(axis=0)), cons)


def disks_in_box(
    disks: int = 4,
    n: int | None = None,
    *,
    radius: float = 0.1,
    side: float = 1.0,
    seed: int = 0,
) -> System:
    """``disks`` equal hard disks (unit mass, ``radius``) in the square ``[0, side]²``:
    coordinates ``(x₀, y₀, x₁, y₁, …)``, four walls per disk and a distance per pair. Started
    on a grid with unit-speed velocities in uniform directions; the total momentum is not
    kept (the walls), the energy is."""
    per = math.ceil(math.sqrt(disks))
    if side / per <= 2 * radius:
        raise ValueError("the disks do not fit on a grid in the box")
    m = 2 * disks
    rng = np.random.default_rng(seed)
    count = 1 if n is None else n
    cells = (np.arange(per) + 0.5) * side / per
    grid = np.array([(x, y) for y in cells for x in cells])[:disks]
    slack = side / per / 2 - radius
    q = grid[None] + rng.uniform(-0.5 * slack, 0.5 * slack, (count, disks, 2))
    ang = rng.uniform(0, 2 * np.pi, (count, disks))
    v = np.stack([np.cos(ang), np.sin(ang)], -1)
    cons = []
    for i in range(disks):
        for axis in range(2):
            lo = np.zeros(m)
            lo[2 * i + axis] = 1.0
            cons.append(Plane(lo, radius))
            cons.append(Plane(-lo, radius - side))
    for i in range(disks):
        for j in range(i + 1, disks):
            cons.append(Distance([2 * i, 2 * i + 1], [2 * j, 2 * j + 1], radius=2 * radius))
    q, v = q.reshape(count, m), v.reshape(count, m)
    if n is None:
        q, v = q[0], v[0]
    return System("disks in a box", q, v, {"mass": np.ones(m), "constraints": tuple(cons)})
