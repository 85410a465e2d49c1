"""High-precision truth for one impact, in mpmath (default 60 significant digits).

The inputs are taken as exact binary numbers (every float64 is a rational), so the result
is the exact answer to the problem carom was given, correct to ``dps`` digits: the yardstick
for every accuracy claim carom makes.
"""

from __future__ import annotations

from dataclasses import dataclass

try:
    import mpmath
except ImportError as exc:  # an optional dependency
    raise ImportError(
        "carom.truth needs mpmath (60-digit arithmetic): pip install 'carom[truth]'",
        name=exc.name,
    ) from exc
import numpy as np


@dataclass(frozen=True)
class Truth:
    """The exact impact, rounded to float64 at the end (``mu`` etc. as float64 arrays)."""

    v: np.ndarray
    dv: np.ndarray
    mu: float
    lam: np.ndarray
    #: the kinetic-energy norm sqrt(Δvᵀ M Δv) of the true jump, for relative errors
    dv_energy_norm: float


def _mp_matrix(a) -> mpmath.matrix:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 1:
        return mpmath.matrix([mpmath.mpf(float(x)) for x in a])
    return mpmath.matrix([[mpmath.mpf(float(x)) for x in row] for row in a])


def exact(v, normal, *, mass=None, mass_matrix=None, bilateral=None, restitution=1.0, dps=60):
    """The exact impact of one problem (no batch dimensions), by eqs. (2.2)–(2.4).

    Solves the saddle-point system ``[M Gᵀ n; G 0 0; nᵀ 0 0][Δv; λ; μ] = [0; 0; −(1+e)n·v]``
    in ``dps``-digit arithmetic. Assumes an approaching, valid impact.
    """
    with mpmath.workdps(dps):
        v_ = _mp_matrix(v)
        n_ = _mp_matrix(normal)
        m = len(v_)
        if mass is not None:
            md = np.asarray(mass, dtype=np.float64)
            mm = mpmath.diag([mpmath.mpf(float(x)) for x in md])
        else:
            mm = _mp_matrix(mass_matrix)
        g = None
        k = 0
        if bilateral is not None and np.asarray(bilateral).size:
            g = _mp_matrix(np.atleast_2d(bilateral))
            k = g.rows
        e = mpmath.mpf(float(restitution))
        size = m + k + 1
        kk = mpmath.zeros(size, size)
        for i in range(m):
            for j in range(m):
                kk[i, j] = mm[i, j]
        for r in range(k):
            for i in range(m):
                kk[m + r, i] = g[r, i]
                kk[i, m + r] = g[r, i]
        for i in range(m):
            kk[m + k, i] = n_[i]
            kk[i, m + k] = n_[i]
        nv = mpmath.fsum(n_[i] * v_[i] for i in range(m))
        rhs = mpmath.zeros(size, 1)
        rhs[m + k] = -(1 + e) * nv
        sol = mpmath.lu_solve(kk, rhs)
        dv = [sol[i] for i in range(m)]
        lam = [sol[m + r] for r in range(k)]
        mu = sol[m + k]
        en = mpmath.sqrt(mpmath.fsum(dv[i] * mm[i, j] * dv[j] for i in range(m) for j in range(m)))
        return Truth(
            v=np.array([float(v_[i] + dv[i]) for i in range(m)]),
            dv=np.array([float(x) for x in dv]),
            mu=float(mu),
            lam=np.array([float(x) for x in lam]),
            dv_energy_norm=float(en),
        )


def energy_norm_error(dv, truth: Truth, *, mass=None, mass_matrix=None) -> float:
    """Relative error of a computed jump in the kinetic-energy norm:
    ``sqrt((Δv−Δv*)ᵀ M (Δv−Δv*)) / sqrt(Δv*ᵀ M Δv*)``, evaluated in 60 digits."""
    with mpmath.workdps(60):
        d = [mpmath.mpf(float(a)) - mpmath.mpf(float(b)) for a, b in zip(dv, truth.dv, strict=True)]
        m = len(d)
        if mass is not None:
            md = np.asarray(mass, dtype=np.float64)
            s = mpmath.fsum(mpmath.mpf(float(md[i])) * d[i] ** 2 for i in range(m))
        else:
            mm = np.asarray(mass_matrix, dtype=np.float64)
            s = mpmath.fsum(
                mpmath.mpf(float(mm[i, j])) * d[i] * d[j] for i in range(m) for j in range(m)
            )
        if truth.dv_energy_norm == 0:
            return float(mpmath.sqrt(s))
        return float(mpmath.sqrt(s) / mpmath.mpf(truth.dv_energy_norm))
