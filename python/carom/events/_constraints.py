"""The one-sided constraints of an event-driven run: the smooth pieces of a table's boundary.

Each is ``φ(q) ≥ 0`` for a point of the configuration (one to three of its coordinates) or for
all of it (a plane), with a restitution for its impacts. Parameters are arrays whose leading
dimensions broadcast with the batch of systems, as in :func:`carom.impact`.
"""

from __future__ import annotations

import numbers

import numpy as np

from .._inputs import _as_array


def _coords(x, name: str) -> tuple[int, ...]:
    if isinstance(x, (bool, np.bool_)):
        raise TypeError(f"{name} must be a coordinate index or a list of 1 to 3 of them")
    if isinstance(x, (numbers.Integral, np.integer)):
        x = [x]
    try:
        idx = tuple(x)
    except TypeError:
        raise TypeError(
            f"{name} must be a coordinate index or a list of 1 to 3 of them, got {type(x).__name__}"
        ) from None
    if not all(
        isinstance(i, (numbers.Integral, np.integer)) and not isinstance(i, (bool, np.bool_))
        for i in idx
    ):
        raise TypeError(f"{name} must hold integer coordinate indices, got {idx!r}")
    if not 1 <= len(idx) <= 3:
        raise ValueError(f"{name} must name 1 to 3 coordinates, got {len(idx)}")
    if len(set(idx)) != len(idx):
        raise ValueError(f"{name} names a coordinate twice: {idx}")
    if any(i < 0 for i in idx):
        raise ValueError(f"{name} holds a negative coordinate index: {idx}")
    return tuple(int(i) for i in idx)


def _real(x, name: str, *, positive: bool = False, unit: bool = False) -> np.ndarray:
    # A copy of its own, read-only: a constraint's table is built once from its parameters.
    a = _as_array(x, name).astype(np.float64)
    a.flags.writeable = False
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    if positive and not np.all(a > 0):
        raise ValueError(f"{name} must be positive, got {a.min()}")
    if unit and not np.all((a >= 0) & (a <= 1)):
        raise ValueError(f"{name} must be in [0, 1]")
    return a


def _vector(x, name: str, d: int) -> np.ndarray:
    a = _real(x, name)
    if a.ndim == 0:
        return np.broadcast_to(a, (d,))
    if a.shape[-1] != d:
        raise ValueError(f"{name} must have shape (..., {d}), got {a.shape}")
    return a


class Constraint:
    """Base of the constraints: the kind the core knows it by, and its restitution."""

    kind: str = ""
    restitution: np.ndarray

    def _point(self) -> tuple[int, ...]:
        return ()

    def _second(self) -> tuple[int, ...]:
        return ()

    def __setattr__(self, name, value):
        # A parameter set anew: the table is built again from the parameters as they are; an
        # array the caller may still write to is kept as a read-only copy of its own.
        if isinstance(value, np.ndarray) and value.flags.writeable:
            value = value.copy()
            value.flags.writeable = False
        self.__dict__.pop("_built", None)
        object.__setattr__(self, name, value)

    def _build(self) -> np.ndarray:  # (..., p)
        raise NotImplementedError

    def _fits(self, m: int) -> None:
        """Raise ValueError if the parameters do not fit q of ``m`` coordinates."""

    def _params(self, m: int) -> np.ndarray:  # (..., p), built once
        self._fits(m)
        built = self.__dict__.get("_built")
        if built is None:
            built = self.__dict__["_built"] = self._build()
        return built

    def _check(self, m: int, index: int) -> None:
        for name, idx in (("point", self._point()), ("second", self._second())):
            bad = [i for i in idx if i >= m]
            if bad:
                raise ValueError(
                    f"constraints[{index}] ({type(self).__name__}): {name} coordinate {bad[0]} "
                    f"out of range for q of {m} coordinates"
                )


class Plane(Constraint):
    """``normal · q ≥ offset``: a wall, a floor, a side of a polygon — or, with a normal across
    two coordinates, the order of two points on a line (``x₂ − x₁ ≥ gap``).

    ``normal``: (..., m); ``offset``: (...); ``restitution``: (...) in [0, 1].
    """

    kind = "plane"

    def __init__(self, normal, offset=0.0, *, restitution=1.0):
        self.normal = _real(normal, "Plane normal")
        if self.normal.ndim == 0:
            raise ValueError("Plane normal must have shape (..., m)")
        if np.any(np.all(self.normal == 0, axis=-1)):
            raise ValueError("Plane normal must not be zero")
        self.offset = _real(offset, "Plane offset")
        self.restitution = _real(restitution, "Plane restitution", unit=True)

    def _fits(self, m: int) -> None:
        if self.normal.shape[-1] != m:
            raise ValueError(
                f"Plane normal has {self.normal.shape[-1]} entries, q has {m} coordinates"
            )

    def _build(self) -> np.ndarray:
        n, off = np.broadcast_arrays(self.normal, self.offset[..., None])
        return np.concatenate([n, off[..., :1]], axis=-1)

    def __repr__(self) -> str:
        return f"Plane(normal={self.normal.tolist()}, offset={self.offset.tolist()})"


class Distance(Constraint):
    """``|q[first] − q[second]| ≥ radius`` (two points kept apart: balls of radii summing to
    ``radius``), or ``|q[first] − center| ≥ radius`` without ``second`` (a point kept off a
    fixed disk or ball: Sinai's scatterer). ``first``, ``second``: indices of 1 to 3
    coordinates; ``center``: (..., d), the origin if not given; ``radius``: (...) > 0.
    """

    kind = "distance"

    def __init__(self, first, second=None, *, radius, center=None, restitution=1.0):
        self.first = _coords(first, "Distance first")
        self.second = None if second is None else _coords(second, "Distance second")
        d = len(self.first)
        if self.second is not None:
            if len(self.second) != d:
                raise ValueError(
                    f"Distance first and second must name as many coordinates, got {d} and "
                    f"{len(self.second)}"
                )
            if set(self.first) & set(self.second):
                raise ValueError("Distance first and second share a coordinate")
            if center is not None:
                raise ValueError("Distance takes a second point or a center, not both")
        self.radius = _real(radius, "Distance radius", positive=True)
        self.center = _vector(0.0 if center is None else center, "Distance center", d)
        self.restitution = _real(restitution, "Distance restitution", unit=True)

    def _point(self):
        return self.first

    def _second(self):
        return self.second or ()

    def _build(self) -> np.ndarray:
        c, r = np.broadcast_arrays(self.center, self.radius[..., None])
        return np.concatenate([c, r[..., :1]], axis=-1)

    def __repr__(self) -> str:
        other = f"second={list(self.second)}" if self.second else f"center={self.center.tolist()}"
        return f"Distance(first={list(self.first)}, {other}, radius={self.radius.tolist()})"


class Inside(Constraint):
    """``Σ ((q[point]_d − center_d) / semi_axes_d)² ≤ 1``: a point kept inside an ellipse
    (circle, ellipsoid, ball). ``point``: 1 to 3 coordinate indices; ``center``,
    ``semi_axes``: (..., d) or scalars, the semi-axes positive.
    """

    kind = "inside"

    def __init__(self, point, *, center, semi_axes, restitution=1.0):
        self.point = _coords(point, "Inside point")
        d = len(self.point)
        self.center = _vector(center, "Inside center", d)
        self.semi_axes = _vector(semi_axes, "Inside semi_axes", d)
        if not np.all(self.semi_axes > 0):
            raise ValueError("Inside semi_axes must be positive")
        self.restitution = _real(restitution, "Inside restitution", unit=True)

    def _point(self):
        return self.point

    def _build(self) -> np.ndarray:
        c, a = np.broadcast_arrays(self.center, self.semi_axes)
        return np.concatenate([c, a], axis=-1)

    def __repr__(self) -> str:
        return (
            f"Inside(point={list(self.point)}, center={self.center.tolist()}, "
            f"semi_axes={self.semi_axes.tolist()})"
        )


class Capsule(Constraint):
    """``q[point]`` kept within ``radius`` of the segment from ``start`` to ``end``: the
    Bunimovich stadium in the plane (two half-disks joined by straight sides), a capsule in
    space. ``start``, ``end``: (..., d); ``radius``: (...) > 0. Its boundary is three smooth
    pieces (the sides and the two caps), one constraint to the run.
    """

    kind = "capsule"

    def __init__(self, point, start, end, *, radius, restitution=1.0):
        self.point = _coords(point, "Capsule point")
        d = len(self.point)
        self.start = _vector(start, "Capsule start", d)
        self.end = _vector(end, "Capsule end", d)
        self.radius = _real(radius, "Capsule radius", positive=True)
        self.restitution = _real(restitution, "Capsule restitution", unit=True)

    def _point(self):
        return self.point

    def _build(self) -> np.ndarray:
        a, b, r = np.broadcast_arrays(self.start, self.end, self.radius[..., None])
        return np.concatenate([a, b, r[..., :1]], axis=-1)

    def __repr__(self) -> str:
        return (
            f"Capsule(point={list(self.point)}, start={self.start.tolist()}, "
            f"end={self.end.tolist()}, radius={self.radius.tolist()})"
        )
