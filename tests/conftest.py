"""Shared scene generators, an independent oracle and error measures for the carom tests.

Nothing here calls carom: the oracle :func:`solve_one` solves the saddle-point system of
paper eq. (2.2) with ``numpy.linalg.solve`` impact by impact, so it checks broadcasting and
batching independently of ``carom._inputs``.
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, settings


def pytest_configure(config):
    # hypothesis' failure explanation imports a module that warns about a third-party
    # deprecation; with filterwarnings = error that would hide the actual failure
    config.addinivalue_line(
        "filterwarnings", "ignore:mypy_extensions.TypedDict is deprecated:DeprecationWarning"
    )


settings.register_profile(
    "dev", max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "ci", max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))

METHODS = ("reflect", "schur", "kkt")


@dataclass
class Scene:
    """One batch of impact problems, as keyword arguments for carom.impact."""

    v: np.ndarray
    normal: np.ndarray
    mass: np.ndarray | None = None
    mass_matrix: np.ndarray | None = None
    bilateral: np.ndarray | None = None
    restitution: np.ndarray | float = 1.0
    extra: dict = field(default_factory=dict)

    def kwargs(self) -> dict:
        kw = {"restitution": self.restitution}
        if self.mass is not None:
            kw["mass"] = self.mass
        else:
            kw["mass_matrix"] = self.mass_matrix
        if self.bilateral is not None:
            kw["bilateral"] = self.bilateral
        return kw

    def mass_kw(self) -> dict:
        return {"mass": self.mass} if self.mass is not None else {"mass_matrix": self.mass_matrix}

    def astype(self, dtype) -> Scene:
        def c(a):
            return None if a is None else np.asarray(a).astype(dtype)

        return Scene(
            v=c(self.v),
            normal=c(self.normal),
            mass=c(self.mass),
            mass_matrix=c(self.mass_matrix),
            bilateral=c(self.bilateral),
            restitution=self.restitution,
        )

    @property
    def m(self) -> int:
        return self.v.shape[-1]

    @property
    def k(self) -> int:
        return 0 if self.bilateral is None else self.bilateral.shape[-2]


def spd(rng, m, size=()):
    """Well-conditioned SPD matrices A Aᵀ + m I."""
    a = rng.standard_normal(tuple(size) + (m, m))
    return a @ np.swapaxes(a, -1, -2) + m * np.eye(m)


def null_project(v, g):
    """Map v (..., m) into the null space of g (..., k, m): the coefficients of v on the
    first m − k columns are taken as coordinates in an orthonormal null-space basis (so
    that G v is at rounding level relative to |v| even when m − k is small)."""
    if g is None or g.shape[-2] == 0:
        return v
    k = g.shape[-2]
    q, _ = np.linalg.qr(np.swapaxes(g, -1, -2), mode="complete")  # (..., m, m)
    z = q[..., :, k:]  # null-space basis
    return (z @ v[..., : v.shape[-1] - k, None])[..., 0]


def approaching(n, v, rng=None):
    """Shift n by a multiple of v so that n·v <= -½|n₀||v| (a clearly approaching impact)."""
    nv = np.sum(n * v, -1, keepdims=True)
    vv = np.sum(v * v, -1, keepdims=True)
    nn = np.linalg.norm(n, axis=-1, keepdims=True)
    vn = np.sqrt(vv)
    return n - (np.abs(nv) / vv + 0.5 * nn / vn) * v


def random_scene(
    rng,
    batch=(),
    m=5,
    k=2,
    dense=True,
    restitution=None,
    mass_range=(0.5, 2.0),
):
    """A well-conditioned batch: SPD M = AAᵀ + mI (or diagonal masses), random G, v in the
    null space of G, normal shifted so that the impact clearly approaches."""
    batch = tuple(batch)
    if dense:
        mm = spd(rng, m, batch)
        mass = None
    else:
        mass = rng.uniform(*mass_range, batch + (m,))
        mm = None
    g = rng.standard_normal(batch + (k, m)) if k else None
    v = null_project(rng.standard_normal(batch + (m,)), g)
    n = approaching(rng.standard_normal(batch + (m,)), v)
    if restitution is None:
        e = rng.uniform(0, 1, batch) if batch else float(rng.uniform(0, 1))
    else:
        e = restitution
    return Scene(v=v, normal=n, mass=mass, mass_matrix=mm, bilateral=g, restitution=e)


def exact_admissible_scene(rng, batch=(), m=5, k=2, dense=True, restitution=None):
    """Like :func:`random_scene`, but ``G v = 0`` holds exactly in float32 and float64:
    v is a small integer vector and every row of G is ``(v·v) w − (w·v) v`` for a small
    integer w (all integers below 2**24, so every product and sum is exact). Rows are
    resampled until [G; v] is well conditioned."""
    batch = tuple(batch)
    count = int(np.prod(batch, dtype=int))
    vs = np.empty((count, m))
    gs = np.empty((count, k, m))
    for i in range(count):
        while True:
            v = rng.integers(-8, 9, m).astype(np.float64)
            if not v.any():
                continue
            w = rng.integers(-4, 5, (k, m)).astype(np.float64)
            g = (v @ v) * w - (w @ v)[:, None] * v
            a = np.vstack([g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1), v])
            if k == 0 or np.linalg.cond(a) < 30:
                break
        vs[i], gs[i] = v, g
    vs = vs.reshape(batch + (m,))
    gs = gs.reshape(batch + (k, m))
    s = random_scene(rng, batch, m=m, k=0, dense=dense, restitution=restitution)
    s.v = vs
    s.normal = approaching(rng.standard_normal(batch + (m,)), vs)
    s.bilateral = gs if k else None
    return s


def full_mass(mass=None, mass_matrix=None) -> np.ndarray:
    """Dense mass matrices (..., m, m) from either form."""
    if mass_matrix is not None:
        return np.asarray(mass_matrix, dtype=np.float64)
    mass = np.asarray(mass, dtype=np.float64)
    return mass[..., :, None] * np.eye(mass.shape[-1])


@dataclass
class OneResult:
    v: np.ndarray
    dv: np.ndarray
    mu: float
    lam: np.ndarray
    separating: bool


def solve_one(v, n, mm, g, e) -> OneResult:
    """The textbook impact for one problem, in float64 via the KKT system (eq. 2.2):
    [M Gᵀ n; G 0 0; nᵀ 0 0][Δv; λ; μ] = [0; 0; −(1+e) n·v]."""
    v = np.asarray(v, np.float64)
    n = np.asarray(n, np.float64)
    mm = np.asarray(mm, np.float64)
    m = v.shape[0]
    g = np.zeros((0, m)) if g is None else np.asarray(g, np.float64).reshape(-1, m)
    k = g.shape[0]
    nv = float(n @ v)
    if not nv < 0:
        return OneResult(v.copy(), np.zeros(m), 0.0, np.zeros(k), True)
    kk = np.zeros((m + k + 1, m + k + 1))
    kk[:m, :m] = mm
    kk[m : m + k, :m] = g
    kk[:m, m : m + k] = g.T
    kk[m + k, :m] = n
    kk[:m, m + k] = n
    rhs = np.zeros(m + k + 1)
    rhs[-1] = -(1 + float(e)) * nv
    sol = np.linalg.solve(kk, rhs)
    return OneResult(v + sol[:m], sol[:m], float(sol[-1]), sol[m : m + k], False)


def rel_err(a, b, axis=-1):
    """Normwise relative error of a against b along ``axis`` (max over the batch)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    if a.size == 0:
        return 0.0
    if a.ndim == 0 or axis is None:
        return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300)))
    num = np.linalg.norm(a - b, axis=axis)
    den = np.linalg.norm(b, axis=axis)
    return float(np.max(num / np.maximum(den, 1e-300)))


def exact_kinetic(v, mm) -> Fraction:
    """vᵀ M v (twice the kinetic energy) in exact rational arithmetic from the floats."""
    v = [Fraction(float(x)) for x in np.asarray(v, np.float64).ravel()]
    mm = np.asarray(mm, np.float64)
    m = len(v)
    return sum(
        (Fraction(float(mm[i, j])) * v[i] * v[j] for i in range(m) for j in range(m)),
        Fraction(0),
    )


def exact_dot(a, b) -> Fraction:
    return sum(
        (
            Fraction(float(x)) * Fraction(float(y))
            for x, y in zip(np.ravel(a), np.ravel(b), strict=True)
        ),
        Fraction(0),
    )


def assert_bits_equal(a, b, what=""):
    """Same shape, dtype and bits (NaN-aware)."""
    a = np.asarray(a)
    b = np.asarray(b)
    assert a.shape == b.shape, f"{what}: shape {a.shape} != {b.shape}"
    assert a.dtype == b.dtype, f"{what}: dtype {a.dtype} != {b.dtype}"
    if a.dtype.kind == "f":
        ia = a.view(np.dtype(f"u{a.dtype.itemsize}"))
        ib = b.view(np.dtype(f"u{b.dtype.itemsize}"))
        # treat +0 and -0 as different bits, any NaN as equal to any NaN
        both_nan = np.isnan(a) & np.isnan(b)
        bad = (ia != ib) & ~both_nan
    else:
        bad = a != b
    assert not np.any(bad), f"{what}: {int(np.sum(bad))} entries differ, first at " + str(
        np.argwhere(bad)[0]
    )


def assert_same_as_single(batch_value, single_value, what=""):
    """A batch element against the result of the same impact solved alone: same bits. For a
    single impact the per-impact scalars may come back as Python/NumPy scalars (or a Status);
    they are compared after an exact conversion to the batch's dtype."""
    a = np.asarray(batch_value)
    b = np.asarray(single_value)
    if b.ndim == 0 and b.dtype != a.dtype:
        c = b.astype(a.dtype)
        if b.dtype.kind == "f" and not (np.isnan(b) and np.isnan(c)):
            assert c.astype(b.dtype) == b, f"{what}: {b!r} not exactly a {a.dtype}"
        b = c
    assert_bits_equal(a, b, what)


RESULT_FIELDS = ("v", "dv", "mu", "lam", "status", "energy_error", "cond")


def assert_results_identical(r1, r2, what=""):
    for f in RESULT_FIELDS:
        assert_bits_equal(getattr(r1, f), getattr(r2, f), f"{what} {f}")


def take(result, index):
    """The sub-result at a batch index (tuple or slice) of an Impact."""

    class _R:
        pass

    out = _R()
    for f in RESULT_FIELDS:
        setattr(out, f, np.asarray(getattr(result, f)[index]))
    return out


@pytest.fixture
def rng(request):
    """A generator seeded from the test's name, so every test is reproducible on its own."""
    seed = zlib.crc32(request.node.nodeid.encode())
    return np.random.default_rng(seed)
