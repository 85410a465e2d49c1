"""The results of Kirgetov (1960) as tests: §6a string, §6b equal masses, §6c planar rigid
bodies, §3 conservation of momentum along free rigid translations and of angular momentum
about free rigid rotation axes."""

from __future__ import annotations

import carom
import numpy as np
import pytest
from carom import Status
from conftest import full_mass

# ---------------------------------------------------------------------------------------
# §6b: equal masses on a smooth fixed axis exchange velocities


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("precision", ["working", "extended"])
def test_6b_equal_masses_exchange_velocities(rng, dtype, precision):
    n_cases = 200
    mass = np.exp(rng.uniform(-20, 20, n_cases)).astype(dtype)
    u = rng.uniform(0.1, 10, n_cases) * np.exp(rng.uniform(-10, 10, n_cases))
    w = u * rng.uniform(-2, 0.99, n_cases)  # the struck point moves slower (or back)
    normal = np.array([-1.0, 1.0], dtype)  # x1 <= x2: φ = x2 − x1 ≥ 0, n·v = w − u < 0
    masses = np.stack([mass, mass], -1)
    # the paper's case: the struck point at rest. The exchange is exact to 1 ulp.
    v = np.stack([u, 0 * u], -1).astype(dtype)
    r = carom.impact(v, normal, mass=masses, precision=precision)
    assert np.all(r.status == Status.OK)
    assert r.v.dtype == dtype
    ulp = np.spacing(v[:, :1])
    assert np.all(np.abs(r.v - v[:, ::-1]) <= ulp)
    # both moving: exchanged to a few ulps of the larger speed (exactly in extended)
    v = np.stack([u, w], -1).astype(dtype)
    r = carom.impact(v, normal, mass=masses, precision=precision)
    assert np.all(r.status == Status.OK)
    ulp = np.spacing(np.abs(v).max(-1, keepdims=True))
    limit = 4 * ulp if precision == "working" else 0.5 * ulp
    assert np.all(np.abs(r.v - v[:, ::-1]) <= limit), (np.abs(r.v - v[:, ::-1]) / ulp).max()


def test_6b_moving_point_stops_and_resting_point_takes_its_velocity():
    r = carom.impact([3.0, 0.0], [-1.0, 1.0], mass=[2.5, 2.5])
    assert r.v.tolist() == [0.0, 3.0]
    assert r.status == Status.OK
    # the same through a dense mass matrix and through every method
    for method in ("reflect", "schur", "kkt"):
        r = carom.impact([3.0, 0.0], [-1.0, 1.0], mass_matrix=2.5 * np.eye(2), method=method)
        np.testing.assert_allclose(r.v, [0.0, 3.0], rtol=0, atol=4.5e-16)


def test_6b_unequal_masses_classical_formula(rng):
    """Not in the paper, but the same problem: the elastic collision of two masses on a line
    (e = 1) and its restitution generalisation v₁⁺ = v₁ − (1+e) m₂ (v₁−v₂)/(m₁+m₂)."""
    n_cases = 100
    m1, m2 = rng.uniform(0.1, 10, (2, n_cases))
    v1 = rng.uniform(0.5, 3, n_cases)
    v2 = rng.uniform(-3, 0.4, n_cases)
    e = rng.uniform(0, 1, n_cases)
    r = carom.impact(
        np.stack([v1, v2], -1), [-1.0, 1.0], mass=np.stack([m1, m2], -1), restitution=e
    )
    want1 = v1 - (1 + e) * m2 * (v1 - v2) / (m1 + m2)
    want2 = v2 + (1 + e) * m1 * (v1 - v2) / (m1 + m2)
    np.testing.assert_allclose(r.v[:, 0], want1, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(r.v[:, 1], want2, rtol=1e-13, atol=1e-14)


# ---------------------------------------------------------------------------------------
# §6a: two points joined by an inextensible string


def test_6a_string_on_a_line_keeps_the_centre_of_mass_velocity(rng):
    n_cases = 100
    m1, m2 = rng.uniform(0.1, 10, (2, n_cases))
    v1 = rng.uniform(-3, 0, n_cases)
    v2 = rng.uniform(0.1, 3, n_cases)  # moving apart: the string becomes taut
    e = rng.uniform(0, 1, n_cases)
    # x1 < x2, φ = ℓ − (x2 − x1) ≥ 0: n = (1, −1), n·v = v1 − v2 < 0
    r = carom.impact(
        np.stack([v1, v2], -1), [1.0, -1.0], mass=np.stack([m1, m2], -1), restitution=e
    )
    assert np.all(r.status == Status.OK)
    p0 = m1 * v1 + m2 * v2
    p1 = m1 * r.v[:, 0] + m2 * r.v[:, 1]
    scale = m1 * np.abs(v1) + m2 * np.abs(v2)
    assert np.all(np.abs(p1 - p0) <= 1e-14 * scale)
    # the relative velocity reverses, scaled by e
    np.testing.assert_allclose(r.v[:, 1] - r.v[:, 0], -e * (v2 - v1), rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("dim", [2, 3])
def test_6a_string_in_the_plane_and_space_keeps_momentum_and_rotation(rng, dim):
    n_cases = 64
    length = rng.uniform(0.5, 3, n_cases)
    direction = rng.standard_normal((n_cases, dim))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    x1 = rng.standard_normal((n_cases, dim))
    x2 = x1 + length[:, None] * direction
    masses = rng.uniform(0.2, 5, (n_cases, 2))
    vel = rng.standard_normal((n_cases, 2, dim))
    # make the points separate along the string: (x2−x1)·(v2−v1) > 0
    sep = np.sum(direction * (vel[:, 1] - vel[:, 0]), -1)
    vel[:, 1] += ((np.abs(sep) + 0.3) * (sep <= 0) * 2)[:, None] * direction
    # φ = ℓ² − |x2 − x1|² ≥ 0: ∂φ/∂x1 = 2(x2 − x1), ∂φ/∂x2 = −2(x2 − x1)
    normal = np.concatenate([2 * (x2 - x1), -2 * (x2 - x1)], -1)
    v = vel.reshape(n_cases, 2 * dim)
    mass = np.repeat(masses, dim, axis=-1)
    e = rng.uniform(0, 1, n_cases)
    r = carom.impact(v, normal, mass=mass, restitution=e)
    assert np.all(r.status == Status.OK)
    vp = r.v.reshape(n_cases, 2, dim)
    x = np.stack([x1, x2], 1)
    # momentum
    p0 = np.sum(masses[..., None] * vel, 1)
    p1 = np.sum(masses[..., None] * vp, 1)
    scale = np.sum(masses * np.linalg.norm(vel, axis=-1), 1)
    assert np.all(np.linalg.norm(p1 - p0, axis=-1) <= 1e-14 * scale)
    # angular momentum about the centre of mass (the string's rotation), and about the origin
    com = np.sum(masses[..., None] * x, 1) / masses.sum(1, keepdims=True)
    for about in (com[:, None, :], np.zeros((1, 1, dim))):
        k0 = _am(x, vel, masses, about)
        k1 = _am(x, vp, masses, about)
        lscale = scale * (np.abs(x - about).max((1, 2)) + length)
        assert np.all(np.abs(k1 - k0).reshape(n_cases, -1).max(-1) <= 2e-14 * lscale)
    # the relative velocity along the string reverses (× e), the transverse part is kept
    d0 = vel[:, 1] - vel[:, 0]
    d1 = vp[:, 1] - vp[:, 0]
    along0 = np.sum(d0 * direction, -1)
    along1 = np.sum(d1 * direction, -1)
    np.testing.assert_allclose(along1, -e * along0, rtol=1e-12, atol=1e-13)
    tr0 = d0 - along0[:, None] * direction
    tr1 = d1 - along1[:, None] * direction
    np.testing.assert_allclose(tr1, tr0, rtol=0, atol=1e-13)


def _am(x, v, masses, about):
    rel = x - about
    if x.shape[-1] == 2:
        cr = rel[..., 0] * v[..., 1] - rel[..., 1] * v[..., 0]  # (n, p)
        return np.sum(masses * cr, 1)
    return np.sum(masses[..., None] * np.cross(rel, v), 1)


# ---------------------------------------------------------------------------------------
# §6c: two smooth planar rigid bodies


def _two_bodies(rng, n_cases):
    """q = (x1, y1, θ1, x2, y2, θ2), contact point at the origin, tangent along x."""
    m1, m2 = rng.uniform(0.2, 5, (2, n_cases))
    c1, c2 = rng.uniform(0.05, 3, (2, n_cases))  # moments of inertia about the centres
    x1, x2 = rng.uniform(-2, 2, (2, n_cases))  # lever arms: centre abscissae
    y1 = -rng.uniform(0.2, 2, n_cases)  # body 1 below the tangent
    y2 = rng.uniform(0.2, 2, n_cases)  # body 2 above
    mass = np.stack([m1, m1, c1, m2, m2, c2], -1)
    # φ = (contact point of body 2)_y − (contact point of body 1)_y ≥ 0; the contact point
    # of body i moves with  ẏᵢ − xᵢ ωᵢ  along y (paper §6c), so
    normal = np.stack([0 * x1, -np.ones(n_cases), x1, 0 * x2, np.ones(n_cases), -x2], -1)
    v = rng.standard_normal((n_cases, 6))
    # approaching: (ẏ2 − x2 ω2) − (ẏ1 − x1 ω1) < 0
    nv = np.sum(normal * v, -1)
    v[:, 4] -= np.where(nv >= 0, nv + rng.uniform(0.1, 2, n_cases), 0)
    pos = dict(m1=m1, m2=m2, c1=c1, c2=c2, x1=x1, x2=x2, y1=y1, y2=y2)
    return v, normal, mass, pos


@pytest.mark.parametrize("form", ["diag", "dense"])
@pytest.mark.parametrize("method", ["reflect", "schur", "kkt"])
def test_6c_two_planar_bodies(rng, form, method):
    n_cases = 100
    v, normal, mass, p = _two_bodies(rng, n_cases)
    e = np.where(np.arange(n_cases) % 2 == 0, 1.0, rng.uniform(0, 1, n_cases))
    mkw = {"mass": mass} if form == "diag" else {"mass_matrix": full_mass(mass=mass)}
    r = carom.impact(v, normal, restitution=e, method=method, **mkw)
    assert np.all(r.status == Status.OK)
    dv = r.v - v
    m1, m2, c1, c2, x1, x2 = (p[s] for s in ("m1", "m2", "c1", "c2", "x1", "x2"))
    scale = np.abs(v).max(-1) * (1 + np.abs(x1) + np.abs(x2))
    # the normal relative velocity of the contact points reverses (× e)
    rel0 = (v[:, 1] - x1 * v[:, 2]) - (v[:, 4] - x2 * v[:, 5])
    rel1 = (r.v[:, 1] - x1 * r.v[:, 2]) - (r.v[:, 4] - x2 * r.v[:, 5])
    assert np.all(np.abs(rel1 + e * rel0) <= 1e-14 * scale * 4)
    # (6.1) Δx1' = Δx2' = 0 (no tangential impulse on smooth bodies), Δ(m1 y1' + m2 y2') = 0
    # (with diagonal masses M⁻¹n has exact zeros there: the default method keeps them)
    exact = form == "diag" and method == "reflect"
    atol = (0.0 if exact else 1e-15) * scale[:, None]
    assert np.all(np.abs(r.dv[:, [0, 3]]) <= atol)
    assert np.all(np.abs(dv[:, [0, 3]]) <= atol)
    py = m1 * dv[:, 1] + m2 * dv[:, 4]
    assert np.all(np.abs(py) <= 1e-14 * scale * (m1 + m2))
    # (6.3) c_i Δω_i + m_i x_i Δy_i' = 0
    for c, mi, xi, iw, iy in ((c1, m1, x1, 2, 1), (c2, m2, x2, 5, 4)):
        res = c * r.dv[:, iw] + mi * xi * r.dv[:, iy]
        assert np.all(np.abs(res) <= 1e-14 * scale * (c + mi * (1 + np.abs(xi))))
    # e = 1: kinetic energy (6.4) unchanged
    t0 = np.sum(mass * v * v, -1)
    t1 = np.sum(mass * r.v * r.v, -1)
    el = e == 1
    assert np.all(np.abs(t1[el] - t0[el]) <= 1e-14 * t0[el])


# ---------------------------------------------------------------------------------------
# §3: free rigid translations and rotations


def _rigid_fields(x):
    """Velocity fields (P·3, 6) of the rigid motions of points x (P, 3): translations along
    x, y, z, rotations about the x, y, z axes through the origin (δxᵢ = a × xᵢ)."""
    p = x.shape[0]
    out = np.zeros((p, 3, 6))
    for a in range(3):
        out[:, a, a] = 1
        axis = np.eye(3)[a]
        out[:, :, 3 + a] = np.cross(axis, x)
    return out.reshape(3 * p, 6)


def _distance_rows(x, pairs):
    rows = []
    for i, j in pairs:
        g = np.zeros(x.shape)
        g[i] = 2 * (x[i] - x[j])
        g[j] = -2 * (x[i] - x[j])
        rows.append(g.ravel())
    return np.array(rows)


def _null(a, tol=1e-10):
    """Orthonormal basis (columns) of the null space of a."""
    _, s, vt = np.linalg.svd(a)
    rank = int(np.sum(s > tol * s[0])) if s.size else 0
    return vt[rank:].T


SYSTEMS = {
    # 5 particles; a rigid triangle (0,1,2), a rod (3,4); particle 4 hits the floor z ≥ 0:
    # translations along x, y and rotations about vertical axes remain free.
    "wall": ([(0, 1), (1, 2), (0, 2), (3, 4)], "wall", 4),
    # the same particles; particle 2 (of the triangle) hits particle 3 (of the rod):
    # all translations are free, and rotations about the line of centres.
    "pair": ([(0, 1), (1, 2), (0, 2), (3, 4)], "pair", (2, 3)),
    # a chain 0-1-2-3 of rods with particle 0 hitting a wall x ≥ 0 tilted about z.
    "chain": ([(0, 1), (1, 2), (2, 3)], "tilted", 0),
}


@pytest.mark.parametrize("system", list(SYSTEMS))
@pytest.mark.parametrize("dtype_e", ["elastic", "restitution"])
def test_3_free_rigid_motions_keep_their_momenta(rng, system, dtype_e):
    pairs, kind, who = SYSTEMS[system]
    n_particles = 5 if system != "chain" else 4
    for _trial in range(8):
        x = rng.standard_normal((n_particles, 3))
        masses = rng.uniform(0.2, 5, n_particles)
        g = _distance_rows(x, pairs)
        normal = np.zeros((n_particles, 3))
        if kind == "wall":
            x[who, 2] = 0.0
            g = _distance_rows(x, pairs)
            normal[who] = [0, 0, 1]
        elif kind == "pair":
            i, j = who
            d = x[j] - x[i]
            normal[i], normal[j] = -d, d  # φ = |x_j − x_i|² − (r_i + r_j)² ≥ 0, halved
        else:
            t = rng.uniform(-1, 1)
            normal[who] = [np.cos(t), np.sin(t), 0.0]
        normal = normal.ravel()
        z = _null(g)
        v = z @ rng.standard_normal(z.shape[1])
        nv = normal @ v
        v -= (nv + (np.abs(nv) + 0.5)) / (normal @ z @ z.T @ normal) * (z @ z.T @ normal)
        assert normal @ v < 0
        mass = np.repeat(masses, 3)
        e = 1.0 if dtype_e == "elastic" else float(rng.uniform(0, 1))
        r = carom.impact(v, normal, mass=mass, bilateral=g, restitution=e)
        assert r.status == Status.OK
        # every rigid motion that keeps the bilateral constraints and is tangent to the
        # one-sided constraint is a two-sided admissible displacement: its momentum is kept
        rig = _rigid_fields(x)
        combos = _null(np.vstack([g, normal[None]]) @ rig)
        assert combos.shape[1] >= 1
        free = rig @ combos
        mom0 = free.T @ (mass * v)
        mom1 = free.T @ (mass * r.v)
        scale = np.abs(free).max() * np.sum(mass * np.abs(v))
        assert np.all(np.abs(mom1 - mom0) <= 1e-13 * scale), (system, mom1 - mom0)
        # and the named ones
        vp = r.v.reshape(n_particles, 3)
        v3 = v.reshape(n_particles, 3)
        p0 = masses @ v3
        p1 = masses @ vp
        if kind == "wall":
            np.testing.assert_allclose(p1[:2], p0[:2], rtol=0, atol=1e-13 * scale)
            lz0 = masses @ np.cross(x, v3)[:, 2]
            lz1 = masses @ np.cross(x, vp)[:, 2]
            assert abs(lz1 - lz0) <= 1e-13 * scale * np.abs(x).max()
        elif kind == "pair":
            np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-13 * scale)
            i, j = who
            axis = (x[j] - x[i]) / np.linalg.norm(x[j] - x[i])
            rel = x - x[i]
            la0 = axis @ (masses @ np.cross(rel, v3))
            la1 = axis @ (masses @ np.cross(rel, vp))
            assert abs(la1 - la0) <= 1e-13 * scale * np.abs(rel).max()
        else:
            tangent = np.cross([0, 0, 1.0], normal[:3])
            for d in (tangent, np.array([0, 0, 1.0])):
                assert abs(d @ (p1 - p0)) <= 1e-13 * scale


def test_3_striking_point_keeps_its_free_tangential_velocity(rng):
    """§3 for a part of the system: a point striking the plane z = 0 while joined to a second
    point by a rod. Moving the striking point alone along t = e_z × (x₁ − x₀) keeps the rod
    (to first order) and the plane, so its velocity along t is unchanged; so is the second
    point's whole velocity along directions it may move alone (⊥ the rod)."""
    for _ in range(20):
        x = rng.standard_normal((2, 3))
        x[0, 2] = 0
        g = _distance_rows(x, [(0, 1)])
        normal = np.zeros(6)
        normal[2] = 1.0
        z = _null(g)
        v = z @ rng.standard_normal(z.shape[1])
        nv = normal @ v
        proj = z @ (z.T @ normal)
        v -= (nv + abs(nv) + 0.5) / (normal @ proj) * proj
        mass = np.repeat(rng.uniform(0.2, 5, 2), 3)
        e = float(rng.uniform(0, 1))
        r = carom.impact(v, normal, mass=mass, bilateral=g, restitution=e)
        assert r.status == Status.OK
        rod = x[1] - x[0]
        t = np.cross([0, 0, 1.0], rod)
        t /= np.linalg.norm(t)
        assert abs(t @ r.v[:3] - t @ v[:3]) <= 1e-14 * np.abs(v).max()
        for d in (t, np.cross(rod, t) / np.linalg.norm(np.cross(rod, t))):
            assert abs(d @ r.v[3:] - d @ v[3:]) <= 1e-14 * np.abs(v).max()
        # while the normal velocity of the striking point does change
        assert abs(r.v[2] - v[2]) > 0.01 * abs(v[2])
