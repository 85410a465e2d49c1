"""Every ValueError of a call that is wrong as a whole; the message names the argument.
Each is tried on one impact given as 1-D arrays (the single-impact fast path) and on a
batch (the general path)."""

from __future__ import annotations

import carom
import numpy as np
import pytest
from carom import reference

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
    for e in (0.0, 1.0, np.array([0.0, 1.0, 0.5]), np.float32(1.0), 1):
        solve(v, n, restitution=e, **kw)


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
@pytest.mark.parametrize("bad", ["complex", "string", "ragged"])
def test_non_real_inputs(solve, batch, name, bad):
    v, n, kw = _good("dense" if name == "mass_matrix" else "diag", batch)
    args = {"v": v, "normal": n, **kw, "restitution": 0.5}
    x = np.asarray(args[name])
    if bad == "complex":
        args[name] = x.astype(np.complex128)
    elif bad == "string":
        args[name] = x.astype(str)
    else:
        if x.ndim == 0:
            args[name] = [[0.5], [0.5, 0.5]]
        else:
            rows = x.reshape(-1, x.shape[-1]).tolist()
            args[name] = [rows[0], rows[0][:-1]]
    with pytest.raises(ValueError, match=name):
        solve(args.pop("v"), args.pop("normal"), **args)


@BATCH
@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("method", "fast"),
        ("method", "REFLECT"),
        ("method", None),
        ("method", 3),
        ("precision", "double"),
        ("precision", "Extended"),
        ("precision", None),
        ("threads", 0),
        ("threads", -2),
        ("threads", 1.5),
        ("threads", True),
        ("threads", "2"),
        ("admissible_tol", -1e-3),
        ("admissible_tol", np.nan),
        ("admissible_tol", np.inf),
    ],
)
def test_bad_options(batch, option, value):
    v, n, kw = _good("diag", batch)
    with pytest.raises(ValueError, match=option):
        carom.impact(v, n, **kw, **{option: value})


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


def test_unknown_outputs():
    v, n, kw = _good("diag", True)
    with pytest.raises(ValueError, match="outputs"):
        carom.impact(v, n, outputs=["dv", "velocity"], **kw)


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
    with pytest.raises(ValueError, match="normal"):
        carom.impact_map(n.astype(complex), **kw)
