"""Pinocchio: ``impulseDynamics`` on a 32-dof humanoid. Imported only when Pinocchio is
installed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ... import scenes as _scenes


@dataclass
class Problem:
    """Pinocchio's model and data, the configurations, the Jacobians and carom's scene."""

    model: object
    data: object
    q: np.ndarray  # (N, nq)
    jac: np.ndarray  # (N, k+1, nv): [G; nᵀ]
    scene: _scenes.Scene


def problem(n: int, seed: int) -> Problem:
    """Pinocchio's random humanoid (nv = 32): the left foot in 6-D contact (k = 6 bilateral
    rows), the right foot striking the ground (n = the vertical row of its Jacobian), at
    ``n`` random configurations; carom gets the same M (crba), G, n and v."""
    import pinocchio as pin

    model = pin.buildSampleModelHumanoidRandom()
    data = model.createData()
    rng = np.random.default_rng([seed, 32])
    jl = model.getJointId("lleg6_joint")
    jr = model.getJointId("rleg6_joint")
    nv = model.nv
    qs = np.empty((n, model.nq))
    mm = np.empty((n, nv, nv))
    g = np.empty((n, 6, nv))
    normal = np.empty((n, nv))
    q0 = pin.neutral(model)
    for i in range(n):
        q = pin.integrate(model, q0, rng.uniform(-0.6, 0.6, nv))
        qs[i] = q
        m_ = np.array(pin.crba(model, data, q))
        mm[i] = np.triu(m_) + np.triu(m_, 1).T
        pin.computeJointJacobians(model, data, q)
        g[i] = pin.getJointJacobian(model, data, jl, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        normal[i] = pin.getJointJacobian(model, data, jr, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[2]
    v = _scenes._admissible_approaching(rng, normal, g)
    kw = {"normal": normal, "mass_matrix": mm, "bilateral": g, "restitution": 1.0}
    scene = _scenes.Scene(
        "humanoid m=32 k=6",
        "Pinocchio random humanoid, left foot in contact, right foot strikes",
        v,
        kw,
        nv,
        6,
    )
    jac = np.concatenate([g, normal[:, None, :]], axis=1)
    return Problem(model, data, qs, jac, scene)


def impls(pp: Problem) -> dict:
    """Timed loops over Pinocchio's impulseDynamics, one call per impact."""
    import pinocchio as pin

    model, data, qs, jac, vs = pp.model, pp.data, pp.q, pp.jac, pp.scene.v
    n = vs.shape[0]
    out_v = np.empty_like(vs)
    out_imp = np.empty((n, jac.shape[1]))

    def full():
        for i in range(n):
            out_v[i] = pin.impulseDynamics(model, data, qs[i], vs[i], jac[i], 1.0, 0.0)
            out_imp[i] = data.impulse_c
        # M Δv = Jᵀ impulse, carom's M Δv + Gᵀλ + n μ = 0: impulse = −(λ, μ)
        return {"v": out_v, "lam": -out_imp[:, :-1], "mu": -out_imp[:, -1]}

    def crba():
        for i in range(n):
            pin.crba(model, data, qs[i])

    def given():
        # the variant that takes M from an earlier crba: one configuration, n calls
        pin.crba(model, data, qs[0])
        for _ in range(n):
            pin.impulseDynamics(model, data, vs[0], jac[0], 1.0, 0.0)

    return {
        "pinocchio impulseDynamics(q, ...)": full,
        "  of which crba(q)": crba,
        "pinocchio impulseDynamics(M given)": given,
    }
