"""``carom.events.simulate``: the arguments checked and broadcast over the batch of systems,
the run in the Rust core (all cores, without the GIL), the results shaped back."""

from __future__ import annotations

import math
import numbers

import numpy as np

from .. import _core
from .._inputs import _as_array, _flatten, check_options
from ._constraints import Constraint, _real
from ._run import Log, Run


def _state(x, name: str) -> np.ndarray:
    a = _real(x, name)
    if a.ndim == 0:
        raise ValueError(f"{name} must have shape (..., m), got a scalar")
    if a.shape[-1] == 0:
        raise ValueError(f"{name} must have at least one coordinate")
    return a


def _kept(name: str, g: np.ndarray, x: np.ndarray) -> None:
    """``G x = 0`` to the admissibility tolerance of carom.impact (√ε of |G_j| |x|)."""
    gx = np.einsum("...km,...m->...k", g, x)
    scale = np.linalg.norm(g, axis=-1) * np.linalg.norm(x, axis=-1)[..., None]
    if np.any(np.abs(gx) > np.sqrt(np.finfo(np.float64).eps) * scale):
        raise ValueError(f"{name} must satisfy the bilateral rows (G {name} = 0)")


def _max_events(x) -> int | None:
    if x is None:
        return None
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (numbers.Integral, np.integer)):
        raise TypeError(f"max_events must be a positive integer or None, got {type(x).__name__}")
    if x < 1:
        raise ValueError(f"max_events must be a positive integer or None, got {int(x)}")
    return int(x)


def simulate(
    q,
    v,
    *,
    mass=None,
    mass_matrix=None,
    bilateral=None,
    acceleration=None,
    constraints,
    t_final=None,
    max_events=None,
    log=False,
    threads=None,
) -> Run:
    """Run a batch of systems from ``(q, v)`` through their impacts.

    Each system moves freely, ``q(t) = q + v t + a t²/2``, until it strikes one of its
    one-sided ``constraints`` (:class:`Plane`, :class:`Distance`, :class:`Inside`,
    :class:`Capsule`); the impact is resolved by carom's impact map (the constraint's
    gradient as the normal, its restitution, the mass and the bilateral rows kept), and the
    flight goes on. Event times are roots of the constraints along the flights, found in closed
    form (quadratics) or by isolation and bisection (quartics, under an acceleration).

    A system's run ends at ``t_final``, right after its ``max_events``-th impact, when no
    constraint will be struck again (``FREE``), at a Zeno point (``ZENO``) or at an impact
    carom flags (``FLAGGED``). Zeno points: a ball bouncing on a plane with ``e < 1`` under an
    acceleration into it has the tail of its bounces taken in closed form once it lasts less
    than 1e-9 of the run's time (or after 10⁴ bounces in a row), and the run ends at the
    accumulation time at rest on the plane. Other accumulations — in a bowl, a wedge, a
    stadium under gravity — end ``ZENO`` after 64 dissipative impacts in a row each after a
    flight below 1e-9 of the run's time or at grazing incidence (cosine below 1e-6), or when
    the point rests on a constraint that would let it leave: at rest across the constraint,
    its velocity along it kept (sliding contact is not modelled).

    Events at one instant: the earliest crossing first, ties in the order of ``constraints``;
    after an impact, every other constraint the point is on (or, to rounding, beyond) and
    still approaches is struck at the same instant, the first in order, until none
    approaches (one constraint is not struck twice in a row at one instant). In a Newton's
    cradle of touching balls the impulse passes down the line one contact at a time: the last
    ball leaves with the first one's velocity, the others stop.

    Args:
        q, v: (..., m) starting positions and velocities; ``G v = 0`` for bilateral rows.
        mass: (..., m) point masses (unit masses if neither mass nor mass_matrix is given);
            mass_matrix: (..., m, m) symmetric positive definite.
        bilateral: (..., k, m) rows ``G`` kept through the run (``G v = 0``, ``G a = 0``).
        acceleration: (..., m) uniform acceleration ``a`` (gravity, in q's coordinates).
        constraints: a constraint or a sequence of them; their parameters broadcast with the
            batch.
        t_final: (...) the time to run to; max_events: the most impacts a system makes.
            At least one of the two.
        log: ``True`` to log every impact (:class:`Log`), ``"states"`` to log ``q`` and ``v``
            at each as well. Without a log a run needs memory for the batch alone.
        threads: threads to run on (default: all cores).

    Returns:
        :class:`Run`.
    """
    if isinstance(constraints, Constraint):
        constraints = (constraints,)
    try:
        constraints = tuple(constraints)
    except TypeError:
        raise TypeError("constraints must be a constraint or a sequence of them") from None
    if not constraints:
        raise ValueError("constraints must hold at least one constraint")
    for j, c in enumerate(constraints):
        if not isinstance(c, Constraint):
            raise TypeError(
                f"constraints[{j}] must be a Plane, Distance, Inside or Capsule, "
                f"got {type(c).__name__}"
            )
    if log not in (False, True, "states"):
        raise ValueError(f"log must be False, True or 'states', got {log!r}")
    threads = check_options("auto", "working", threads)
    max_events = _max_events(max_events)
    if t_final is None and max_events is None:
        raise ValueError("give t_final or max_events (or both): a run must end")

    q = _state(q, "q")
    v = _state(v, "v")
    m = q.shape[-1]
    if v.shape[-1] != m:
        raise ValueError(f"q and v must have the same last dimension, got {q.shape} and {v.shape}")
    if mass is not None and mass_matrix is not None:
        raise ValueError("give mass or mass_matrix, not both")
    dense = mass_matrix is not None
    if dense:
        mm = _as_array(mass_matrix, "mass_matrix").astype(np.float64, copy=False)
        if mm.ndim < 2 or mm.shape[-2:] != (m, m):
            raise ValueError(f"mass_matrix must have shape (..., {m}, {m}), got {mm.shape}")
        if not np.allclose(mm, np.swapaxes(mm, -1, -2), rtol=1e-12, atol=0):
            raise ValueError("mass_matrix must be symmetric")
        mass_op, mass_core = mm, 2
    else:
        mm = np.ones(m) if mass is None else _as_array(mass, "mass").astype(np.float64)
        if mm.ndim == 0:
            mm = np.broadcast_to(mm, (m,))
        if mm.shape[-1] != m:
            raise ValueError(f"mass must have shape (..., {m}), got {mm.shape}")
        mass_op, mass_core = mm, 1
    if not np.all(np.isfinite(mass_op)):
        raise ValueError(("mass_matrix" if dense else "mass") + " must be finite")
    if not dense and not np.all(mass_op > 0):
        raise ValueError("mass must be positive")
    ops = [("q", q, 1), ("v", v, 1), ("mass_matrix" if dense else "mass", mass_op, mass_core)]
    k = 0
    if bilateral is not None:
        g = _as_array(bilateral, "bilateral").astype(np.float64, copy=False)
        if g.ndim < 2 or g.shape[-1] != m:
            raise ValueError(f"bilateral must have shape (..., k, {m}), got {g.shape}")
        k = g.shape[-2]
        if k >= m:
            raise ValueError(f"bilateral must have fewer rows than q has coordinates ({m})")
        if k:
            ops.append(("bilateral", g, 2))
            _kept("v", g, v)
    if acceleration is not None:
        a = _state(acceleration, "acceleration")
        if a.shape[-1] != m:
            raise ValueError(f"acceleration must have shape (..., {m}), got {a.shape}")
        ops.append(("acceleration", a, 1))
        if k:
            _kept("acceleration", g, a)
    if t_final is not None:
        tf = _as_array(t_final, "t_final").astype(np.float64, copy=False)
        if np.any(np.isnan(tf)) or np.any(tf < 0):
            raise ValueError("t_final must be non-negative")
        ops.append(("t_final", tf[..., None], 1))
    for j, c in enumerate(constraints):
        c._check(m, j)
        try:
            params = c._params(m)
        except ValueError as exc:
            raise ValueError(f"constraints[{j}]: {exc}") from None
        ops.append((f"constraints[{j}] parameters", params, 1))
        ops.append((f"constraints[{j}] restitution", c.restitution[..., None], 1))

    try:
        shape = np.broadcast_shapes(*(a.shape[: a.ndim - core] for _, a, core in ops))
    except ValueError:
        described = ", ".join(f"{name} {a.shape}" for name, a, _ in ops)
        raise ValueError(f"the batch dimensions do not broadcast: {described}") from None
    n = math.prod(shape)
    flat = {name: _flatten(a, core, shape, n, np.float64) for name, a, core in ops}
    if n == 0:
        empty = np.zeros(shape + (m,))
        return Run(
            empty,
            empty.copy(),
            np.zeros(shape),
            np.zeros(shape, np.uint64),
            np.zeros(shape, np.uint8),
            np.zeros(shape),
            None if not log else Log(*(np.zeros(0) for _ in range(5))),
            constraints,
        )
    core_specs = [
        (
            c.kind,
            list(c._point()),
            list(c._second()),
            flat[f"constraints[{j}] parameters"],
            flat[f"constraints[{j}] restitution"],
        )
        for j, c in enumerate(constraints)
    ]
    out = _core.simulate(
        flat["q"],
        flat["v"],
        flat["mass_matrix" if dense else "mass"],
        dense,
        flat.get("bilateral"),
        flat.get("acceleration"),
        core_specs,
        flat.get("t_final"),
        max_events,
        bool(log),
        log == "states",
        threads,
    )
    the_log = None
    if log:
        states = log == "states"
        the_log = Log(
            out["log_system"].astype(np.intp, copy=False),
            out["log_time"],
            out["log_constraint"].astype(np.intp, copy=False),
            out["log_mu"],
            out["log_status"],
            out["log_q"].reshape(-1, m) if states else None,
            out["log_v"].reshape(-1, m) if states else None,
        )
    return Run(
        out["q"].reshape(shape + (m,)),
        out["v"].reshape(shape + (m,)),
        out["t"].reshape(shape),
        out["events"].reshape(shape),
        out["outcome"].reshape(shape),
        out["energy_error"].reshape(shape),
        the_log,
        constraints,
    )
