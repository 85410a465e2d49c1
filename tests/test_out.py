"""``out=``: writing a batch into the caller's arrays, reused across calls."""

import carom
import numpy as np
import pytest
from conftest import random_scene

FIELDS = ("v", "dv", "mu", "lam", "status", "energy_error", "cond")


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize(("k", "dense"), [(0, False), (1, False), (2, True)])
def test_out_reuses_arrays_and_gives_the_same_bits(rng, dtype, k, dense):
    s = random_scene(rng, (40,), m=5, k=k, dense=dense)
    kw = {name: np.asarray(a, dtype) for name, a in s.kwargs().items()}
    v, n = s.v.astype(dtype), s.normal.astype(dtype)
    fresh = carom.impact(v, n, **kw)
    buf = carom.impact(v[::-1].copy(), n[::-1].copy(), **kw)  # other values, same shapes
    r = carom.impact(v, n, out=buf, **kw)
    for name in FIELDS:
        assert getattr(r, name) is getattr(buf, name), name
        np.testing.assert_array_equal(getattr(r, name), getattr(fresh, name), err_msg=name)


def test_out_fields_left_none_are_not_computed(rng):
    s = random_scene(rng, (30,), m=4, k=1, dense=False)
    full = carom.impact(s.v, s.normal, **s.kwargs())
    buf = full._replace(v=np.zeros_like(full.v), dv=None, lam=None, energy_error=None)
    r = carom.impact(s.v, s.normal, out=buf, **s.kwargs())
    assert r.dv is None and r.lam is None and r.energy_error is None
    np.testing.assert_array_equal(r.v, full.v)
    np.testing.assert_array_equal(r.cond, full.cond)


def test_out_follows_broadcast_batch_shapes(rng):
    s = random_scene(rng, (6,), m=3, k=0, dense=True)
    m0 = s.mass_matrix[0]
    v = np.broadcast_to(s.v, (2, 6, 3)).copy()
    n = s.normal[None]  # (1, 6, 3): broadcasts against v
    fresh = carom.impact(v, n, mass_matrix=m0)
    buf = carom.impact(v, n, mass_matrix=m0)
    r = carom.impact(v, n, mass_matrix=m0, out=buf)
    np.testing.assert_array_equal(r.v, fresh.v)
    assert r.v.shape == (2, 6, 3)


@pytest.mark.parametrize(
    ("field", "bad", "error"),
    [
        ("v", lambda a: a[:, :-1].copy(), ValueError),  # wrong shape
        ("dv", lambda a: a.astype(np.float32), TypeError),  # wrong dtype
        ("mu", lambda a: np.stack([a, a], 1)[:, 0], ValueError),  # strided: not contiguous
        ("status", lambda a: a.astype(np.int64), TypeError),
        ("lam", lambda a: np.broadcast_to(a[:1], a.shape), ValueError),  # read-only view
        ("cond", lambda a: a.tolist(), TypeError),  # not an array
    ],
)
def test_bad_out_arrays_are_named(rng, field, bad, error):
    s = random_scene(rng, (10,), m=4, k=1, dense=False)
    buf = carom.impact(s.v, s.normal, **s.kwargs())
    buf = buf._replace(**{field: bad(getattr(buf, field))})
    with pytest.raises(error, match=f"out.{field}"):
        carom.impact(s.v, s.normal, out=buf, **s.kwargs())


def test_out_must_be_an_impact_with_the_required_arrays(rng):
    s = random_scene(rng, (4,), m=3, k=0, dense=False)
    buf = carom.impact(s.v, s.normal, **s.kwargs())
    with pytest.raises(TypeError, match="out must be a carom.Impact"):
        carom.impact(s.v, s.normal, out=dict(buf._asdict()), **s.kwargs())
    with pytest.raises(ValueError, match="out.mu is required"):
        carom.impact(s.v, s.normal, out=buf._replace(mu=None), **s.kwargs())


@pytest.mark.parametrize(("k", "dense"), [(0, False), (1, False), (2, True)])
def test_out_v_may_be_v_itself_an_update_in_place(rng, k, dense):
    s = random_scene(rng, (50,), m=5, k=k, dense=dense)
    fresh = carom.impact(s.v, s.normal, **s.kwargs())
    v = s.v.copy()
    buf = fresh._replace(v=v, dv=np.empty_like(v), mu=np.empty_like(fresh.mu))
    r = carom.impact(v, s.normal, out=buf, **s.kwargs())
    assert r.v is v
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(r, name), getattr(fresh, name), err_msg=name)


def test_an_output_over_another_input_reads_that_input_first(rng):
    s = random_scene(rng, (30,), m=4, k=0, dense=False)
    fresh = carom.impact(s.v, s.normal, **s.kwargs())
    n = s.normal.copy()
    r = carom.impact(s.v, n, out=fresh._replace(dv=n), **s.kwargs())
    np.testing.assert_array_equal(r.dv, carom.impact(s.v, s.normal, **s.kwargs()).dv)


def test_outputs_that_overlap_each_other_are_named(rng):
    s = random_scene(rng, (10,), m=4, k=0, dense=False)
    buf = carom.impact(s.v, s.normal, **s.kwargs())
    with pytest.raises(ValueError, match=r"out\.dv and out\.v overlap"):
        carom.impact(s.v, s.normal, out=buf._replace(dv=buf.v), **s.kwargs())


def test_overlap_test_is_numpys_may_share_memory():
    """The core's one-call overlap test (`_core.overlapping`, used by `out=`) against
    np.may_share_memory on views of one buffer: slices, steps, reversed and transposed
    views, broadcasts (stride 0), empty and one-entry arrays, and separate arrays."""
    from carom import _core

    base = np.arange(240.0).reshape(12, 20)
    raw = np.zeros(64, np.uint8)
    views = [
        base,
        base[:3],
        base[3:6],
        base[5:, 2:7],
        base[:, ::-1],
        base[::-2, 1],
        base[::3, ::4],
        base.T,
        base[6:, 19],
        base[11, :],
        base[11, 5:5],
        base[:0],
        base[2, 3:4],
        np.broadcast_to(base[7, 4], (5, 3)),
        np.broadcast_to(base[0], (4, 20)),
        base.reshape(-1)[17:60:7],
        np.zeros(5),
        np.zeros((3, 0)),
        raw[1:33].view(np.float64),
        raw[8:16].view(np.float64),
        raw.view(np.uint16)[20:],
    ]
    got = set(_core.overlapping(views))
    want = {
        (i, j)
        for j in range(len(views))
        for i in range(j)
        if np.may_share_memory(views[i], views[j])
    }
    assert got == want
    assert len(want) > 40 and len(want) < len(views) * (len(views) - 1) // 2
    pairs = _core.overlapping(views)
    assert pairs == sorted(pairs, key=lambda p: (p[1], p[0]))
