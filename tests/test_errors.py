"""Every error of a call that is wrong as a whole — TypeError for an argument of the wrong
type, ValueError for a wrong value — and the message names the argument. Each is tried on
one impact and on a batch, on the direct path (arrays the core reads as they are), the
general path and the NumPy reference: the same exception, with the same message."""

from __future__ import annotations

import carom
import numpy as np
import pytest
from carom import _core, reference

M = 4


def _good(form, batch):
    """A valid call: (v, normal, kwargs)."""
    b = (3,) if batch else ()
    rng = np.random.default_rng(0)
    v = np.zeros(b + (M,))
    v[..., 2] = 1.0  # G v = 0 for the bilateral row below
    n = np.zeros(b + (M,))
    n[..., 2] = -1.0
    kw = {"bilateral": np.broadcast_to([[1.0, 0.5, 0.0, 0.0]], b + (1, M)).copy()}
    if form == "diag":
        kw["mass"] = rng.uniform(1, 2, b + (M,))
    else:
        kw["mass_matrix"] = np.broadcast_to(np.diag([1.0, 2.0, 3.0, 4.0]), b + (M, M)).copy()
    return v, n, kw


BATCH = pytest.mark.parametrize("batch", [False, True], ids=["single", "batch"])
SOLVERS = pytest.mark.parametrize("solve", [carom.impact, reference.impact], ids=["carom", "ref"])


@BATCH
@SOLVERS
def test_good_calls_pass(solve, batch):
    for form in ("diag", "dense"):
        v, n, kw = _good(form, batch)
        r = solve(v, n, **kw)
        assert np.all(np.asarray(r.status) == carom.Status.OK)


@BATCH
@SOLVERS
def test_mass_and_mass_matrix_exactly_one(solve, batch):
    v, n, kw = _good("diag", batch)
    with pytest.raises(ValueError, match="mass_matrix.*both|both"):
        solve(v, n, mass_matrix=np.broadcast_to(np.eye(M), v.shape + (M,)), **kw)
    kw.pop("mass")
    with pytest.raises(ValueError, match="exactly one of mass.*neither"):
        solve(v, n, **kw)


@BATCH
@SOLVERS
@pytest.mark.parametrize(
    ("what", "change"),
    [
        ("v", lambda v, n, kw: (np.concatenate([v, v[..., :1]], -1), n, kw)),
        ("mass", lambda v, n, kw: (v, n, {**kw, "mass": np.ones(v.shape[:-1] + (M + 1,))})),
        (
            "mass_matrix",
            lambda v, n, kw: (
                v,
                n,
                {
                    "bilateral": kw["bilateral"],
                    "mass_matrix": np.broadcast_to(np.eye(M + 1), v.shape[:-1] + (M + 1, M + 1)),
                },
            ),
        ),
        ("bilateral", lambda v, n, kw: (v, n, {**kw, "bilateral": np.ones((1, M - 1))})),
    ],
)
def test_mismatched_m(solve, batch, what, change):
    form = "dense" if what == "mass_matrix" else "diag"
    v, n, kw = change(*_good(form, batch))
    with pytest.raises(ValueError, match=what):
        solve(v, n, **kw)


@BATCH
@SOLVERS
def test_wrong_ranks(solve, batch):
    v, n, kw = _good("diag", batch)
    with pytest.raises(ValueError, match="normal"):
        solve(v, np.float64(-1.0), **kw)
    with pytest.raises(ValueError, match="^v "):
        solve(np.float64(1.0), n, **kw)
    with pytest.raises(ValueError, match="mass"):
        solve(v, n, mass=np.float64(1.0), bilateral=kw["bilateral"])
    with pytest.raises(ValueError, match="mass_matrix"):
        solve(v, n, mass_matrix=np.ones(M), bilateral=kw["bilateral"])
    with pytest.raises(ValueError, match="bilateral"):
        solve(v, n, mass=kw["mass"], bilateral=np.array([1.0, 0.5, 0.0, 0.0]))
    with pytest.raises(ValueError, match="normal"):
        solve(np.zeros(v.shape[:-1] + (0,)), np.zeros(v.shape[:-1] + (0,)), mass=np.ones(0))


@BATCH
@SOLVERS
def test_non_square_mass_matrix(solve, batch):
    v, n, kw = _good("dense", batch)
    kw["mass_matrix"] = np.ones(v.shape[:-1] + (M, M + 1))
    with pytest.raises(ValueError, match="mass_matrix"):
        solve(v, n, **kw)
    kw["mass_matrix"] = np.ones(v.shape[:-1] + (M + 1, M))
    with pytest.raises(ValueError, match="mass_matrix"):
        solve(v, n, **kw)


@BATCH
@SOLVERS
@pytest.mark.parametrize("k", [M, M + 1])
def test_too_many_bilateral_rows(solve, batch, k):
    v, n, kw = _good("diag", batch)
    kw["bilateral"] = np.eye(k, M)
    with pytest.raises(ValueError, match="bilateral"):
        solve(v, n, **kw)


@BATCH
@SOLVERS
@pytest.mark.parametrize("e", [-0.1, 1.0 + 1e-12, np.nan, np.inf, -np.inf, [0.5, 1.5, 0.2]])
def test_restitution_outside_unit_interval(solve, batch, e):
    v, n, kw = _good("diag", batch)
    if np.ndim(e) and not batch:
        e = np.array(e)[:, None][1]  # one bad value, 1-element array
    with pytest.raises(ValueError, match="restitution"):
        solve(v, n, restitution=e, **kw)


@SOLVERS
def test_restitution_bounds_are_allowed(solve):
    v, n, kw = _good("diag", True)
    for e in (0.0, 1.0, np.array([0.0, 1.0, 0.5]), np.float32(1.0), 1, 0, [1.0, 0.0, 0.0]):
        r = solve(v, n, restitution=e, **kw)
        assert np.all(r.status == carom.Status.OK), e
        # the restitution law n·v⁺ = −e n·v, with the e given (v and n are exact here)
        nv, nv_after = np.sum(n * v, -1), np.sum(n * r.v, -1)
        np.testing.assert_allclose(nv_after, -np.broadcast_to(e, nv.shape) * nv, atol=1e-15)
        if np.all(np.asarray(e) == 1):
            np.testing.assert_allclose(r.energy_error, 0.0, atol=1e-15)


@BATCH
@SOLVERS
def test_bad_restitution_is_named_with_its_index_and_value(solve, batch):
    v, n, kw = _good("diag", batch)
    e = np.array([0.5, 1.5, -1.0]) if batch else np.array(1.5)
    where = r" at index \(1,\)" if batch else ""
    with pytest.raises(ValueError, match=rf"restitution must lie in \[0, 1\], got 1\.5{where}$"):
        solve(v, n, restitution=e, **kw)
    if batch:
        with pytest.raises(ValueError, match=r"got nan at index \(1, 0\)$"):
            solve(v[None], n, restitution=np.array([[0.5, 0.5, 0.5], [np.nan, 2, 0]]), **kw)


@BATCH
@SOLVERS
def test_a_matrix_passed_as_mass_hints_at_mass_matrix(solve, batch):
    v, n, kw = _good("dense", batch)
    kw["mass"] = kw.pop("mass_matrix")
    hint = r"mass is the diagonal \(\.\.\., m\); for a full matrix pass mass_matrix=$"
    if batch:  # (3, 4, 4) against (3, 4): the batch dimensions do not broadcast
        with pytest.raises(ValueError, match="broadcast.*" + hint):
            solve(v, n, **kw)
    # a matrix of another size: the last dimensions do not agree
    kw["mass"] = np.eye(M + 1)
    with pytest.raises(ValueError, match="last dimensions.*" + hint):
        solve(v, n, **kw)


@SOLVERS
def test_batch_dims_that_do_not_broadcast(solve):
    v, n, kw = _good("diag", True)  # batch (3,)
    with pytest.raises(ValueError, match="broadcast"):
        solve(v, np.ones((4, M)), **kw)
    with pytest.raises(ValueError, match="broadcast.*mass"):
        solve(v, n, mass=np.ones((2, M)), bilateral=kw["bilateral"])
    with pytest.raises(ValueError, match="broadcast.*bilateral"):
        solve(v, n, mass=kw["mass"], bilateral=np.ones((5, 1, M)))
    with pytest.raises(ValueError, match="broadcast.*restitution"):
        solve(v, n, restitution=np.full(2, 0.5), **kw)
    with pytest.raises(ValueError, match="broadcast"):
        solve(np.ones((2, 3, M)), np.ones((3, 2, M)), mass=np.ones(M))


@BATCH
@SOLVERS
@pytest.mark.parametrize("name", ["v", "normal", "mass", "mass_matrix", "bilateral", "restitution"])
@pytest.mark.parametrize("bad", ["complex", "string", "objects", "str", "ragged"])
def test_non_real_inputs(solve, batch, name, bad):
    v, n, kw = _good("dense" if name == "mass_matrix" else "diag", batch)
    args = {"v": v, "normal": n, **kw, "restitution": 0.5}
    x = np.asarray(args[name])
    error = TypeError  # not numbers: a wrong type
    if bad == "complex":
        args[name] = x.astype(np.complex128)
    elif bad == "string":
        args[name] = x.astype(str)
    elif bad == "objects":
        args[name] = x.astype(object)
    elif bad == "str":
        args[name] = "1.0"
    else:
        error = ValueError  # numbers, in no shape: a wrong value
        if x.ndim == 0:
            args[name] = [[0.5], [0.5, 0.5]]
        else:
            rows = x.reshape(-1, x.shape[-1]).tolist()
            args[name] = [rows[0], rows[0][:-1]]
    with pytest.raises(error, match=f"^{name} "):
        solve(args.pop("v"), args.pop("normal"), **args)


@BATCH
@SOLVERS
@pytest.mark.parametrize(
    ("option", "value", "error"),
    [
        ("method", "fast", ValueError),
        ("method", "REFLECT", ValueError),
        ("method", None, TypeError),
        ("method", 3, TypeError),
        ("method", b"auto", TypeError),
        ("precision", "double", ValueError),
        ("precision", "Extended", ValueError),
        ("precision", None, TypeError),
        ("threads", 0, ValueError),
        ("threads", -2, ValueError),
        ("threads", 1.5, TypeError),
        ("threads", 2.0, TypeError),
        ("threads", True, TypeError),
        ("threads", "2", TypeError),
        ("admissible_tol", -1e-3, ValueError),
        ("admissible_tol", np.nan, ValueError),
        ("admissible_tol", np.inf, ValueError),
        ("admissible_tol", 10**400, ValueError),
        ("admissible_tol", [1e-3], TypeError),
        ("admissible_tol", "1e-3", TypeError),
        ("admissible_tol", True, TypeError),
        ("admissible_tol", 1e-3j, TypeError),
        ("outputs", ["dv", "velocity"], ValueError),
        ("outputs", 3, TypeError),
        ("outputs", ["dv", None], TypeError),
        ("out", {"v": None}, TypeError),
    ],
)
def test_bad_options(solve, batch, option, value, error):
    v, n, kw = _good("diag", batch)
    with pytest.raises(error, match=f"^{option} "):
        solve(v, n, **kw, **{option: value})


@BATCH
@pytest.mark.parametrize("method", ["schur", "kkt"])
def test_extended_float64_only_with_reflect(batch, method):
    v, n, kw = _good("dense", batch)
    with pytest.raises(ValueError, match="extended"):
        carom.impact(v, n, method=method, precision="extended", **kw)
    # float32 runs the comparison methods in float64
    kw32 = {key: np.asarray(a, np.float32) for key, a in kw.items()}
    r = carom.impact(
        v.astype(np.float32), n.astype(np.float32), method=method, precision="extended", **kw32
    )
    assert np.all(np.asarray(r.status) == carom.Status.OK)
    # and reflect/auto accept it for float64
    carom.impact(v, n, method="auto", precision="extended", **kw)


def test_impact_map_errors():
    _, n, kw = _good("diag", True)
    with pytest.raises(ValueError, match="mass"):
        carom.impact_map(n, bilateral=kw["bilateral"])
    with pytest.raises(ValueError, match="bilateral"):
        carom.impact_map(n, mass=kw["mass"], bilateral=np.eye(M))
    with pytest.raises(ValueError, match="restitution"):
        carom.impact_map(n, restitution=2.0, **kw)
    with pytest.raises(ValueError, match="threads"):
        carom.impact_map(n, threads=0, **kw)
    with pytest.raises(ValueError, match="broadcast"):
        carom.impact_map(np.ones((2, M)), **kw)
    with pytest.raises(TypeError, match="normal"):
        carom.impact_map(n.astype(complex), **kw)
    with pytest.raises(TypeError, match="threads"):
        carom.impact_map(n, threads=2.0, **kw)


# ---------------------------------------------------------------------------------------
# The same exception, with the same message, on every path


def _general(call):
    """``call()`` with the direct paths switched off: everything through ``prepare``."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(_core, "impact_direct", lambda *args: None)
        mp.setattr(_core, "impact_map_direct", lambda *args: None)
        return call()


def _out(a, dtype=None, shape=None):
    """Arrays to write the results of the call ``a`` into (see ``out=``)."""
    r = carom.impact(**a)
    fields = {}
    for f in r._fields:
        x = np.asarray(getattr(r, f), np.uint8 if f == "status" else None)
        if f == "v" and dtype is not None:
            x = x.astype(dtype)
        if f == "mu" and shape is not None:
            x = np.zeros(shape)
        fields[f] = x.copy()
    return carom.Impact(**fields)


# (label, the call's arguments changed, the error); the changes see the good arguments
WRONG = [
    ("v a str", lambda a: {"v": "1 0 1 0"}, TypeError),
    ("v bytes", lambda a: {"v": b"\0" * 32}, TypeError),
    ("v None", lambda a: {"v": None}, TypeError),
    ("v a dict", lambda a: {"v": {"v": 1.0}}, TypeError),
    ("v objects", lambda a: {"v": np.asarray(a["v"], object)}, TypeError),
    ("v complex", lambda a: {"v": np.asarray(a["v"], complex)}, TypeError),
    ("v strs", lambda a: {"v": np.asarray(a["v"]).astype(str).tolist()}, TypeError),
    ("v a list with None", lambda a: {"v": [1.0, None, 0.0, 0.0]}, TypeError),
    ("v datetimes", lambda a: {"v": np.zeros(M, "datetime64[s]")}, TypeError),
    ("v ragged", lambda a: {"v": [[1.0, 0.0, 1.0, 0.0], [1.0]]}, ValueError),
    ("v a number", lambda a: {"v": 1.0}, ValueError),
    ("v too short", lambda a: {"v": np.asarray(a["v"])[..., :-1]}, ValueError),
    ("normal a str", lambda a: {"normal": "n"}, TypeError),
    ("normal objects", lambda a: {"normal": np.asarray(a["normal"], object)}, TypeError),
    ("normal empty", lambda a: {"normal": np.zeros(0), "v": np.zeros(0)}, ValueError),
    ("mass a str", lambda a: {"mass": "heavy"}, TypeError),
    ("mass objects", lambda a: {"mass": np.asarray(a["mass"], object)}, TypeError),
    ("mass a matrix", lambda a: {"mass": np.eye(M + 1)}, ValueError),
    ("mass and mass_matrix", lambda a: {"mass_matrix": np.eye(M)}, ValueError),
    ("neither mass", lambda a: {"mass": None}, ValueError),
    ("mass_matrix a str", lambda a: {"mass": None, "mass_matrix": "M"}, TypeError),
    (
        "mass_matrix not square",
        lambda a: {"mass": None, "mass_matrix": np.eye(M, M + 1)},
        ValueError,
    ),
    ("bilateral a str", lambda a: {"bilateral": "G"}, TypeError),
    ("bilateral complex", lambda a: {"bilateral": np.asarray(a["bilateral"], complex)}, TypeError),
    ("bilateral k = m", lambda a: {"bilateral": np.eye(M)}, ValueError),
    ("restitution a str", lambda a: {"restitution": "0.5"}, TypeError),
    ("restitution None", lambda a: {"restitution": None}, TypeError),
    ("restitution objects", lambda a: {"restitution": np.array(0.5, object)}, TypeError),
    ("restitution 1.5", lambda a: {"restitution": 1.5}, ValueError),
    ("restitution nan", lambda a: {"restitution": float("nan")}, ValueError),
    ("restitution np.float32 2", lambda a: {"restitution": np.float32(2)}, ValueError),
    ("restitution a list", lambda a: {"restitution": [0.5, 1.5, 0.5]}, ValueError),
    ("method None", lambda a: {"method": None}, TypeError),
    ("method 'fast'", lambda a: {"method": "fast"}, ValueError),
    ("precision 2", lambda a: {"precision": 2}, TypeError),
    ("precision 'quad'", lambda a: {"precision": "quad"}, ValueError),
    ("schur extended", lambda a: {"method": "schur", "precision": "extended"}, ValueError),
    ("threads 1.5", lambda a: {"threads": 1.5}, TypeError),
    ("threads '2'", lambda a: {"threads": "2"}, TypeError),
    ("threads True", lambda a: {"threads": True}, TypeError),
    ("threads 0", lambda a: {"threads": 0}, ValueError),
    ("threads np.int64(-1)", lambda a: {"threads": np.int64(-1)}, ValueError),
    ("admissible_tol a list", lambda a: {"admissible_tol": [1e-3]}, TypeError),
    ("admissible_tol a str", lambda a: {"admissible_tol": "1e-3"}, TypeError),
    ("admissible_tol -1", lambda a: {"admissible_tol": -1}, ValueError),
    ("admissible_tol inf", lambda a: {"admissible_tol": np.inf}, ValueError),
    ("outputs 3", lambda a: {"outputs": 3}, TypeError),
    ("outputs [1]", lambda a: {"outputs": [1]}, TypeError),
    ("outputs ['speed']", lambda a: {"outputs": ["speed"]}, ValueError),
    ("out a dict", lambda a: {"out": {"v": a["v"]}}, TypeError),
    ("out a tuple", lambda a: {"out": tuple(_out(a))}, TypeError),
    ("out of float32", lambda a: {"out": _out(a, dtype=np.float32)}, TypeError),
    ("out of a wrong shape", lambda a: {"out": _out(a, shape=(7,))}, ValueError),
    ("out without mu", lambda a: {"out": _out(a)._replace(mu=None)}, ValueError),
]
# the arguments impact_map takes
MAP_ARGS = ("normal", "mass", "mass_matrix", "bilateral", "restitution", "threads")


def _good_forms():
    v, n, kw = _good("diag", False)
    one = {"v": v, "normal": n, **kw}
    yield "one impact, arrays", one
    yield "one impact, lists", {key: np.asarray(a).tolist() for key, a in one.items()}
    v, n, kw = _good("diag", True)
    yield "a batch, arrays", {"v": v, "normal": n, **kw}


def _raised(call):
    with pytest.raises((TypeError, ValueError)) as e:
        call()
    return type(e.value), str(e.value)


def _errors(v, n, a, with_map):
    """What each path raises for ``impact(v, n, **a)`` (and ``impact_map``)."""
    got = {
        "carom": _raised(lambda: carom.impact(v, n, **a)),
        "general": _raised(lambda: _general(lambda: carom.impact(v, n, **a))),
        "reference": _raised(lambda: reference.impact(v, n, **a)),
    }
    if with_map:
        m = {key: x for key, x in a.items() if key in MAP_ARGS}
        got["impact_map"] = _raised(lambda: carom.impact_map(n, **m))
        got["impact_map, general"] = _raised(lambda: _general(lambda: carom.impact_map(n, **m)))
    return got


@pytest.mark.parametrize(("label", "change", "error"), WRONG, ids=[w[0] for w in WRONG])
def test_every_path_raises_the_same_error(label, change, error):
    for form, good in _good_forms():
        a = {**good, **change(good)}  # None: not given, as the defaults are
        v, n = a.pop("v"), a.pop("normal")
        raised = _errors(v, n, a, set(change(good)) <= set(MAP_ARGS))
        assert raised["carom"][0] is error, f"{form}: {raised['carom']}"
        for name, got in raised.items():
            assert got == raised["carom"], f"{form}, {name}: {got} != {raised['carom']}"
