"""carom.events.simulate's contract: how runs end, the log, broadcasting over a batch of
systems, the same results on any number of threads, and clear errors for bad input."""

from __future__ import annotations

import numpy as np
import pytest
from carom import Status
from carom.events import Capsule, Distance, Inside, Outcome, Plane, simulate, systems

WALL = Plane([-1.0, 0.0], -1.0)  # x ≤ 1


def test_t_final_state_and_free_runs():
    run = simulate([0.5, 0.0], [1.0, 0.5], constraints=WALL, t_final=2.0)
    assert run.outcome == Outcome.FREE and int(run.events) == 1
    np.testing.assert_allclose(run.q, [-0.5, 1.0])
    np.testing.assert_allclose(run.v, [-1.0, 0.5])
    assert float(run.t) == 2.0
    # without t_final, a free run stops just after its last impact
    run = simulate([0.5, 0.0], [1.0, 0.5], constraints=WALL, max_events=10)
    assert run.outcome == Outcome.FREE and float(run.t) == 0.5
    np.testing.assert_allclose(run.q, [1.0, 0.25])
    # stopped before the wall
    run = simulate([0.5, 0.0], [1.0, 0.0], constraints=WALL, t_final=0.25)
    assert run.outcome == Outcome.T_FINAL and int(run.events) == 0
    np.testing.assert_allclose(run.q, [0.75, 0.0])


def test_max_events_stops_right_after_the_impact():
    s = systems.circle(seed=0)
    run = s.simulate(max_events=7, log="states")
    assert run.outcome == Outcome.MAX_EVENTS and int(run.events) == 7
    np.testing.assert_array_equal(run.q, run.log.q[-1])
    np.testing.assert_array_equal(run.v, run.log.v[-1])
    assert float(run.t) == run.log.time[-1]
    # a longer run passes through the same first seven impacts, bit for bit
    longer = s.simulate(max_events=20, log="states")
    np.testing.assert_array_equal(longer.log.q[:7], run.log.q)
    np.testing.assert_array_equal(longer.log.time[:7], run.log.time)


def test_log_columns_agree_with_the_runs():
    s = systems.sinai(64, seed=4)
    run = s.simulate(t_final=5.0, log=True)
    assert len(run.log) == int(run.events.sum())
    np.testing.assert_array_equal(np.bincount(run.log.system, minlength=64), run.events)
    assert np.all(np.diff(run.log.system) >= 0)
    for i in (0, 17, 63):
        t = run.log.of(i).time
        assert np.all(np.diff(t) >= 0) and np.all(t <= 5.0)
    assert set(np.unique(run.log.constraint)) <= set(range(5))
    assert np.all(run.log.status == Status.OK)
    assert np.all(run.log.mu < 0)
    assert run.log.q is None and run.log.v is None


def test_log_as_a_frame():
    pd = pytest.importorskip("pandas")
    run = systems.circle(3, seed=0).simulate(max_events=4, log="states")
    frame = run.log.to_frame()
    assert isinstance(frame, pd.DataFrame) and len(frame) == 12
    columns = ["system", "time", "constraint", "mu", "status", "q0", "q1", "v0", "v1"]
    assert list(frame.columns) == columns


def test_threads_give_the_same_bits():
    s = systems.stadium(300, seed=9)
    one = s.simulate(max_events=500, log="states", threads=1)
    many = s.simulate(max_events=500, log="states")
    for name in ("q", "v", "t", "events", "outcome", "energy_error"):
        np.testing.assert_array_equal(getattr(one, name), getattr(many, name), err_msg=name)
    for name in ("system", "time", "constraint", "mu", "q", "v"):
        np.testing.assert_array_equal(getattr(one.log, name), getattr(many.log, name))


def _bits(run):
    return [
        np.ascontiguousarray(getattr(run, k)).tobytes()
        for k in ("q", "v", "t", "events", "outcome", "energy_error")
    ]


def test_the_log_changes_no_bit_of_the_ends():
    # Systems side by side in SIMD lanes, logging each impact or not: the same ends.
    rng = np.random.default_rng(3)
    q, v = rng.uniform(0.1, 0.9, (64, 3)), rng.normal(size=(64, 3))
    walls = [
        Plane(np.eye(3)[j] * s, o, restitution=0.7 if j == 1 else 1.0)
        for j in range(3)
        for s, o in ((1.0, 0.0), (-1.0, -1.0))
    ]
    ball = Distance([0, 1, 2], radius=0.1, center=[0.5, 0.5, 0.5])
    runs = [
        (systems.stadium(101, seed=1), dict(max_events=400)),
        (systems.sinai(99, seed=2), dict(max_events=400)),
        (systems.ellipse(103, seed=3), dict(max_events=400)),
        (
            systems.polygon([(0, 0), (2, 0), (2.5, 1), (1, 2), (-0.5, 1)], 97, seed=4),
            dict(max_events=400),
        ),
        (systems.disks_in_box(4, 37, radius=0.1, seed=4), dict(max_events=200)),
        (systems.stadium(50, seed=7), dict(t_final=np.linspace(0.5, 30, 50))),
        (systems.newtons_cradle(), dict(max_events=100)),
        # runs that end free in their lanes, with and without a final time
        (systems.galperin(3, 41, seed=5), dict(max_events=10**6)),
        (systems.galperin(2, 40, seed=6), dict(t_final=np.linspace(1.0, 40.0, 40))),
    ]
    for s, kw in runs:
        quiet, logged = s.simulate(**kw), s.simulate(**kw, log=True)
        assert _bits(quiet) == _bits(logged), s.name
        assert int(np.sum(quiet.events)) > 0
    kw = dict(q=q, v=v, mass=[1.0, 2.0, 3.0], constraints=[*walls, ball])
    for ends in (dict(max_events=400), dict(t_final=3.0)):
        assert _bits(simulate(**kw, **ends)) == _bits(simulate(**kw, **ends, log=True))


def test_a_batch_logs_what_each_system_logs_alone():
    # A batch runs side by side in SIMD lanes; one system alone runs by itself. Stadium points
    # (some handed back to the one-at-a-time loop: a cap struck at once) and a lossy box.
    rng = np.random.default_rng(8)
    box = [Plane(d, -1.0, restitution=0.8) for d in ([1.0, 0.0], [-1.0, 0.0], [0.0, 1.0])]
    box.append(Plane([0.0, -1.0], -1.0))
    runs = [
        (systems.stadium(37, seed=9).kwargs, systems.stadium(37, seed=9)),
        (dict(mass=[1.0, 3.0], constraints=box), None),
    ]
    for kwargs, s in runs:
        q, v = (
            (s.q, s.v)
            if s is not None
            else (rng.uniform(-0.9, 0.9, (37, 2)), rng.normal(size=(37, 2)))
        )
        batch = simulate(q, v, **kwargs, max_events=300, log="states")
        assert len(batch.log) > 37 * 100
        for i in range(len(q)):
            alone = simulate(q[i], v[i], **kwargs, max_events=300, log="states").log
            mine = batch.log.of(i)
            for name in ("time", "constraint", "mu", "status", "q", "v"):
                got, want = getattr(mine, name), getattr(alone, name)
                assert got.tobytes() == want.tobytes(), (i, name)


def test_a_log_in_reused_memory_is_the_log_in_fresh_memory():
    # The log's columns come from memory an earlier run's log gave back (its stale entries
    # must all be overwritten): filled with another run's log first, then released.
    import carom

    s = systems.stadium(64, seed=3)
    carom.release_buffers()
    fresh = s.simulate(max_events=200, log="states").log
    assert len(fresh) * 8 >= 1 << 14  # large enough to be kept for reuse
    want = {name: getattr(fresh, name).tobytes() for name in vars(fresh)}
    del fresh
    other = systems.stadium(64, seed=4).simulate(max_events=200, log="states").log
    for name in vars(other):
        getattr(other, name)[...] = 7  # stale contents the next run must overwrite
    del other
    again = s.simulate(max_events=200, log="states").log
    assert {name: getattr(again, name).tobytes() for name in vars(again)} == want
    assert again.system.dtype == np.intp and again.constraint.dtype == np.intp


def test_a_batch_of_galperin_blocks_ends_free_with_the_digits_of_pi():
    s = systems.galperin(4, 33, seed=2)
    run = s.simulate(max_events=10**6)
    assert np.all(run.outcome == Outcome.FREE)
    assert np.all(run.events == s.facts["collisions"]) and s.facts["collisions"] == 3141
    # free at the end: the blocks fly on to each system's t_final
    late = s.simulate(t_final=np.full(33, 1e4))
    assert np.all(late.outcome == Outcome.FREE) and np.all(late.t == 1e4)
    assert np.allclose(late.q, run.q + (1e4 - run.t)[:, None] * run.v, rtol=1e-12)


def test_rare_cases_in_a_batch_of_lanes_match_one_at_a_time():
    # Systems the lanes hand back to the one-at-a-time loop, among ordinary ones: at rest,
    # moving along one axis only, starting on the boundary, into a corner, and tables at the
    # ends of the float range (polynomials the loop scales first).
    rng = np.random.default_rng(11)
    n = 48
    q = rng.uniform(-0.5, 0.5, (n, 2))
    v = rng.normal(size=(n, 2))
    v[0] = 0.0  # at rest: no crossing, free
    v[1, 1] = 0.0  # along x only
    q[2], v[2] = (0.5, 1.0), (0.3, 1.0)  # on the boundary, leaving the table: struck at once
    q[3], v[3] = (0.0, 0.7), (0.0, 1.0)  # straight at a side (and the plane on it)
    q[4], v[4] = (0.0, 0.0), (1.0, 1e-9)  # all but along the axis
    for scale in (1.0, 1e-120, 1e120):
        table = Capsule([0, 1], [-scale, 0.0], [scale, 0.0], radius=scale)
        box = [Plane([-1.0, 0.0], -1.5 * scale), Plane([0.0, -1.0], -scale)]
        for cons in ([table], [table, *box]):
            kw = dict(q=q * scale, v=v * scale, constraints=cons, max_events=300)
            quiet, logged = simulate(**kw), simulate(**kw, log=True)
            assert _bits(quiet) == _bits(logged), scale
            assert set(quiet.outcome.tolist()) >= {int(Outcome.FREE), int(Outcome.MAX_EVENTS)}
    # An ellipse whose points start on its boundary, and a square whose points head for a corner.
    angle = rng.uniform(0, 2 * np.pi, n)
    on = np.stack([2 * np.cos(angle), np.sin(angle)], axis=1)
    ellipse = Inside([0, 1], center=[0.0, 0.0], semi_axes=[2.0, 1.0])
    kw = dict(q=on, v=-on + rng.normal(scale=0.1, size=(n, 2)), constraints=[ellipse])
    assert _bits(simulate(**kw, max_events=200)) == _bits(simulate(**kw, max_events=200, log=True))
    square = [Plane(d, -1.0) for d in ([1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0])]
    corner = rng.uniform(0.2, 0.9, (n, 1))
    kw = dict(q=np.hstack([corner, corner]), v=np.ones((n, 2)), constraints=square)
    assert _bits(simulate(**kw, max_events=50)) == _bits(simulate(**kw, max_events=50, log=True))


def test_batch_broadcasts_with_per_system_parameters():
    # five walls at different places, one start: broadcast (5,) against ()
    offsets = -np.arange(1.0, 6.0)
    run = simulate([0.0], [1.0], constraints=Plane([-1.0], offsets), max_events=1)
    assert run.shape == (5,)
    np.testing.assert_allclose(run.t, -offsets)
    np.testing.assert_allclose(run.q[:, 0], -offsets)
    # a (2, 3) batch of starts and restitutions of shape (3,)
    q = np.zeros((2, 3, 1)) + 0.5
    v = np.ones((2, 3, 1))
    e = np.array([0.0, 0.5, 1.0])
    run = simulate(q, v, constraints=Plane([-1.0], -1.0, restitution=e), max_events=1)
    assert run.shape == (2, 3) and run.v.shape == (2, 3, 1)
    np.testing.assert_allclose(run.v[..., 0], np.broadcast_to(-e, (2, 3)))


def test_dense_mass_matrix_and_bilateral_rows():
    # two points on a line joined by a rigid rod (bilateral v₁ = v₂) hitting a wall: the
    # pair bounces as one body of twice the mass
    run = simulate(
        [0.0, 0.0],
        [1.0, 1.0],
        mass_matrix=np.diag([1.0, 3.0]),
        bilateral=[[1.0, -1.0]],
        constraints=Plane([-1.0, 0.0], -1.0),
        max_events=1,
    )
    np.testing.assert_allclose(run.v, [-1.0, -1.0])
    assert int(run.events) == 1


def test_flagged_impacts_end_the_system_alone():
    # the second system's jump, −2 v, is beyond the largest float: carom flags it OVERFLOW
    # and that run ends there; the first runs on
    run = simulate(
        [[0.0, 0.0], [0.0, 0.0]],
        [[1.0, 0.0], [1.5e308, 0.0]],
        constraints=[WALL, Plane([1.0, 0.0], -1.0)],
        max_events=4,
        log=True,
    )
    assert run.outcome.tolist() == [Outcome.MAX_EVENTS, Outcome.FLAGGED]
    assert run.events.tolist() == [4, 0]
    flagged = run.log.of(1)
    assert flagged.status.tolist() == [Status.OVERFLOW]
    np.testing.assert_array_equal(run.v[1], [1.5e308, 0.0])  # the state just before it
    assert np.all(run.log.of(0).status == Status.OK)


def test_zeno_with_e_zero_rests_at_once():
    run = simulate(
        [2.0, 1.0],
        [0.0, 3.0],
        acceleration=[-1.0, 0.0],
        constraints=Plane([1.0, 0.0], 0.0, restitution=0.0),
        max_events=100,
    )
    assert run.outcome == Outcome.ZENO and int(run.events) == 1
    assert run.q[0] == 0.0 and run.v[0] == 0.0
    assert run.v[1] == 3.0 and run.q[1] == pytest.approx(1.0 + 3.0 * 2.0)


def test_starts_on_the_boundary_are_allowed():
    # a ball on the floor, thrown up; two balls touching
    run = simulate([0.0], [1.0], acceleration=[-1.0], constraints=Plane([1.0]), t_final=1.0)
    assert run.outcome == Outcome.T_FINAL and int(run.events) == 0
    run = simulate(
        [0.0, 0.0, 1.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
        constraints=Distance([0, 1], [2, 3], radius=1.0),
        max_events=5,
    )
    np.testing.assert_allclose(run.v, [0.0, 0.0, 1.0, 0.0], atol=1e-15)
    assert int(run.events) == 1


def test_gravity_in_a_bowl_finds_quartic_roots():
    # a point thrown inside a circle under gravity: energy kept, never outside
    run = simulate(
        [0.0, 0.0],
        [0.7, 0.3],
        acceleration=[0.0, -1.0],
        constraints=Inside([0, 1], center=0.0, semi_axes=1.0),
        max_events=20_000,
        log="states",
    )
    assert int(run.events) == 20_000
    assert np.all(np.hypot(*run.log.q.T) <= 1 + 1e-12)
    assert abs(float(run.energy_error)) < 1e-12
    # a stadium under gravity too (its pieces' quartics)
    run = simulate(
        [0.0, 0.0],
        [0.7, 0.3],
        acceleration=[0.0, -1.0],
        constraints=Capsule([0, 1], [-1.0, 0.0], [1.0, 0.0], radius=1.0),
        max_events=5_000,
        log="states",
    )
    x = np.clip(run.log.q[:, 0], -1, 1)
    assert np.all(np.hypot(run.log.q[:, 0] - x, run.log.q[:, 1]) <= 1 + 1e-12)
    assert abs(float(run.energy_error)) < 1e-12


def test_empty_batch():
    run = simulate(np.zeros((0, 2)), np.zeros((0, 2)), constraints=WALL, t_final=1.0)
    assert run.shape == (0,) and run.q.shape == (0, 2)


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"t_final": None, "max_events": None}, ValueError, "t_final or max_events"),
        ({"max_events": 0}, ValueError, "max_events"),
        ({"max_events": 1.5}, TypeError, "max_events"),
        ({"constraints": []}, ValueError, "at least one"),
        ({"constraints": ["wall"]}, TypeError, r"constraints\[0\]"),
        ({"q": [2.0, 0.0]}, ValueError, r"system 0 starts outside constraints\[0\]"),
        ({"q": [0.0, np.nan]}, ValueError, "q must be finite"),
        ({"v": [1.0, 0.0, 0.0]}, ValueError, "same last dimension"),
        ({"mass": [1.0, -1.0]}, ValueError, "mass must be positive"),
        ({"mass": [1.0], "mass_matrix": np.eye(2)}, ValueError, "not both"),
        ({"mass_matrix": [[1.0, 0.5], [0.0, 1.0]]}, ValueError, "symmetric"),
        ({"bilateral": [[1.0, 0.0]]}, ValueError, "G v = 0"),
        ({"acceleration": [1.0]}, ValueError, "acceleration"),
        ({"t_final": -1.0}, ValueError, "t_final"),
        ({"log": "yes"}, ValueError, "log"),
        ({"threads": 0}, ValueError, "threads"),
        ({"q": np.zeros((3, 2)), "v": np.zeros((2, 2))}, ValueError, "broadcast"),
    ],
)
def test_bad_input_names_the_argument(kwargs, error, match):
    args = {"q": [0.0, 0.0], "v": [1.0, 0.0], "constraints": WALL, "t_final": 1.0}
    args.update(kwargs)
    q, v = args.pop("q"), args.pop("v")
    with pytest.raises(error, match=match):
        simulate(q, v, **args)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: Distance([0, 1], radius=-1.0), "radius must be positive"),
        (lambda: Distance([0, 1], [1, 2], radius=1.0), "share a coordinate"),
        (lambda: Distance([0, 1], [2], radius=1.0), "as many coordinates"),
        (lambda: Distance([0, 1, 2, 3], radius=1.0), "1 to 3"),
        (lambda: Inside([0], center=0.0, semi_axes=0.0), "positive"),
        (lambda: Plane([0.0, 0.0]), "not be zero"),
        (lambda: Plane([1.0, 0.0], restitution=1.5), r"\[0, 1\]"),
        (lambda: Capsule([0, 1], [0.0, 0.0], [1.0], radius=1.0), "shape"),
    ],
)
def test_bad_constraints(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_a_constraint_is_its_parameters_as_they_are_now():
    # A constraint's table is built once and reused by every run; its parameters are its
    # own read-only copies, and a parameter set anew builds the table again.
    normal = np.array([1.0, 0.0])
    wall = Plane(normal, 0.0)
    normal[0] = -1.0  # the caller's array, not the constraint's
    first = simulate([1.0, 0.0], [-1.0, 0.0], constraints=wall, max_events=1)
    assert first.t == 1.0 and np.array_equal(first.v, [1.0, 0.0])
    with pytest.raises(ValueError, match="read-only"):
        wall.offset[...] = 0.5
    offset = np.array(0.5)
    wall.offset = offset
    offset[...] = 0.25  # again the caller's array, not the constraint's
    moved = simulate([1.0, 0.0], [-1.0, 0.0], constraints=wall, max_events=1)
    assert moved.t == 0.5 and np.array_equal(moved.q, [0.5, 0.0])


def test_out_of_range_coordinates_and_wrong_plane_size():
    with pytest.raises(ValueError, match=r"constraints\[0\].*coordinate 5 out of range"):
        simulate([0.0, 0.0], [1.0, 0.0], constraints=Distance([5], radius=1.0), t_final=1.0)
    with pytest.raises(ValueError, match=r"constraints\[0\].*3 entries"):
        simulate([0.0, 0.0], [1.0, 0.0], constraints=Plane([1.0, 0.0, 0.0]), t_final=1.0)


def test_start_outside_names_the_system():
    q = np.zeros((4, 2))
    q[2] = [3.0, 0.0]
    with pytest.raises(ValueError, match=r"system 2 starts outside constraints\[1\]"):
        simulate(
            q,
            np.zeros((4, 2)) + [1.0, 0.0],
            constraints=[Plane([1.0, 0.0], -5.0), Inside([0, 1], center=0.0, semi_axes=2.0)],
            t_final=1.0,
        )
