"""The direct path of ``carom.impact``: a call whose arrays the core reads as they are (one
dtype, C-contiguous, each per impact of a 1-D batch or shared) goes straight to the core.
It must be taken when it can be, and give exactly what the general path (``prepare`` and
the flattened entry points) gives — same bits, same types, same shapes — on benign and on
nasty impacts; every other call must go the general way, with its errors."""

from __future__ import annotations

import itertools

import carom
import numpy as np
import pytest
from carom import _core, stress
from carom._inputs import OPTIONAL_OUTPUTS, check_outputs
from conftest import RESULT_FIELDS, assert_bits_equal, random_scene


def general(**kw):
    """``carom.impact(**kw)`` through the general path (the direct one switched off)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(_core, "impact_direct", lambda *args: None)
        return carom.impact(**kw)


def direct(v, normal, mass=None, mass_matrix=None, bilateral=None, restitution=1.0, **opt):
    """What the direct path returns for these arguments (None: not taken)."""
    return _core.impact_direct(
        v,
        normal,
        mass,
        mass_matrix,
        bilateral,
        restitution,
        opt.get("method", "auto"),
        opt.get("precision", "working"),
        opt.get("threads"),
        opt.get("admissible_tol"),
        check_outputs(opt.get("outputs")),
        opt.get("out"),
    )


def assert_same_call(kw, taken=True, **opt):
    """``carom.impact(**kw, **opt)`` takes the direct path iff ``taken``, and its result is
    the general path's, field by field: same Python types, shapes, dtypes and bits."""
    assert (direct(**kw, **opt) is not None) == taken
    got = carom.impact(**kw, **opt)
    want = general(**kw, **opt)
    for f in RESULT_FIELDS:
        a, b = getattr(got, f), getattr(want, f)
        assert type(a) is type(b), f"{f}: {type(a).__name__} != {type(b).__name__}"
        assert_bits_equal(a, b, f)
    return got


def _share(kw, names):
    """``kw`` with the operands in ``names`` replaced by their first impact's (shared)."""
    out = dict(kw)
    for name in names:
        a = out.get(name)
        if name == "restitution" and isinstance(a, np.ndarray) and a.ndim == 1:
            out[name] = np.array(a[0])  # 0-d, of the array's dtype
        elif isinstance(a, np.ndarray) and a.ndim > 1:
            out[name] = np.ascontiguousarray(a[0])
    return out


def _kw(scene):
    kw = {"v": scene.v, "normal": scene.normal, **scene.kwargs()}
    return {key: a for key, a in kw.items() if a is not None}


OPERANDS = ("v", "normal", "mass", "mass_matrix", "bilateral", "restitution")


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("dense", [False, True])
@pytest.mark.parametrize("k", [0, 1, 3])
def test_every_mix_of_shared_and_per_impact_operands(rng, dtype, dense, k):
    s = random_scene(rng, (7,), m=6, k=k, dense=dense)
    kw = {key: np.asarray(a, dtype) for key, a in _kw(s).items()}
    present = [name for name in OPERANDS if name in kw]
    for r in range(len(present) + 1):
        for names in itertools.combinations(present, r):
            got = assert_same_call(_share(kw, names))
            if set(names) == set(present):  # everything shared: one impact
                assert isinstance(got.status, carom.Status)
                for f in ("mu", "energy_error", "cond"):  # NumPy scalars of the dtype
                    assert type(getattr(got, f)) is np.dtype(dtype).type, f
            else:
                assert got.v.shape == (7, 6) and got.lam.shape == (7, k)


@pytest.mark.parametrize("shape", [(2, 3), (1, 4, 2), (3, 1)])
@pytest.mark.parametrize("dense", [False, True])
def test_batches_of_several_dimensions(rng, shape, dense):
    s = random_scene(rng, shape, m=4, k=2, dense=dense)
    kw = _kw(s)
    for names in [(), ("normal",), ("v", "bilateral"), ("mass", "mass_matrix", "restitution")]:
        shared = dict(kw)
        for name in names:
            if name in kw:
                core = 1 if name in ("v", "normal", "mass") else (0 if name == "restitution" else 2)
                a = np.asarray(kw[name])
                shared[name] = np.array(a.reshape((-1,) + a.shape[a.ndim - core :])[0])
        got = assert_same_call(shared)
        assert got.v.shape == shape + (4,) and got.mu.shape == shape
    assert_same_map(kw)


@pytest.mark.parametrize("name", sorted(stress.CASES))
@pytest.mark.parametrize("method", ["auto", "reflect", "schur", "kkt"])
def test_nasty_impacts_match_the_general_path(name, method):
    case = stress.make(name, seed=3, size=24)
    assert_same_call(case.inputs, method=method)
    assert_same_call(case.inputs, method="reflect", precision="extended")
    # one impact alone, 1-D arrays
    one = {
        key: (a[0] if isinstance(a, np.ndarray) and a.ndim else a) for key, a in case.inputs.items()
    }
    assert_same_call(one, method=method)
    # an update in place (out.v is v) on the direct path: read from a copy, as the
    # general path does — impacts handed back to the per-impact path read v again
    ref = general(**case.inputs, method=method)
    v = case.inputs["v"].copy()
    out = _out_like(ref)._replace(v=v)
    assert direct(**{**case.inputs, "v": v}, out=out, method=method) is not None
    for f in RESULT_FIELDS:
        assert_bits_equal(getattr(out, f), getattr(ref, f), f"in place: {f}")


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_flagged_impacts_in_a_batch(rng, dtype):
    s = random_scene(rng, (6,), m=5, k=2, dense=False, restitution=1.0)
    kw = {key: np.array(a, dtype) for key, a in _kw(s).items()}
    kw["v"][1, 0] = np.nan  # NONFINITE
    kw["mass"][2, 3] = 0.0  # BAD_MASS
    kw["normal"][3] = 0.0  # DEGENERATE
    kw["bilateral"][4, 1] = kw["bilateral"][4, 0]  # DEPENDENT
    kw["v"][5] = -kw["v"][5]  # separating
    got = assert_same_call(kw)
    assert len(set(got.status[:5].tolist())) >= 4


@pytest.mark.parametrize(
    "e",
    [1.0, 0.0, 0.5, 1, 0, np.float64(0.3), np.array(0.7), "per-impact"],
    ids=["1.0", "0.0", "0.5", "int1", "int0", "np.float64", "0-d", "per-impact"],
)
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_restitution_forms(rng, e, dtype):
    s = random_scene(rng, (5,), m=4, k=1, dense=True)
    kw = {key: np.asarray(a, dtype) for key, a in _kw(s).items() if key != "restitution"}
    if isinstance(e, str):
        e = rng.uniform(0, 1, 5).astype(dtype)
    elif isinstance(e, np.ndarray):
        e = e.astype(dtype)
    assert_same_call({**kw, "restitution": e})
    assert_same_call({**_share(kw, ["v", "normal", "mass_matrix", "bilateral"]), "restitution": e})


@pytest.mark.parametrize("shared", [False, True])
def test_bilateral_without_rows(rng, shared):
    s = random_scene(rng, (6,), m=4, k=0, dense=True)
    kw = _kw(s)
    got = assert_same_call({**kw, "bilateral": np.zeros((0, 4) if shared else (6, 0, 4))})
    assert got.lam.shape == (6, 0)
    for f in RESULT_FIELDS:
        assert_bits_equal(getattr(got, f), getattr(carom.impact(**kw), f), f)


@pytest.mark.parametrize("threads", [None, 1, 2])
def test_threads_and_a_large_batch(rng, threads):
    s = random_scene(rng, (4099,), m=6, k=1, dense=False)
    got = assert_same_call(_kw(s), threads=threads)
    one = carom.impact(**_kw(s), threads=1)
    for f in RESULT_FIELDS:
        assert_bits_equal(getattr(got, f), getattr(one, f), f)


def _nest(a, seq):
    """``a`` as nested ``seq`` (list or tuple) of Python numbers."""
    if np.ndim(a) == 0:
        return float(a)
    return seq(_nest(x, seq) for x in a)


def assert_same_as_arrays(kw, arrays, **opt):
    """``carom.impact(**kw)`` goes direct, as the general path, with the bits of
    ``carom.impact(**arrays)``: same types (NumPy scalars of the dtype for one impact)."""
    got = assert_same_call(kw, **opt)
    want = carom.impact(**arrays, **opt)
    for f in RESULT_FIELDS:
        a, b = getattr(got, f), getattr(want, f)
        assert type(a) is type(b), f"{f}: {type(a).__name__} != {type(b).__name__}"
        assert_bits_equal(a, b, f)
    return got


@pytest.mark.parametrize("seq", [list, tuple])
@pytest.mark.parametrize("dense", [False, True], ids=["mass", "mass_matrix"])
@pytest.mark.parametrize("k", [0, 2])
@pytest.mark.parametrize("batch", [(), (3,), (2, 3)], ids=["one", "batch", "2-D batch"])
def test_lists_and_tuples_go_direct_with_the_bits_of_arrays(rng, seq, dense, k, batch):
    s = random_scene(rng, batch, m=4, k=k, dense=dense)
    kw = _kw(s)
    listed = {key: _nest(a, seq) for key, a in kw.items()}
    got = assert_same_as_arrays(listed, kw)
    assert got.v.dtype == np.float64 and got.v.shape == batch + (4,)
    # some operands as lists, the others as arrays; integers in a list
    for name in kw:
        assert_same_as_arrays({**kw, name: listed[name]}, kw)
    ints = {**kw, "normal": np.round(4 * kw["normal"]) + 0.0}  # no -0: ints have none
    assert_same_as_arrays({**ints, "normal": _nest(ints["normal"], seq)}, ints)
    assert_same_as_arrays({**ints, "normal": ints["normal"].astype(int).tolist()}, ints)
    assert_same_map({key: a for key, a in listed.items() if key != "v"})


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize(
    "e",
    [0.5, 1, np.float64(0.25), np.float32(0.3), np.int64(1), np.uint8(0), "list", "tuple"],
    ids=["float", "int", "np.float64", "np.float32", "np.int64", "np.uint8", "list", "tuple"],
)
def test_scalar_and_listed_restitution_go_direct(rng, dtype, e):
    s = random_scene(rng, (5,), m=4, k=1, dense=False)
    kw = {key: np.asarray(a, dtype) for key, a in _kw(s).items() if key != "restitution"}
    if isinstance(e, str):
        values = rng.uniform(0, 1, 5)
        e, arr = (list if e == "list" else tuple)(values.tolist()), values.astype(dtype)
    else:
        arr = np.full(5, np.float64(e), dtype)
    assert_same_as_arrays({**kw, "restitution": e}, {**kw, "restitution": arr})
    one = {key: a[0] for key, a in kw.items()}
    if isinstance(e, (list, tuple)):
        e = e[0]
    assert_same_as_arrays({**one, "restitution": e}, {**one, "restitution": arr[0]})


def _general_only(rng):
    """Calls the direct path must leave to the general one (name, kwargs)."""
    s = random_scene(rng, (4,), m=5, k=2, dense=False)
    kw = _kw(s)
    f32 = {key: np.asarray(a, np.float32) for key, a in kw.items()}
    yield "mixed dtypes", {**kw, "normal": f32["normal"]}
    yield "float32 restitution with float64", {**kw, "restitution": f32["restitution"]}
    yield (
        "Fortran mass_matrix",
        {
            **{key: a for key, a in kw.items() if key != "mass"},
            "mass_matrix": np.asfortranarray(np.broadcast_to(np.eye(5), (4, 5, 5)) * 2.0),
        },
    )
    yield "a column view", {**kw, "v": np.hstack([kw["v"], kw["v"]])[:, :5]}
    yield "restitution broadcast from (1,)", {**kw, "restitution": kw["restitution"][:1]}
    yield "(1, m) against (N, m)", {**kw, "v": kw["v"][:1]}
    yield "five batch dimensions", {key: a[None, None, None, None] for key, a in kw.items()}
    yield "batches that broadcast", {**kw, "v": kw["v"][:, None], "normal": kw["normal"][None]}
    yield "lists with float32 arrays", {**f32, "v": kw["v"].tolist()}
    yield "lists of float32 scalars", {**kw, "v": list(f32["v"][0]), "normal": f32["normal"][0]}
    yield "lists of bools", {**kw, "mass": (kw["mass"] > 0).tolist()}
    yield "a list of arrays", {**kw, "v": list(kw["v"])}
    yield "an int beyond int64", {**kw, "v": [[2**63, 0, 0, 0, 0]] * 4}
    yield "integers", {**kw, "v": np.zeros((4, 5), np.int64)}
    yield "bool restitution", {**kw, "restitution": True}
    yield "float16 restitution", {**kw, "restitution": np.float16(0.5)}
    yield "empty batch", {key: a[:0] for key, a in kw.items()}
    one = {key: a[0] for key, a in kw.items() if key != "bilateral"}
    yield "batch only in an empty bilateral", {**one, "bilateral": np.zeros((3, 0, 5))}
    yield "empty bilateral against another batch", {**kw, "bilateral": np.zeros((1, 0, 5))}


def test_other_layouts_take_the_general_path(rng):
    for what, kw in _general_only(rng):
        assert direct(**kw) is None, what
        got = carom.impact(**kw)
        want = general(**kw)
        for f in RESULT_FIELDS:
            assert_bits_equal(getattr(got, f), getattr(want, f), f"{what}: {f}")


@pytest.mark.parametrize(
    "change, opt",
    [
        ({"restitution": 1.5}, {}),
        ({"restitution": -0.0 - 1e-300}, {}),
        ({"restitution": float("nan")}, {}),
        ({"restitution": "nan-array"}, {}),
        ({}, {"method": "nope"}),
        ({}, {"precision": "quad"}),
        ({}, {"method": "schur", "precision": "extended"}),
        ({"mass": "both"}, {}),
        ({"mass": None}, {}),
        ({"normal": "short"}, {}),
        ({"bilateral": "too many rows"}, {}),
        ({}, {"threads": 0}),
    ],
)
def test_bad_calls_raise_the_general_errors(rng, change, opt):
    s = random_scene(rng, (3,), m=4, k=1, dense=False)
    kw = _kw(s)
    for key, val in change.items():
        if val == "nan-array":
            val = np.array([0.5, np.nan, 0.5])
        elif val == "both":
            kw["mass_matrix"] = np.broadcast_to(np.eye(4), (3, 4, 4)).copy()
            continue
        elif val == "short":
            val = kw["normal"][:, :3].copy()
        elif val == "too many rows":
            val = np.ones((3, 4, 4))
        kw[key] = val
    kw = {key: a for key, a in kw.items() if a is not None}
    if "threads" not in opt:
        assert direct(**kw, **opt) is None
    with pytest.raises(ValueError) as want:
        general(**kw, **opt)
    with pytest.raises(ValueError) as got:
        carom.impact(**kw, **opt)
    assert str(got.value) == str(want.value)


def test_inputs_stay_untouched_and_outputs_are_fresh(rng):
    s = random_scene(rng, (9,), m=6, k=2, dense=True)
    kw = _kw(s)
    before = {key: np.array(a, copy=True) for key, a in kw.items()}
    r1 = carom.impact(**kw)
    r2 = carom.impact(**kw)
    for key, a in kw.items():
        assert_bits_equal(a, before[key], key)
    for f in ("v", "dv", "mu", "lam", "status", "energy_error", "cond"):
        a, b = getattr(r1, f), getattr(r2, f)
        assert not np.shares_memory(a, b), f
        assert a.flags.writeable and a.flags.c_contiguous, f
    assert not any(np.shares_memory(r1.v, a) for a in kw.values() if isinstance(a, np.ndarray))


@pytest.mark.parametrize("outputs", [None, (), ("dv",), ("lam", "cond"), OPTIONAL_OUTPUTS])
@pytest.mark.parametrize("tol", [None, 0.0, 1e-3])
def test_outputs_and_admissible_tol(rng, outputs, tol):
    s = random_scene(rng, (6,), m=5, k=2, dense=True)
    kw = _kw(s)
    kw["v"] = kw["v"] + 1e-4 * rng.standard_normal(kw["v"].shape)  # some inadmissible
    got = assert_same_call(kw, outputs=outputs, admissible_tol=tol)
    for name in OPTIONAL_OUTPUTS:
        assert (getattr(got, name) is None) == (outputs is not None and name not in outputs)
    one = {key: a[0] for key, a in kw.items()}
    assert_same_call(one, outputs=outputs, admissible_tol=tol)


def _out_like(result, drop=()):
    """Fresh arrays of the shapes and dtypes of ``result``, garbage-filled; ``drop``: None."""
    fields = {}
    for f in RESULT_FIELDS:
        a = np.asarray(getattr(result, f))  # for one impact a Python number, a Status
        status = f == "status"
        fill = np.full(a.shape, 7 if status else np.nan, np.uint8 if status else result.v.dtype)
        fields[f] = None if f in drop else fill
    return carom.Impact(**fields)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("batch", [(), (9,)])
@pytest.mark.parametrize("drop", [(), ("dv", "cond"), ("lam", "energy_error")])
def test_out_arrays_are_written_in_place(rng, dtype, batch, drop):
    s = random_scene(rng, batch, m=5, k=2, dense=False)
    kw = {key: np.asarray(a, dtype) for key, a in _kw(s).items()}
    ref = general(**kw)
    out = _out_like(ref, drop)
    assert direct(**kw, out=out) is not None
    out = _out_like(ref, drop)  # the call above wrote it already
    got = carom.impact(**kw, out=out)
    for f in RESULT_FIELDS:
        if f in drop:
            assert getattr(got, f) is None
            continue
        assert getattr(got, f) is getattr(out, f), f
        want = np.asarray(getattr(ref, f), getattr(out, f).dtype)  # a Status, for one
        assert_bits_equal(getattr(got, f), want, f)


def test_out_that_overlaps(rng):
    s = random_scene(rng, (8,), m=5, k=1, dense=False)
    kw = _kw(s)
    ref = general(**kw)
    # an update in place: out.v is v, and out.mu is the restitution (read from copies)
    for name in ("v", "restitution"):
        field = "v" if name == "v" else "mu"
        for call in (direct, carom.impact):
            args = {key: np.array(a, copy=True) for key, a in kw.items()}
            out = _out_like(ref)._replace(**{field: args[name]})
            assert call(**args, out=out) is not None
            for f in RESULT_FIELDS:
                assert_bits_equal(getattr(out, f), getattr(ref, f), f"{name} in place: {f}")
    # outputs that share memory raise, as on the general path
    out = _out_like(ref)
    out = out._replace(cond=out.energy_error)
    assert direct(**kw, out=out) is None
    with pytest.raises(ValueError, match="overlap"):
        carom.impact(**kw, out=out)
    # a wrong shape or dtype or layout: the general path's error
    for bad, error in (
        (out._replace(cond=None, mu=np.zeros(7)), ValueError),
        (_out_like(ref)._replace(status=np.zeros(8, np.int64)), TypeError),
        (_out_like(ref)._replace(v=np.zeros((5, 8)).T), ValueError),
    ):
        assert direct(**kw, out=bad) is None
        with pytest.raises(error, match="out"):
            carom.impact(**kw, out=bad)


@pytest.mark.parametrize(
    "opt, taken",
    [
        ({"threads": 2}, True),
        ({"threads": np.int64(2)}, True),
        ({"threads": np.uint8(1)}, True),
        ({"admissible_tol": 1e-3}, True),
        ({"admissible_tol": np.float64(1e-3)}, True),
        ({"admissible_tol": np.float32(1e-3)}, True),
        ({"admissible_tol": 0}, True),
        ({"admissible_tol": np.int64(0)}, True),
        ({"admissible_tol": np.float16(1e-3)}, False),
        ({"method": np.str_("reflect")}, True),
        ({"precision": "extended"}, True),
    ],
)
def test_option_forms(rng, opt, taken):
    """Python and NumPy numbers go direct; other forms the general path accepts go that way."""
    s = random_scene(rng, (5,), m=4, k=1, dense=True)
    assert_same_call(_kw(s), taken=taken, **opt)


@pytest.mark.parametrize(
    "opt",
    [
        {"threads": True},
        {"threads": np.bool_(True)},
        {"threads": -1},
        {"threads": np.int64(0)},
        {"threads": 2.0},
        {"admissible_tol": -1.0},
        {"admissible_tol": np.float32(np.nan)},
        {"admissible_tol": True},
        {"admissible_tol": [1e-3]},
        {"admissible_tol": 10**400},
    ],
)
def test_bad_options_raise_the_general_errors(rng, opt):
    s = random_scene(rng, (5,), m=4, k=1, dense=True)
    assert direct(**_kw(s), **opt) is None
    with pytest.raises((TypeError, ValueError)) as want:
        general(**_kw(s), **opt)
    with pytest.raises((TypeError, ValueError)) as got:
        carom.impact(**_kw(s), **opt)
    assert type(got.value) is type(want.value)
    assert str(got.value) == str(want.value)


# ---------------------------------------------------------------------------------------
# impact_map


def general_map(**kw):
    """``carom.impact_map(**kw)`` through the general path (the direct one switched off)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(_core, "impact_map_direct", lambda *args: None)
        return carom.impact_map(**kw)


def map_direct(normal, mass=None, mass_matrix=None, bilateral=None, restitution=1.0, **opt):
    return _core.impact_map_direct(
        normal, mass, mass_matrix, bilateral, restitution, opt.get("threads")
    )


def assert_same_map(kw, taken=True):
    kw = {key: a for key, a in kw.items() if key != "v"}
    assert (map_direct(**kw) is not None) == taken
    got, want = carom.impact_map(**kw, return_status=True), general_map(**kw, return_status=True)
    for a, b in zip(got, want, strict=True):
        assert type(a) is type(b)
        assert_bits_equal(a, b, "impact_map")
    if np.any(want[1]):  # flagged: both raise, with the same message
        with pytest.raises(ValueError) as e1:
            carom.impact_map(**kw)
        with pytest.raises(ValueError) as e2:
            general_map(**kw)
        assert str(e1.value) == str(e2.value)
    else:
        assert_bits_equal(carom.impact_map(**kw), want[0], "impact_map")


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("dense", [False, True])
@pytest.mark.parametrize("k", [0, 2])
def test_impact_map_matches_the_general_path(rng, dtype, dense, k):
    s = random_scene(rng, (5,), m=4, k=k, dense=dense)
    kw = {key: np.asarray(a, dtype) for key, a in _kw(s).items() if key != "v"}
    present = [name for name in OPERANDS if name in kw]
    for r in range(len(present) + 1):
        for names in itertools.combinations(present, r):
            assert_same_map(_share(kw, names))
    assert_same_map({**kw, "restitution": 0.5})


def test_impact_map_flagged_and_bad_calls(rng):
    s = random_scene(rng, (4,), m=4, k=1, dense=False)
    kw = {key: a for key, a in _kw(s).items() if key != "v"}
    kw["normal"] = kw["normal"].copy()
    kw["normal"][2] = 0.0  # DEGENERATE
    assert_same_map(kw)
    for call in (carom.impact_map, general_map):
        with pytest.raises(ValueError, match=r"index \(2,\) is DEGENERATE"):
            call(**kw)
    # not direct: a Fortran array, lists, a broadcast restitution, bad values
    assert_same_map({**kw, "normal": np.asfortranarray(kw["normal"])}, taken=False)
    assert_same_map({key: a[None] for key, a in kw.items()})  # a 2-D batch: direct too
    assert_same_map({key: np.asarray(a).tolist() for key, a in kw.items()})  # lists: direct
    assert_same_map({**kw, "restitution": kw["restitution"][:1]}, taken=False)
    for bad in ({"restitution": 2.0}, {"mass": None}, {"threads": 0}):
        args = {key: a for key, a in {**kw, **bad}.items() if a is not None}
        assert map_direct(**args) is None
        with pytest.raises(ValueError) as want:
            general_map(**args)
        with pytest.raises(ValueError) as got:
            carom.impact_map(**args)
        assert str(got.value) == str(want.value)
