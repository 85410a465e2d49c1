"""Hand-vectorised NumPy: the same formula, written the way a NumPy user would."""

from __future__ import annotations

import numpy as np

from ... import scenes as _scenes


def solve(scene: _scenes.Scene) -> dict:
    """``v⁺, Δv, μ, λ`` by eqs. (2.2)–(2.4) in plain vectorised NumPy, specialised to the
    scene: diagonal masses without a factorisation, shared operands solved once."""
    v = scene.v
    kw = scene.kwargs
    e = kw.get("restitution", 1.0)
    n = np.asarray(kw["normal"])
    if "mass" in kw:
        mass = np.asarray(kw["mass"])
        minv_n = n / mass
        if scene.k == 0:
            nwn = np.einsum("ni,ni->n", n, minv_n)
            y = None
            wn = minv_n
        else:
            g = np.asarray(kw["bilateral"])
            minv_g = g / mass[:, None, :]
            a = np.einsum("nki,ni->nk", g, minv_n)
            if scene.k == 1:
                y = a / np.einsum("nki,nki->nk", g, minv_g)
            else:
                aa = g @ np.swapaxes(minv_g, 1, 2)
                y = np.linalg.solve(aa, a[..., None])[..., 0]
            wn = minv_n - np.einsum("nki,nk->ni", minv_g, y)
            nwn = np.einsum("ni,ni->n", n, wn)
        nv = np.einsum("ni,ni->n", n, v)
        mu = (1 + e) * nv / nwn
        dv = -mu[:, None] * wn
        lam = None if y is None else -mu[:, None] * y
        return {"v": v + dv, "dv": dv, "mu": mu, "lam": lam}
    mm = np.asarray(kw["mass_matrix"])
    g = np.asarray(kw["bilateral"]) if scene.k else np.zeros(mm.shape[:-2] + (0, scene.m))
    k = scene.k
    rhs = np.concatenate([np.swapaxes(g, -1, -2), n[..., None]], axis=-1)  # (.., m, k+1)
    x = np.linalg.solve(mm, rhs)
    minv_gt, minv_n = x[..., :k], x[..., k]
    aa = g @ minv_gt
    a = (g @ minv_n[..., None])[..., 0]
    y = np.linalg.solve(aa, a[..., None])[..., 0] if k else a
    wn = minv_n - (minv_gt @ y[..., None])[..., 0]
    nwn = np.sum(n * wn, axis=-1)
    if mm.ndim == 2:  # shared: everything above was done once
        nv = v @ n
        mu = (1 + e) * nv / nwn
        dv = -mu[:, None] * wn[None, :]
        lam = -mu[:, None] * y[None, :]
    else:
        nv = np.einsum("ni,ni->n", n, v)
        mu = (1 + e) * nv / nwn
        dv = -mu[:, None] * wn
        lam = -mu[:, None] * y
    return {"v": v + dv, "dv": dv, "mu": mu, "lam": lam}
