"""Every status code, reached through the public API, for one impact inside a batch whose
other impacts must stay correct (the same bits as when solved alone)."""

from __future__ import annotations

import carom
import numpy as np
import pytest
from carom import Status, reference
from conftest import METHODS, assert_bits_equal, assert_same_as_single, random_scene, rel_err

N, M, K = 7, 5, 2
BAD = (2, 5)  # the impacts of the batch that are spoiled


def _nan_v(s, i, rng):
    s.v[i, 1] = np.nan


def _inf_v(s, i, rng):
    s.v[i, 3] = np.inf


def _neginf_v(s, i, rng):
    s.v[i, 0] = -np.inf


def _nan_normal(s, i, rng):
    s.normal[i, 2] = np.nan


def _inf_normal(s, i, rng):
    s.normal[i, 4] = -np.inf


def _nan_mass(s, i, rng):
    if s.mass is not None:
        s.mass[i, 1] = np.nan
    else:
        s.mass_matrix[i, 1, 1] = np.nan


def _inf_mass(s, i, rng):
    if s.mass is not None:
        s.mass[i, 0] = np.inf
    else:
        s.mass_matrix[i, 0, 3] = s.mass_matrix[i, 3, 0] = np.inf


def _nan_g(s, i, rng):
    s.bilateral[i, 1, 2] = np.nan


def _inf_g(s, i, rng):
    s.bilateral[i, 0, 0] = np.inf


def _zero_mass(s, i, rng):
    s.mass[i, 2] = 0.0


def _negzero_mass(s, i, rng):
    s.mass[i, 2] = -0.0


def _negative_mass(s, i, rng):
    s.mass[i, 4] = -1.5


def _indefinite(s, i, rng):
    mm = s.mass_matrix[i]
    top = np.linalg.eigvalsh(mm)[-1]
    s.mass_matrix[i] = mm - 0.5 * (top + np.linalg.eigvalsh(mm)[0]) * np.eye(M)


def _negative_definite(s, i, rng):
    s.mass_matrix[i] *= -1


def _singular(s, i, rng):
    a = rng.standard_normal((M, M - 1))
    s.mass_matrix[i] = a @ a.T


def _non_symmetric(s, i, rng):
    s.mass_matrix[i, 0, 1] += 0.1 * np.abs(s.mass_matrix[i]).max()


def _zero_matrix(s, i, rng):
    s.mass_matrix[i] = 0.0


def _negative_diagonal_entry(s, i, rng):
    s.mass_matrix[i, 3, 3] = -1.0


def _repeated_row(s, i, rng):
    s.bilateral[i, 1] = s.bilateral[i, 0]


def _multiple_row(s, i, rng):
    s.bilateral[i, 1] = -3.0 * s.bilateral[i, 0]


def _zero_row(s, i, rng):
    s.bilateral[i, 0] = 0.0


def _zero_normal(s, i, rng):
    s.normal[i] = 0.0


def _normal_is_row(s, i, rng):
    s.normal[i] = 2.0 * s.bilateral[i, 1]


def _normal_in_span(s, i, rng):
    c = rng.uniform(0.5, 2, K) * rng.choice([-1, 1], K)
    s.normal[i] = c @ s.bilateral[i]


def _normal_in_span_integers(s, i, rng):
    # G, n, v with few exactly representable entries: every method computes W n = 0 exactly
    s.bilateral[i] = [[1.0, 0, 0, 0, 0], [0, 2.0, 0, 0, 0]]
    s.v[i] = [0.0, 0.0, 1.0, -1.0, 0.5]
    s.normal[i] = [3.0, -4.0, 0, 0, 0]
    if s.mass is not None:
        s.mass[i] = [1.0, 2.0, 4.0, 0.5, 1.0]
    else:
        s.mass_matrix[i] = np.diag([1.0, 2.0, 4.0, 0.5, 1.0])


def _inadmissible(s, i, rng):
    g = s.bilateral[i, 0]
    s.v[i] += 0.1 * np.linalg.norm(s.v[i]) * g / np.linalg.norm(g)


def _slightly_inadmissible(s, i, rng):
    # |G v| / (‖L⁻¹gᵀ‖ ‖Lᵀv‖) ~ 1e-5, far above sqrt(eps) = 1.5e-8
    g = s.bilateral[i, 1]
    s.v[i] += 1e-5 * np.linalg.norm(s.v[i]) * g / np.linalg.norm(g)


def _separating(s, i, rng):
    s.normal[i] *= -1


def _tangent(s, i, rng):
    # n·v = 0 exactly: disjoint supports, and G v = 0 exactly as G has a zero column 0
    s.v[i] = [1.5, 0, 0, 0, 0]
    s.bilateral[i, :, 0] = 0.0
    s.normal[i, 0] = 0.0


def _at_rest(s, i, rng):
    s.v[i] = 0.0


CASES = {
    # name: (mutation, expected status, mass form: "dense" | "diag" | "both")
    "nan_v": (_nan_v, Status.NONFINITE, "both"),
    "inf_v": (_inf_v, Status.NONFINITE, "both"),
    "neginf_v": (_neginf_v, Status.NONFINITE, "both"),
    "nan_normal": (_nan_normal, Status.NONFINITE, "both"),
    "inf_normal": (_inf_normal, Status.NONFINITE, "both"),
    "nan_mass": (_nan_mass, Status.NONFINITE, "both"),
    "inf_mass": (_inf_mass, Status.NONFINITE, "both"),
    "nan_bilateral": (_nan_g, Status.NONFINITE, "both"),
    "inf_bilateral": (_inf_g, Status.NONFINITE, "both"),
    "zero_mass": (_zero_mass, Status.BAD_MASS, "diag"),
    "negzero_mass": (_negzero_mass, Status.BAD_MASS, "diag"),
    "negative_mass": (_negative_mass, Status.BAD_MASS, "diag"),
    "indefinite": (_indefinite, Status.BAD_MASS, "dense"),
    "negative_definite": (_negative_definite, Status.BAD_MASS, "dense"),
    "singular": (_singular, Status.BAD_MASS, "dense"),
    "non_symmetric": (_non_symmetric, Status.BAD_MASS, "dense"),
    "zero_matrix": (_zero_matrix, Status.BAD_MASS, "dense"),
    "negative_diagonal_entry": (_negative_diagonal_entry, Status.BAD_MASS, "dense"),
    "repeated_row": (_repeated_row, Status.DEPENDENT, "both"),
    "multiple_row": (_multiple_row, Status.DEPENDENT, "both"),
    "zero_row": (_zero_row, Status.DEPENDENT, "both"),
    "zero_normal": (_zero_normal, Status.DEGENERATE, "both"),
    "normal_is_row": (_normal_is_row, Status.DEGENERATE, "both"),
    "normal_in_span": (_normal_in_span, Status.DEGENERATE, "both"),
    "normal_in_span_exact": (_normal_in_span_integers, Status.DEGENERATE, "both"),
    "inadmissible": (_inadmissible, Status.INADMISSIBLE, "both"),
    "slightly_inadmissible": (_slightly_inadmissible, Status.INADMISSIBLE, "both"),
    "separating": (_separating, Status.SEPARATING, "both"),
    "tangent": (_tangent, Status.SEPARATING, "both"),
    "at_rest": (_at_rest, Status.SEPARATING, "both"),
}

PARAMS = [
    pytest.param(name, form, id=f"{name}-{form}")
    for name, (_, _, forms) in CASES.items()
    for form in (("dense", "diag") if forms == "both" else (forms,))
]


def _spoiled(rng, name, form, k=K):
    s = random_scene(rng, (N,), m=M, k=k, dense=form == "dense")
    mutate, expected, _ = CASES[name]
    for i in BAD:
        mutate(s, i, rng)
    return s, expected


def _one(s, i):
    """The keyword arguments of impact i alone (1-D/2-D inputs, float restitution)."""
    kw = {"restitution": float(s.restitution[i])}
    if s.mass is not None:
        kw["mass"] = s.mass[i].copy()
    else:
        kw["mass_matrix"] = s.mass_matrix[i].copy()
    if s.bilateral is not None:
        kw["bilateral"] = s.bilateral[i].copy()
    return s.v[i].copy(), s.normal[i].copy(), kw


def _check_flagged(r, s, i, expected):
    assert r.status[i] == expected, f"impact {i}: {Status(int(r.status[i])).name}"
    assert_bits_equal(r.v[i], s.v[i], "flagged v")  # returned untouched (NaN too)
    assert np.all(r.dv[i] == 0) and r.mu[i] == 0 and np.all(r.lam[i] == 0)
    assert r.energy_error[i] == 0 and r.cond[i] == 0


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(("name", "form"), PARAMS)
def test_status_in_a_batch(rng, name, form, method):
    s, expected = _spoiled(rng, name, form)
    r = carom.impact(s.v, s.normal, method=method, **s.kwargs())  # no warnings either
    for i in BAD:
        _check_flagged(r, s, i, expected)
    for i in range(N):
        if i in BAD:
            continue
        assert r.status[i] == Status.OK, (i, Status(int(r.status[i])).name)
        v, n, kw = _one(s, i)
        alone = carom.impact(v, n, method=method, **kw)
        for f in ("v", "dv", "mu", "lam", "status", "energy_error", "cond"):
            assert_same_as_single(getattr(r, f)[i], getattr(alone, f), f"impact {i} {f}")
    # the single flagged impact on its own gets the same status
    v, n, kw = _one(s, BAD[0])
    alone = carom.impact(v, n, method=method, **kw)
    assert alone.status == expected
    assert alone.mu == 0


@pytest.mark.parametrize(("name", "form"), PARAMS)
def test_reference_status_in_a_batch(rng, name, form):
    """The NumPy oracle follows the same status rules (and never raises for one impact)."""
    s, expected = _spoiled(rng, name, form)
    r = reference.impact(s.v, s.normal, **s.kwargs())
    for i in BAD:
        _check_flagged(r, s, i, expected)
    good = np.setdiff1d(np.arange(N), BAD)
    assert np.all(r.status[good] == Status.OK)
    c = carom.impact(s.v, s.normal, **s.kwargs())
    assert rel_err(r.v[good], c.v[good]) <= 1e-10


def test_k0_statuses(rng):
    """Without bilateral rows (the no-QR path): zero normal, bad masses, NaN, separating."""
    s = random_scene(rng, (6,), m=3, k=0, dense=False)
    s.normal[1] = 0.0
    s.mass[2, 0] = -1.0
    s.v[3, 2] = np.nan
    s.normal[4] *= -1
    s.v[5] = 0.0
    want = [Status.OK, Status.DEGENERATE, Status.BAD_MASS, Status.NONFINITE]
    want += [Status.SEPARATING, Status.SEPARATING]
    for method in METHODS:
        r = carom.impact(s.v, s.normal, method=method, **s.kwargs())
        np.testing.assert_array_equal(r.status, want, err_msg=method)
    r = reference.impact(s.v, s.normal, **s.kwargs())
    np.testing.assert_array_equal(r.status, want)


def test_admissible_tol_moves_the_threshold(rng):
    s = random_scene(rng, (4,), m=M, k=K, dense=True)
    g = s.bilateral[:, 0]
    g = g / np.linalg.norm(g, axis=-1, keepdims=True)
    vnorm = np.linalg.norm(s.v, axis=-1, keepdims=True)
    s.v[1] += 1e-11 * vnorm[1] * g[1]  # small violation: fine by default
    s.v[2] += 0.05 * vnorm[2] * g[2]  # clear violation
    r = carom.impact(s.v, s.normal, **s.kwargs())
    np.testing.assert_array_equal(r.status, [Status.OK, Status.OK, Status.INADMISSIBLE, 0])
    strict = carom.impact(s.v, s.normal, admissible_tol=1e-14, **s.kwargs())
    np.testing.assert_array_equal(strict.status, [0, Status.INADMISSIBLE, Status.INADMISSIBLE, 0])
    lax = carom.impact(s.v, s.normal, admissible_tol=0.5, **s.kwargs())
    np.testing.assert_array_equal(lax.status, [0, 0, 0, 0])
    # float32: the default tolerance is sqrt(eps32) ~ 3e-4
    s32 = s.astype(np.float32)
    s32.v[2] = s.v[2] - 0.05 * vnorm[2, 0] * g[2] + 1e-3 * vnorm[2, 0] * g[2]
    r32 = carom.impact(s32.v, s32.normal, **s32.kwargs())
    assert r32.status[2] == Status.INADMISSIBLE
    assert r32.status[0] == Status.OK


def test_status_priority_matches_reference(rng):
    """When several problems apply, carom and the oracle report the same one."""
    s = random_scene(rng, (6,), m=M, k=K, dense=True)
    s.v[0, 0] = np.nan
    s.mass_matrix[0] *= -1  # NONFINITE and BAD_MASS
    s.mass_matrix[1] *= -1
    s.bilateral[1, 1] = s.bilateral[1, 0]  # BAD_MASS and DEPENDENT
    s.bilateral[2, 1] = s.bilateral[2, 0]
    s.normal[2] = 0  # DEPENDENT and DEGENERATE
    s.normal[3] = 0
    s.v[3] += s.bilateral[3, 0]  # DEGENERATE and INADMISSIBLE
    s.v[4] += s.bilateral[4, 0]
    s.normal[4] = s.v[4]  # INADMISSIBLE and SEPARATING (n·v = |v|² > 0)
    with np.errstate(all="ignore"):
        r = carom.impact(s.v, s.normal, **s.kwargs())
        ref = reference.impact(s.v, s.normal, **s.kwargs())
    np.testing.assert_array_equal(r.status, ref.status)
    assert r.status[5] == Status.OK
    assert len(set(r.status[:5].tolist())) == 5


# ---------------------------------------------------------------------------------------
# impact_map


MAP_CASES = {
    "nan_normal": Status.NONFINITE,
    "inf_bilateral": Status.NONFINITE,
    "negative_definite": Status.BAD_MASS,
    "repeated_row": Status.DEPENDENT,
    "zero_normal": Status.DEGENERATE,
    "normal_is_row": Status.DEGENERATE,
}


@pytest.mark.parametrize("name", list(MAP_CASES))
def test_impact_map_flags(rng, name):
    s, expected = _spoiled(rng, name, "dense")
    assert expected == MAP_CASES[name]
    kw = s.kwargs()
    with pytest.raises(ValueError, match=expected.name):
        carom.impact_map(s.normal, **kw)
    p, st = carom.impact_map(s.normal, return_status=True, **kw)
    assert p.shape == (N, M, M) and st.shape == (N,)
    for i in range(N):
        if i in BAD:
            assert st[i] == expected
            np.testing.assert_array_equal(p[i], np.eye(M))
        else:
            assert st[i] == Status.OK
            _, n, kwi = _one(s, i)
            assert_bits_equal(p[i], carom.impact_map(n, **kwi), f"P[{i}]")


def test_impact_map_error_names_the_index(rng):
    s = random_scene(rng, (3, 4), m=M, k=K, dense=False)
    s.mass[1, 2, 0] = -1.0
    with pytest.raises(ValueError, match=r"\(1, 2\).*BAD_MASS"):
        carom.impact_map(s.normal, **s.kwargs())
    with pytest.raises(ValueError, match="BAD_MASS"):
        carom.impact_map(s.normal[1, 2], mass=s.mass[1, 2], bilateral=s.bilateral[1, 2])


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "diag"])
def test_dependent_rows_never_raise_and_are_flagged(rng, dense):
    """A repeated bilateral row in one impact of a batch: DEPENDENT there, the rest solved,
    for carom and for the oracle alike (which must not raise LinAlgError for the batch)."""
    for _ in range(12):
        s = random_scene(rng, (3,), m=5, k=3, dense=dense)
        s.bilateral[1, 2] = s.bilateral[1, 0]
        for solve in (carom.impact, reference.impact):
            r = solve(s.v, s.normal, **s.kwargs())
            np.testing.assert_array_equal(
                r.status, [Status.OK, Status.DEPENDENT, Status.OK], err_msg=solve.__module__
            )


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_large_mass_ratios_are_not_bad_mass(rng, dtype):
    """Design notes: large mass ratios alone never make the problem ill-conditioned, and a
    positive diagonal mass is never BAD_MASS, whatever the ratio — for carom and the oracle
    (no bilateral rows here, so nothing can be degenerate either)."""
    ratio = 1e30 if dtype == np.float64 else 1e12
    s = random_scene(rng, (4,), m=4, k=0, dense=False)
    s.mass[:, 0] *= ratio
    s.mass[:, 1] /= ratio
    s = s.astype(dtype)
    for solve in (carom.impact, reference.impact):
        r = solve(s.v, s.normal, **s.kwargs())
        np.testing.assert_array_equal(r.status, Status.OK, err_msg=solve.__module__)
