"""The public surface: names, signatures, type hints, the status codes' text, and what the
docstrings promise."""

from __future__ import annotations

import gc
import inspect
import re
import subprocess
import sys
import typing

import carom
import numpy as np
import pytest
from carom import Status, reference
from conftest import RESULT_FIELDS, assert_bits_equal, random_scene
from numpy.typing import ArrayLike


def test_status_reads_as_its_name():
    assert str(Status.OK) == "OK"
    assert format(Status.DEGENERATE) == "DEGENERATE"
    assert f"{Status.SEPARATING}" == "SEPARATING"
    assert f"{Status.OK:>4}|{Status.BAD_MASS:<9}|" == "  OK|BAD_MASS |"
    assert f"{Status.NONFINITE:d} {Status.NONFINITE:03d}" == "5 005"  # numeric specs: the code
    assert repr(Status.OK) == "<Status.OK: 0>"
    assert Status.OK == 0 and int(Status.INADMISSIBLE) == 6


def test_dir_shows_the_lazy_submodules():
    # in a fresh interpreter: once imported, a submodule is an attribute anyway
    code = "import carom; print(' '.join(dir(carom)))"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    names = run.stdout.split()
    assert run.returncode == 0, run.stderr
    assert {"scenes", "stress", "truth"} <= set(names)
    assert set(carom.__all__) <= set(names)
    assert names == sorted(names)


@pytest.mark.parametrize(
    "f",
    [carom.impact, carom.impact_map, reference.impact],
    ids=lambda f: f"{f.__module__}.{f.__name__}",
)
def test_array_arguments_are_typed_array_like(f):
    hints = typing.get_type_hints(f)
    for name in ("normal", "restitution"):
        assert hints[name] == ArrayLike, name
    for name in ("mass", "mass_matrix", "bilateral"):
        assert hints[name] == ArrayLike | None, name
    if "v" in hints:
        assert hints["v"] == ArrayLike


def test_reference_has_the_signature_of_impact():
    assert inspect.signature(reference.impact) == inspect.signature(carom.impact)


def test_reference_honours_outputs_and_out(rng):
    s = random_scene(rng, (7,), m=5, k=2, dense=True)
    kw = {"normal": s.normal, **s.kwargs()}
    full = reference.impact(s.v, **kw)
    part = reference.impact(s.v, **kw, outputs=["lam"])
    assert part.dv is None and part.energy_error is None and part.cond is None
    for f in ("v", "mu", "lam", "status"):
        assert_bits_equal(getattr(part, f), getattr(full, f), f)
    # into the caller's arrays, those same arrays returned; out.v may be v itself
    v = s.v.copy()
    out = carom.Impact(*(np.full_like(np.asarray(getattr(full, f)), 7) for f in RESULT_FIELDS))
    out = out._replace(v=v, cond=None)
    got = reference.impact(v, **kw, out=out)
    assert got.v is v and got.mu is out.mu and got.cond is None
    for f in ("v", "dv", "mu", "lam", "status", "energy_error"):
        assert_bits_equal(getattr(got, f), getattr(full, f), f)
    # the checks of carom.impact, with its messages
    for bad in (out._replace(dv=out.v), out._replace(mu=np.zeros(3)), dict(out._asdict())):
        with pytest.raises((TypeError, ValueError)) as want:
            carom.impact(s.v, **kw, out=bad)
        with pytest.raises(type(want.value)) as got:
            reference.impact(s.v, **kw, out=bad)
        assert str(got.value) == str(want.value)
    # the options carom.impact takes are accepted (and ignored), and checked as it checks them
    for opt in ({"method": "kkt", "threads": 2}, {"method": "reflect", "precision": "extended"}):
        same = reference.impact(s.v, **kw, **opt)
        for f in RESULT_FIELDS:
            assert_bits_equal(getattr(same, f), getattr(full, f), f)
    for opt, error in (
        ({"method": "kkt", "precision": "extended"}, ValueError),
        ({"threads": 1.5}, TypeError),
        ({"method": None}, TypeError),
    ):
        with pytest.raises(error) as want:
            carom.impact(s.v, **kw, **opt)
        with pytest.raises(error) as got:
            reference.impact(s.v, **kw, **opt)
        assert str(got.value) == str(want.value)


def _documented_threshold() -> int:
    doc = carom.release_buffers.__doc__
    found = re.search(r"\((\d+) (KiB|MiB) and up\)", doc)
    assert found, doc
    return int(found[1]) * {"KiB": 1 << 10, "MiB": 1 << 20}[found[2]]


@pytest.mark.parametrize("above", [False, True])
def test_results_are_recycled_from_the_documented_size(above):
    m = 6  # v and dv of 8 m bytes an impact; the other results smaller
    n = (_documented_threshold() - 1) // (8 * m) + above
    rng = np.random.default_rng(5)
    v = rng.standard_normal((n, m))
    carom.release_buffers()
    r = carom.impact(v, -v, mass=np.ones(m), threads=1)
    assert r.v.nbytes >= _documented_threshold() if above else r.v.nbytes < _documented_threshold()
    del r
    gc.collect()
    released = carom.release_buffers()
    assert (released > 0) == above, released
