"""Event-driven runs against closed-form facts: Galperin's π, the bouncing ball's rest time,
three balls' rational outcomes, a cradle, the integrable billiards' invariants, and points
that never leave their tables."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from carom import Status
from carom.events import Capsule, Inside, Outcome, Plane, simulate, systems


@pytest.mark.parametrize("digits", range(1, 9))
def test_galperin_counts_the_digits_of_pi(digits):
    s = systems.galperin(digits)
    run = s.simulate(max_events=10**9)
    assert int(run.events) == s.facts["collisions"] == int(str(math.pi).replace(".", "")[:digits])
    assert run.outcome == Outcome.FREE
    # the blocks end moving apart and away from the wall, the big one faster
    assert 0 <= run.v[0] <= run.v[1]


@pytest.mark.parametrize("digits", range(1, 6))
def test_galperin_split_by_a_bilateral_row(digits):
    s = systems.galperin(digits, split=True)
    run = s.simulate(max_events=10**9)
    assert int(run.events) == s.facts["collisions"]
    assert run.v[1] == pytest.approx(run.v[2], abs=1e-12)


@pytest.mark.parametrize("e", [0.0, 0.3, 0.8, 0.95])
def test_bouncing_ball_comes_to_rest_at_its_accumulation_time(e):
    s = systems.bouncing_ball(1.5, gravity=9.81, restitution=e)
    run = s.simulate(max_events=10**6, log=True)
    assert run.outcome == Outcome.ZENO
    assert float(run.t) == pytest.approx(s.facts["rest_time"], rel=1e-9)
    assert run.q[0] == 0.0 and run.v[0] == 0.0
    assert int(run.events) < 2000  # the tail in one step, not the bounces to the end
    assert abs(run.energy_error) < 1e-12
    t = run.log.time
    if len(t) > 2:
        # flights shrink by e (read off the impact times: those flights long enough for
        # the times' differences to show them)
        flights = np.diff(t)
        long = flights[1:] > 1e-4 * t[-1]
        np.testing.assert_allclose((flights[1:] / flights[:-1])[long], e, rtol=1e-6)


def test_bouncing_ball_before_rest():
    s = systems.bouncing_ball(1.0, restitution=0.5)
    t1 = s.facts["first_impact"]
    run = s.simulate(t_final=t1 * 1.5)  # halfway up after the first bounce
    assert run.outcome == Outcome.T_FINAL and int(run.events) == 1
    g, v1 = 9.81, 9.81 * t1
    tau = 0.5 * t1
    assert run.q[0] == pytest.approx(0.5 * v1 * tau - 0.5 * g * tau**2, rel=1e-12)
    assert run.v[0] == pytest.approx(0.5 * v1 - g * tau, rel=1e-12)


def _exact_line(masses, v, x):
    """Elastic point balls on a line in exact arithmetic, the earliest collision first."""
    m = [Fraction(a) for a in masses]
    v = [Fraction(a) for a in v]
    x = [Fraction(a) for a in x]
    count = 0
    while True:
        times = []
        for i in range(len(x) - 1):
            dv = v[i] - v[i + 1]
            if dv > 0:
                times.append(((x[i + 1] - x[i]) / dv, i))
        if not times:
            return count, v
        tau, i = min(times)
        x = [xi + vi * tau for xi, vi in zip(x, v, strict=True)]
        a, b = v[i], v[i + 1]
        s = m[i] + m[i + 1]
        v[i] = ((m[i] - m[i + 1]) * a + 2 * m[i + 1] * b) / s
        v[i + 1] = ((m[i + 1] - m[i]) * b + 2 * m[i] * a) / s
        count += 1


@pytest.mark.parametrize(
    "masses, velocities",
    [
        ((1, 1, 1), (1, 0, 0)),
        ((1, 2, 3), (1, 0, -1)),
        ((5, 1, 5), (1, 0, -1)),
        ((1, 100, 1), (2, 0, -1)),
    ],
)
def test_three_balls_exact_outcomes(masses, velocities):
    s = systems.three_balls(masses, velocities, gaps=(1.0, 1.5))
    run = s.simulate(max_events=10**6)
    count, final = _exact_line(masses, velocities, s.q)
    assert int(run.events) == count
    np.testing.assert_allclose(run.v, [float(f) for f in final], rtol=0, atol=1e-14)
    assert run.outcome == Outcome.FREE


@pytest.mark.parametrize("balls, moving", [(5, 1), (5, 2), (3, 1), (7, 3)])
def test_newtons_cradle(balls, moving):
    s = systems.newtons_cradle(balls, moving=moving)
    run = s.simulate(t_final=10.0, log=True)
    np.testing.assert_allclose(run.v, s.facts["final_velocity"], atol=1e-15)
    assert int(run.events) == moving * (balls - moving)
    assert np.all(run.log.status == Status.OK)


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_circle_matches_its_closed_form(seed):
    s = systems.circle(seed=seed)
    n = 1_000_000
    run = s.simulate(max_events=n, log="states")
    q0, v0 = s.q, s.v
    ang_mom = q0[0] * v0[1] - q0[1] * v0[0]
    step = 2 * math.acos(abs(ang_mom) / math.hypot(*v0))
    first = math.atan2(*run.log.q[0][::-1])
    k = np.arange(n)
    want = first + math.copysign(1.0, ang_mom) * k * step
    got = run.log.q
    err = np.hypot(got[:, 0] - np.cos(want), got[:, 1] - np.sin(want))
    # the phase error of float64 grows like k^1.5 ε: ~3e-9 after 1e5 bounces, ~1e-7 after 1e6
    assert err[:100_000].max() < 3e-8
    assert err.max() < 1e-6
    assert abs(float(run.energy_error)) < 1e-12
    # angular momentum about the centre is kept
    L = got[:, 0] * run.log.v[:, 1] - got[:, 1] * run.log.v[:, 0]
    np.testing.assert_allclose(L, ang_mom, rtol=0, atol=1e-12)


def test_ellipse_keeps_joachimsthal_integral():
    s = systems.ellipse(50, seed=1)
    run = s.simulate(max_events=20_000, log="states")
    (f1, f2) = s.facts["foci"]
    q, v = run.log.q, run.log.v

    def about(f):
        return (q[:, 0] - f[0]) * v[:, 1] - (q[:, 1] - f[1]) * v[:, 0]

    prod = about(f1) * about(f2)
    for i in range(50):
        sel = run.log.system == i
        p = prod[sel]
        assert np.abs(p - p[0]).max() < 1e-10 * max(1.0, abs(p[0]))


@pytest.mark.parametrize("table", ["stadium", "sinai", "polygon", "ellipse", "circle"])
def test_points_never_leave_their_tables(table):
    if table == "polygon":
        s = systems.polygon([[0, 0], [2, 0], [2.5, 1], [1, 2], [-0.5, 1]], 400, seed=2)
    else:
        s = getattr(systems, table)(400, seed=2)
    run = s.simulate(max_events=5_000, log="states")
    assert np.all(run.outcome == Outcome.MAX_EVENTS)
    q = np.concatenate([run.log.q, run.q])
    tol = 1e-12
    if table == "stadium":
        x = np.clip(q[:, 0], -1.0, 1.0)
        assert np.all(np.hypot(q[:, 0] - x, q[:, 1]) <= 1 + tol)
    elif table == "sinai":
        assert np.all(np.abs(q) <= 1 + tol)
        assert np.all(np.hypot(*q.T) >= 0.5 - tol)
    elif table == "polygon":
        for c in s.kwargs["constraints"]:
            assert np.all(q @ c.normal - c.offset >= -tol)
    elif table == "ellipse":
        assert np.all((q[:, 0] / 2) ** 2 + q[:, 1] ** 2 <= 1 + tol)
    else:
        assert np.all(np.hypot(*q.T) <= 1 + tol)
    # every impact on the boundary it struck, to rounding
    assert np.abs(run.energy_error).max() < 1e-12


def test_disks_in_a_box_keep_energy_and_stay_apart():
    s = systems.disks_in_box(4, 20, radius=0.1, seed=5)
    run = s.simulate(max_events=3_000, log="states")
    assert np.abs(run.energy_error).max() < 1e-12
    q = run.log.q.reshape(-1, 4, 2)
    assert np.all((q >= 0.1 - 1e-12) & (q <= 0.9 + 1e-12))
    for i in range(4):
        for j in range(i + 1, 4):
            assert np.all(np.linalg.norm(q[:, i] - q[:, j], axis=1) >= 0.2 - 1e-12)


@pytest.mark.parametrize("table", ["stadium", "sinai", "ellipse", "disks"])
def test_a_million_elastic_impacts_keep_energy(table):
    if table == "disks":
        s = systems.disks_in_box(4, 1, radius=0.1, seed=7)
    else:
        s = getattr(systems, table)(1, seed=7)
    run = s.simulate(max_events=10**6)
    assert int(np.sum(run.events)) == 10**6
    assert np.abs(run.energy_error).max() <= 1e-12


@pytest.mark.parametrize("e", [0.0, 0.5, 0.9])
def test_accumulations_off_a_plane_end_without_hanging(e):
    # a ball chattering to rest in a bowl; a ball bouncing down into a wedge; no max_events:
    # an accumulation the run does not detect would hang or fall through the boundary
    bowl = simulate(
        [0.3, 0.0],
        [0.0, 0.0],
        acceleration=[0.0, -1.0],
        constraints=Inside([0, 1], center=0.0, semi_axes=1.0, restitution=e),
        t_final=1e6,
    )
    assert bowl.outcome == Outcome.ZENO and float(bowl.t) < 100
    assert np.hypot(*bowl.q) <= 1 + 1e-12
    q = bowl.q
    assert abs(q @ bowl.v) <= 1e-12  # no velocity across the bowl left
    wedge = simulate(
        [0.1, 1.0],
        [0.0, 0.0],
        acceleration=[0.0, -1.0],
        constraints=[
            Plane([1.0, 1.0], 0.0, restitution=e),
            Plane([-1.0, 1.0], 0.0, restitution=e),
        ],
        t_final=1e6,
    )
    assert wedge.outcome == Outcome.ZENO and float(wedge.t) < 100
    assert wedge.q[1] >= abs(wedge.q[0]) - 1e-12
    assert abs(float(bowl.energy_error)) < 1e-12 and abs(float(wedge.energy_error)) < 1e-12


@pytest.mark.parametrize("table", ["ellipse", "stadium"])
def test_dissipative_tables_under_gravity_end_inside(table):
    # random starts and restitutions, gravity, no max_events: every run ends (ZENO at the
    # latest) and no logged impact or final state is outside the table
    rng = np.random.default_rng(0)
    n = 300
    q = rng.uniform(-0.5, 0.5, (n, 2))
    v = rng.standard_normal((n, 2))
    e = rng.uniform(0, 1, n)
    if table == "ellipse":
        con = Inside([0, 1], center=0.0, semi_axes=[1.0, 0.7], restitution=e)
    else:
        con = Capsule([0, 1], [-0.5, 0.0], [0.5, 0.0], radius=1.0, restitution=e)
    run = simulate(q, v, acceleration=[0.0, -1.0], constraints=con, t_final=1e4, log="states")
    assert np.all(run.outcome == Outcome.ZENO)
    pts = np.concatenate([run.log.q, run.q])
    if table == "ellipse":
        outside = np.sqrt(pts[:, 0] ** 2 + (pts[:, 1] / 0.7) ** 2) - 1
    else:
        x = np.clip(pts[:, 0], -0.5, 0.5)
        outside = np.hypot(pts[:, 0] - x, pts[:, 1]) - 1
    assert outside.max() < 1e-12
    assert np.abs(run.energy_error).max() < 1e-9


@pytest.mark.parametrize("table", ["stadium", "sinai"])
def test_ten_million_bounces_stay_inside(table):
    # 10⁷ bounces of a batch, every logged impact and every end checked, in ten runs of 10⁶
    # (1000 points × 1000 bounces, each run picking up where the last ended)
    s = getattr(systems, table)(1000, seed=11)
    q, v = s.q, s.v
    worst = -np.inf
    for _ in range(10):
        run = simulate(q, v, **s.kwargs, max_events=1000, log="states")
        assert np.all(run.outcome == Outcome.MAX_EVENTS)
        pts = np.concatenate([run.log.q, run.q])
        if table == "stadium":
            x = np.clip(pts[:, 0], -1.0, 1.0)
            out = np.hypot(pts[:, 0] - x, pts[:, 1]) - 1
        else:
            out = np.maximum(np.abs(pts).max(axis=1) - 1, 0.5 - np.hypot(*pts.T))
        worst = max(worst, out.max())
        q, v = run.q, run.v
    assert worst < 1e-12
