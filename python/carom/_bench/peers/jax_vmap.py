"""JAX: ``jit(vmap(one impact))``, in float64. Imported only when JAX is installed."""

from __future__ import annotations

from ... import scenes as _scenes


def compiled() -> dict:
    """The jitted, vmapped kernels (x64 switched on first), and ``jnp``."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    def diag0(v, n, mass, e):
        wn = n / mass
        mu = (1 + e) * jnp.dot(n, v) / jnp.dot(n, wn)
        dv = -mu * wn
        return v + dv, dv, mu

    def diag_g(v, n, mass, g, e):  # g (k, m)
        minv_g = g / mass
        minv_n = n / mass
        y = jnp.linalg.solve(g @ minv_g.T, g @ minv_n)
        wn = minv_n - minv_g.T @ y
        mu = (1 + e) * jnp.dot(n, v) / jnp.dot(n, wn)
        dv = -mu * wn
        return v + dv, dv, mu, -mu * y

    def dense(v, n, mm, g, e):
        k = g.shape[0]
        x = jnp.linalg.solve(mm, jnp.concatenate([g.T, n[:, None]], axis=1))
        y = jnp.linalg.solve(g @ x[:, :k], g @ x[:, k])
        wn = x[:, k] - x[:, :k] @ y
        mu = (1 + e) * jnp.dot(n, v) / jnp.dot(n, wn)
        dv = -mu * wn
        return v + dv, dv, mu, -mu * y

    return {
        "jax": jax,
        "jnp": jnp,
        "diag0": jax.jit(jax.vmap(diag0, in_axes=(0, 0, 0, None))),
        "diag_g": jax.jit(jax.vmap(diag_g, in_axes=(0, 0, 0, 0, None))),
        "dense": jax.jit(jax.vmap(dense, in_axes=(0, 0, 0, 0, None))),
        "shared": jax.jit(jax.vmap(dense, in_axes=(0, None, None, None, None))),
    }


def runner(jx: dict, scene: _scenes.Scene):
    """A function of no arguments running the kernel of ``jx`` that fits ``scene``."""
    jnp = jx["jnp"]
    kw = scene.kwargs
    e = float(kw.get("restitution", 1.0))
    v = jnp.asarray(scene.v)
    n = jnp.asarray(kw["normal"])
    names = ("v", "dv", "mu", "lam")
    if "mass" in kw:
        mass = jnp.asarray(kw["mass"])
        if scene.k == 0:
            f, args = jx["diag0"], (v, n, mass, e)
        else:
            f, args = jx["diag_g"], (v, n, mass, jnp.asarray(kw["bilateral"]), e)
    else:
        mm = jnp.asarray(kw["mass_matrix"])
        g = jnp.asarray(kw["bilateral"])
        f = jx["dense"] if mm.ndim == 3 else jx["shared"]
        args = (v, n, mm, g, e)

    def fn():
        out = f(*args)
        for o in out:
            o.block_until_ready()
        return dict(zip(names, out, strict=False))

    return fn
