"""Built-in samplers: laws of the operands, and :class:`Impacts`, which draws a chunk of
impacts from them for :func:`carom.impact`.

Each law draws ``size`` independent values of its shape from a ``numpy.random.Generator``;
:class:`Impacts` draws its operands in a fixed order (``normal``, ``mass``, ``mass_matrix``,
``restitution``, then ``v``), so a seed and a chunk give the same impacts every time.
"""

from __future__ import annotations

import numpy as np


class Law:
    """A distribution of one operand: ``law.draw(rng, size)`` gives ``(size,) + law.shape``.

    A subclass of its own works in :class:`Impacts` too (drawn with NumPy); the built-in laws
    are also drawn in the core (``_spec``), which is what makes the fused path possible.
    """

    shape: tuple[int, ...] = ()

    def draw(self, rng: np.random.Generator, size: int) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def _spec(self, shape: tuple[int, ...]):
        """``(kind, parameters, integers)`` for the core, the parameters broadcast to
        ``shape``; None for a law the core does not draw."""
        return None


def _widened(law: Law, shape: tuple[int, ...]) -> Law | None:
    """A copy of an elementwise built-in law with its parameters broadcast to ``shape`` (each
    entry drawn independently), or None when the law cannot take that shape."""
    import copy

    try:
        if np.broadcast_shapes(law.shape, shape) != shape:
            return None
    except ValueError:
        return None
    names = {Normal: ("mean", "scale"), Uniform: ("low", "high"), LogUniform: ("low", "high")}
    if type(law) not in names or (isinstance(law, Normal) and law._chol is not None):
        return None
    out = copy.copy(law)
    for name in names[type(law)] + (("_a", "_b") if isinstance(law, LogUniform) else ()):
        setattr(out, name, np.broadcast_to(getattr(law, name), shape).copy())
    out.shape = shape
    return out


def _flat(a, shape) -> list:
    return np.broadcast_to(np.asarray(a, dtype=float), shape).ravel().tolist()


def _finite(name: str, a) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {a!r}")
    return arr


class Normal(Law):
    """Independent normals ``N(mean, scale²)`` elementwise (``mean`` and ``scale`` broadcast
    to the operand's shape), or with ``cov=`` the multivariate normal ``N(mean, cov)``
    (``mean`` of shape ``(d,)``, ``cov`` symmetric positive semi-definite ``(d, d)``, drawn
    as ``mean + L z`` with ``cov = L Lᵀ``, ``z`` standard normal)."""

    def __init__(self, mean=0.0, scale=1.0, *, cov=None):
        self.mean = _finite("Normal: mean", mean)
        if cov is None:
            self.scale = _finite("Normal: scale", scale)
            if np.any(self.scale < 0):
                raise ValueError(f"Normal: scale must be >= 0, got {scale!r}")
            self.shape = np.broadcast_shapes(self.mean.shape, self.scale.shape)
            self._chol = None
        else:
            c = _finite("Normal: cov", cov)
            d = self.mean.shape
            if len(d) != 1 or c.shape != (d[0], d[0]):
                raise ValueError(
                    f"Normal: cov must be (d, d) for a mean of shape (d,), got mean "
                    f"{self.mean.shape} and cov {c.shape}"
                )
            if not np.allclose(c, c.T, rtol=1e-12, atol=0.0):
                raise ValueError("Normal: cov must be symmetric")
            w, u = np.linalg.eigh(c)
            if w.min() < -1e-12 * max(w.max(), 0.0):
                raise ValueError(
                    f"Normal: cov must be positive semi-definite (eigenvalue {w.min()})"
                )
            # L = U sqrt(Λ): a square root that exists for a singular cov too.
            self._chol = u * np.sqrt(np.clip(w, 0.0, None))
            self.shape = d

    def draw(self, rng, size):
        z = rng.standard_normal((size,) + self.shape)
        if self._chol is None:
            return self.mean + self.scale * z
        return self.mean + z @ self._chol.T

    def _spec(self, shape):
        if self._chol is None:
            return ("normal", [_flat(self.mean, shape), _flat(self.scale, shape)], [])
        if shape != self.shape:
            return None
        return ("normal_cov", [self.mean.tolist(), self._chol.ravel().tolist()], [])

    def __repr__(self):
        if self._chol is None:
            return f"Normal(mean={self.mean.tolist()}, scale={self.scale.tolist()})"
        return f"Normal(mean={self.mean.tolist()}, cov=...)"


class Uniform(Law):
    """Independent uniforms on ``[low, high)`` elementwise (broadcast to a shape)."""

    def __init__(self, low=0.0, high=1.0):
        self.low = _finite("Uniform: low", low)
        self.high = _finite("Uniform: high", high)
        if np.any(self.high < self.low):
            raise ValueError(f"Uniform: needs low <= high, got low={low!r}, high={high!r}")
        self.shape = np.broadcast_shapes(self.low.shape, self.high.shape)

    def draw(self, rng, size):
        return self.low + (self.high - self.low) * rng.random((size,) + self.shape)

    def _spec(self, shape):
        return ("uniform", [_flat(self.low, shape), _flat(self.high, shape)], [])

    def __repr__(self):
        return f"Uniform({self.low.tolist()}, {self.high.tolist()})"


class LogUniform(Law):
    """``exp(U)`` with ``U`` uniform on ``[log low, log high)``: a density ``∝ 1/x`` on
    ``[low, high)``, ``0 < low <= high`` (masses spread evenly over decades)."""

    def __init__(self, low, high):
        self.low = _finite("LogUniform: low", low)
        self.high = _finite("LogUniform: high", high)
        if np.any(self.low <= 0) or np.any(self.high < self.low):
            raise ValueError(f"LogUniform: needs 0 < low <= high, got low={low!r}, high={high!r}")
        self.shape = np.broadcast_shapes(self.low.shape, self.high.shape)
        self._a, self._b = np.log(self.low), np.log(self.high)

    def draw(self, rng, size):
        return np.exp(self._a + (self._b - self._a) * rng.random((size,) + self.shape))

    def _spec(self, shape):
        return ("log_uniform", [_flat(self._a, shape), _flat(self._b, shape)], [])

    def __repr__(self):
        return f"LogUniform({self.low.tolist()}, {self.high.tolist()})"


class Direction(Law):
    """Uniform on the unit sphere of ``R^m`` (a standard normal vector, normalised), or with
    ``pair=(i0, i1)`` (two lists of coordinates) the vector that is ``-d`` on ``i0``, ``d`` on
    ``i1`` and 0 elsewhere, ``d`` uniform on the unit sphere of ``R^len(i0)``: the normal
    ``(-d̂, d̂)`` of two particles' contact."""

    def __init__(self, m: int, *, pair: tuple | None = None):
        m = int(m)
        if m < 1:
            raise ValueError(f"Direction: m must be >= 1, got {m}")
        self.m = m
        self.shape = (m,)
        self.pair = None
        if pair is not None:
            a, b = (np.asarray(p, dtype=np.intp) for p in pair)
            if a.shape != b.shape or a.ndim != 1 or len(a) == 0:
                raise ValueError("Direction: pair must be two index lists of one length")
            if np.any((a < 0) | (a >= m) | (b < 0) | (b >= m)) or len(set(a) | set(b)) < 2 * len(a):
                raise ValueError(f"Direction: pair indices must be distinct and in [0, {m})")
            self.pair = (a, b)

    def draw(self, rng, size):
        d = self.m if self.pair is None else len(self.pair[0])
        while True:
            z = rng.standard_normal((size, d))
            r = np.linalg.norm(z, axis=1, keepdims=True)
            if np.all(r > 0):  # a zero draw has probability 0; redraw rather than divide
                break
        u = z / r
        if self.pair is None:
            return u
        out = np.zeros((size, self.m))
        out[:, self.pair[0]] = -u
        out[:, self.pair[1]] = u
        return out

    def _spec(self, shape):
        if shape != self.shape:
            return None
        if self.pair is None:
            return ("direction", [], [[self.m]])
        if len(self.pair[0]) > 16:
            return None
        return ("pair", [], [[self.m], self.pair[0].tolist(), self.pair[1].tolist()])

    def __repr__(self):
        return f"Direction({self.m}" + (", pair=...)" if self.pair is not None else ")")


_ORDER = ("normal", "mass", "mass_matrix", "restitution", "v")


class Impacts:
    """A sampler of impacts for :func:`carom.impact`: pass it as ``sample`` to
    :func:`carom.montecarlo.run`.

    Each keyword is a fixed array (shared by every impact of the run: ``v``, ``normal`` and
    ``mass`` of shape ``(m,)``, ``mass_matrix`` ``(m, m)``, ``restitution`` a number) or a law
    (:class:`Normal`, :class:`Uniform`, :class:`LogUniform`, :class:`Direction`, or a
    :class:`Law` of your own), drawn afresh for each impact; ``v`` sets ``m``, and an
    elementwise law of a smaller shape (``mass=LogUniform(0.1, 10)``) draws every entry
    independently from it. ``bilateral`` rows are fixed
    (``(k, m)``); the velocities drawn are then projected onto ``G v = 0`` in the kinetic
    metric, ``v ← v − M⁻¹Gᵀ(GM⁻¹Gᵀ)⁻¹G v``, so every impact is admissible.

    In a run, the built-in laws are drawn in the core: impact ``i`` of the run from its own
    words of one SplitMix64 stream (words ``i·s .. i·s + s − 1``, ``s`` the words an impact
    takes, from a start and a mask made from the seed), its operands in the order normal,
    mass, restitution, v — so the same seed gives the same impacts whatever the chunks,
    threads or workers, and no two impacts of a run share a word. Uniforms are the words' top
    52 bits (``k · 2⁻⁵²``); normals are Box–Muller pairs (``√(−2 ln u₁)`` times the cosine and
    sine of ``2πu₂``, ``u₁ = (k + ½) · 2⁻⁵²``: exact in law up to that grid, so they stop at
    8.57 standard deviations); a direction is a sign on the line, the angle ``2πu`` on the
    circle, Archimedes' ``z = 2u₁ − 1`` with the angle ``2πu₂`` about it on the sphere of
    ``R³``, and a normal vector normalised above; log-uniforms are
    ``exp`` of a uniform. The elementary functions are fdlibm's, within an ulp, and give the
    same bits at every SIMD level. Then the chunk is drawn,
    struck and reduced in one pass in the core (the fused path) when nothing asks for the
    samples themselves (``observe``, ``keep``, ``quantiles``, another ``evaluate``), with the
    bits the general path gives the same impacts.
    """

    def __init__(
        self,
        *,
        v,
        normal,
        mass=None,
        mass_matrix=None,
        bilateral=None,
        restitution=1.0,
    ):
        if (mass is None) == (mass_matrix is None):
            raise ValueError("Impacts: give exactly one of mass and mass_matrix")
        if isinstance(mass_matrix, Law):
            raise TypeError("Impacts: mass_matrix must be a fixed (m, m) array")
        self.operands = {
            "normal": normal,
            "mass": mass,
            "mass_matrix": mass_matrix,
            "restitution": restitution,
            "v": v,
        }
        for k, a in self.operands.items():
            if a is not None and not isinstance(a, Law):
                self.operands[k] = _finite(f"Impacts: {k}", a)
        sv = self._shape("v")
        if len(sv) != 1 or sv[0] < 1:
            raise ValueError(f"Impacts: v must have the shape (m,) per impact, got {sv}")
        m = self.m = sv[0]
        want = {"normal": (m,), "mass": (m,), "mass_matrix": (m, m), "restitution": ()}
        for k, shape in want.items():
            a = self.operands[k]
            if a is None:
                continue
            got = self._shape(k)
            if got == shape or (isinstance(a, Law) and k == "restitution" and got == (1,)):
                continue
            wide = _widened(a, shape) if isinstance(a, Law) else None
            if wide is None:
                raise ValueError(
                    f"Impacts: {k} must have the shape {shape} per impact (m = {m}), got {got}"
                )
            self.operands[k] = wide
        self.bilateral = None if bilateral is None else _finite("Impacts: bilateral", bilateral)
        if self.bilateral is not None and (
            self.bilateral.ndim != 2 or self.bilateral.shape[1] != m or self.bilateral.shape[0] >= m
        ):
            raise ValueError(
                f"Impacts: bilateral must be fixed rows of shape (k, {m}), k < {m}, got "
                f"{self.bilateral.shape}"
            )
        self.k = 0 if self.bilateral is None else self.bilateral.shape[0]
        self._core_spec = self._make_spec()

    def _shape(self, key):
        a = self.operands[key]
        return a.shape if isinstance(a, Law) else np.shape(a)

    # -------------------------------------------------------------------------------------
    # drawn in the core

    def _make_spec(self):
        """The sampler as the core reads it, or None when a law is one only NumPy draws."""
        m, k = self.m, self.k
        laws = {}
        for key, shape in (("normal", (m,)), ("restitution", ()), ("v", (m,))):
            laws[key] = self._law_spec(key, shape)
        dense = self.operands["mass"] is None
        laws["mass"] = self._law_spec("mass_matrix" if dense else "mass", (m, m) if dense else (m,))
        if any(x is None for x in laws.values()):
            return None
        projection, p = "none", None
        if self.bilateral is not None:
            if dense or not isinstance(self.operands["mass"], Law):
                mm = self.operands["mass_matrix"] if dense else np.diag(self.operands["mass"])
                p = _projector(mm, self.bilateral).ravel().tolist()
                projection = "fixed"
            else:
                projection = "per_sample"
        g = None if self.bilateral is None else self.bilateral.ravel().tolist()
        return (
            m, k, laws["normal"], laws["mass"], dense, laws["restitution"], laws["v"],
            g, projection, p,
        )  # fmt: skip

    def _law_spec(self, key, shape):
        a = self.operands[key]
        if isinstance(a, Law):
            return a._spec(shape if shape else (1,))
        return ("fixed", [np.asarray(a, dtype=float).ravel().tolist()], [])

    @property
    def fusable(self) -> bool:
        """Whether the core draws every operand (all laws built in)."""
        return self._core_spec is not None

    def key(self, seed) -> tuple[int, int]:
        """The generator key of a run's ``seed``: two words of ``SeedSequence(seed)``."""
        w = np.random.SeedSequence(seed).generate_state(2, np.uint64)
        return int(w[0]), int(w[1])

    def draw(self, key: tuple[int, int], start: int, size: int) -> dict:
        """Impacts ``start .. start + size`` of the run keyed by ``key``: the keyword
        arguments of :func:`carom.impact` (fixed operands as given)."""
        if self._core_spec is None:
            rng = np.random.Generator(np.random.PCG64([key[0], key[1], start]))
            return self._numpy(rng, size)
        from .. import _core

        drawn = _core.draw(self._core_spec, key, start, size)
        out = {}
        for name in _ORDER:
            a = self.operands[name]
            if a is None:
                continue
            out[name] = drawn[name] if name in drawn else a
        if self.bilateral is not None:
            out["bilateral"] = self.bilateral
        return out

    def fused(
        self, key, start: int, size: int, edges: list, threads: int = 0
    ) -> tuple[list, np.ndarray]:
        """Impacts ``start .. start + size`` drawn, struck and reduced in the core (on
        ``threads`` threads; 0: all)."""
        from .. import _core

        return _core.fused(self._core_spec, key, start, size, edges, threads)

    def observables(self) -> dict:
        """The names and per-sample shapes of what the fused path reduces."""
        obs = {"v": (self.m,), "dv": (self.m,), "mu": ()}
        if self.k:
            obs["lam"] = (self.k,)
        obs.update({"energy_error": (), "cond": ()})
        return obs

    # -------------------------------------------------------------------------------------
    # as a plain sampler

    def __call__(self, rng: np.random.Generator, size: int) -> dict:
        """``size`` impacts for ``rng`` (a run draws from its seed instead: :meth:`draw`)."""
        key = tuple(int(x) for x in rng.integers(0, 2**64, size=2, dtype=np.uint64))
        return self.draw(key, 0, size)

    def _numpy(self, rng, size) -> dict:
        out = {}
        for key in _ORDER:
            a = self.operands[key]
            if a is None:
                continue
            out[key] = a.draw(rng, size) if isinstance(a, Law) else a
        if isinstance(self.operands["restitution"], Law):
            out["restitution"] = np.reshape(out["restitution"], (size,))
        if self.bilateral is not None:
            out["bilateral"] = self.bilateral
            out["v"] = _project(out["v"], self.bilateral, out.get("mass"), out.get("mass_matrix"))
        return out

    def __repr__(self):
        parts = ", ".join(
            f"{k}={a!r}" if isinstance(a, Law) else f"{k}=<fixed {np.shape(a)}>"
            for k, a in self.operands.items()
            if a is not None
        )
        return f"Impacts({parts})"


def _projector(mm, g):
    """``I − M⁻¹Gᵀ(GM⁻¹Gᵀ)⁻¹G``."""
    minv_gt = np.linalg.solve(mm, g.T)
    return np.eye(len(mm)) - minv_gt @ np.linalg.solve(g @ minv_gt, g)


def _project(v, g, mass, mass_matrix):
    """``v − M⁻¹Gᵀ(GM⁻¹Gᵀ)⁻¹G v`` for each row of ``v`` (``M`` per row or shared)."""
    v = np.asarray(v, dtype=float)
    m = v.shape[-1]
    if mass is not None:
        minv_gt = np.swapaxes(g, -1, -2) / np.asarray(mass)[..., :, None]  # (.., m, k)
    else:
        mm = np.broadcast_to(mass_matrix, np.broadcast_shapes(np.shape(mass_matrix), (m, m)))
        minv_gt = np.linalg.solve(mm, np.broadcast_to(g.T, mm.shape[:-2] + g.T.shape))
    s = g @ minv_gt  # (.., k, k)
    gv = v @ g.T  # (size, k)
    y = np.linalg.solve(np.broadcast_to(s, gv.shape[:-1] + s.shape[-2:]), gv[..., None])
    return v - (minv_gt @ y)[..., 0]
