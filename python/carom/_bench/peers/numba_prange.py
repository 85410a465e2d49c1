"""numba: hand-written parallel loops over the impacts (``prange``), one kernel per kind of
scene. Imported only when numba is installed; each kernel compiles at its first call."""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

from ... import scenes as _scenes


def threads() -> int:
    """numba's worker threads."""
    return numba.get_num_threads()


@njit(parallel=True, fastmath=False)
def diag0(v, n, mass, e):
    """Diagonal masses, no bilateral rows: ``W n = M⁻¹ n``."""
    nb, m = v.shape
    vp = np.empty_like(v)
    dv = np.empty_like(v)
    mu = np.empty(nb)
    for i in prange(nb):
        nv = 0.0
        nwn = 0.0
        for j in range(m):
            nv += n[i, j] * v[i, j]
            nwn += n[i, j] * n[i, j] / mass[i, j]
        mi = (1.0 + e) * nv / nwn
        mu[i] = mi
        for j in range(m):
            d = -mi * n[i, j] / mass[i, j]
            dv[i, j] = d
            vp[i, j] = v[i, j] + d
    return vp, dv, mu


@njit(parallel=True, fastmath=False)
def diag1(v, n, mass, g, e):
    """Diagonal masses, one bilateral row: its projection off ``M⁻¹ n`` in closed form."""
    nb, m = v.shape
    vp = np.empty_like(v)
    dv = np.empty_like(v)
    mu = np.empty(nb)
    lam = np.empty((nb, 1))
    for i in prange(nb):
        gg = 0.0
        gn = 0.0
        nn = 0.0
        nv = 0.0
        for j in range(m):
            w = 1.0 / mass[i, j]
            gj = g[i, 0, j]
            nj = n[i, j]
            gg += gj * gj * w
            gn += gj * nj * w
            nn += nj * nj * w
            nv += nj * v[i, j]
        y = gn / gg
        mi = (1.0 + e) * nv / (nn - gn * y)
        mu[i] = mi
        lam[i, 0] = -mi * y
        for j in range(m):
            d = -mi * (n[i, j] - g[i, 0, j] * y) / mass[i, j]
            dv[i, j] = d
            vp[i, j] = v[i, j] + d
    return vp, dv, mu, lam


@njit(parallel=True, fastmath=False)
def dense(v, n, mm, g, e):
    """A dense ``M`` and ``G`` per impact: eqs. (2.2)–(2.4) by two solves per impact."""
    nb, m = v.shape
    k = g.shape[1]
    vp = np.empty_like(v)
    dv = np.empty_like(v)
    mu = np.empty(nb)
    lam = np.empty((nb, k))
    for i in prange(nb):
        rhs = np.empty((m, k + 1))
        for j in range(m):
            for r in range(k):
                rhs[j, r] = g[i, r, j]
            rhs[j, k] = n[i, j]
        x = np.linalg.solve(mm[i], rhs)
        aa = np.empty((k, k))
        a = np.empty(k)
        for r in range(k):
            s = 0.0
            for j in range(m):
                s += g[i, r, j] * x[j, k]
            a[r] = s
            for c in range(k):
                s = 0.0
                for j in range(m):
                    s += g[i, r, j] * x[j, c]
                aa[r, c] = s
        y = np.linalg.solve(aa, a)
        nwn = 0.0
        nv = 0.0
        wn = np.empty(m)
        for j in range(m):
            s = x[j, k]
            for r in range(k):
                s -= x[j, r] * y[r]
            wn[j] = s
            nwn += n[i, j] * s
            nv += n[i, j] * v[i, j]
        mi = (1.0 + e) * nv / nwn
        mu[i] = mi
        for r in range(k):
            lam[i, r] = -mi * y[r]
        for j in range(m):
            d = -mi * wn[j]
            dv[i, j] = d
            vp[i, j] = v[i, j] + d
    return vp, dv, mu, lam


@njit(parallel=True, fastmath=False)
def shared(v, n, wn, y, nwn, e):
    """Operands shared by the batch, ``W n``, ``y`` and ``nᵀWn`` solved once: the
    per-impact update."""
    nb, m = v.shape
    k = y.shape[0]
    vp = np.empty_like(v)
    dv = np.empty_like(v)
    mu = np.empty(nb)
    lam = np.empty((nb, k))
    for i in prange(nb):
        nv = 0.0
        for j in range(m):
            nv += n[j] * v[i, j]
        mi = (1.0 + e) * nv / nwn
        mu[i] = mi
        for r in range(k):
            lam[i, r] = -mi * y[r]
        for j in range(m):
            d = -mi * wn[j]
            dv[i, j] = d
            vp[i, j] = v[i, j] + d
    return vp, dv, mu, lam


def runner(scene: _scenes.Scene):
    """A function of no arguments running the kernel that fits ``scene`` (``None`` for
    diagonal masses with more than one bilateral row: no kernel written)."""
    kw = scene.kwargs
    e = float(kw.get("restitution", 1.0))
    n = np.asarray(kw["normal"])
    if "mass" in kw:
        if scene.k == 0:

            def fn():
                vp, dv, mu = diag0(scene.v, n, kw["mass"], e)
                return {"v": vp, "dv": dv, "mu": mu}

        elif scene.k == 1:

            def fn():
                vp, dv, mu, lam = diag1(scene.v, n, kw["mass"], kw["bilateral"], e)
                return {"v": vp, "dv": dv, "mu": mu, "lam": lam}

        else:
            return None
        return fn
    mm = np.asarray(kw["mass_matrix"])
    if mm.ndim == 3:

        def fn():
            vp, dv, mu, lam = dense(scene.v, n, mm, kw["bilateral"], e)
            return {"v": vp, "dv": dv, "mu": mu, "lam": lam}

        return fn
    g = np.asarray(kw["bilateral"])

    def fn():
        # the shared operands solved once in NumPy, then the per-impact loop in numba
        k = g.shape[0]
        x = np.linalg.solve(mm, np.concatenate([g.T, n[:, None]], axis=1))
        y = np.linalg.solve(g @ x[:, :k], g @ x[:, k])
        wn = x[:, k] - x[:, :k] @ y
        vp, dv, mu, lam = shared(scene.v, n, wn, y, float(n @ wn), e)
        return {"v": vp, "dv": dv, "mu": mu, "lam": lam}

    return fn
