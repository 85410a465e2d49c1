"""The public entry points backed by the Rust core."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from . import _core
from ._inputs import (
    ALL_OUTPUTS,
    Problem,
    check_extended,
    check_options,
    check_out,
    check_outputs,
    prepare,
    written,
)
from ._result import Impact
from ._status import Status

_STATUS = list(Status)


def _mass_of(p: Problem) -> tuple[np.ndarray, bool]:
    return (p.mass, False) if p.mass is not None else (p.mass_matrix, True)


def core_args(p: Problem, method: str = "auto", precision: str = "working", threads: int = 0):
    """The core's arguments for a checked problem, in the order of ``_core.impact_f64`` and
    its kin: ``(v, normal, mass or mass matrix, dense, bilateral, restitution as a column,
    method, precision, admissible_tol, threads)``."""
    mass, dense = _mass_of(p)
    restitution = p.restitution.reshape(-1, 1)
    return (
        p.v,
        p.normal,
        mass,
        dense,
        p.bilateral,
        restitution,
        method,
        precision,
        p.admissible_tol,
        threads,
    )


def impact(
    v: ArrayLike,
    normal: ArrayLike,
    *,
    mass: ArrayLike | None = None,
    mass_matrix: ArrayLike | None = None,
    bilateral: ArrayLike | None = None,
    restitution: ArrayLike = 1.0,
    method: str = "auto",
    precision: str = "working",
    admissible_tol: float | None = None,
    threads: int | None = None,
    outputs: Sequence[str] | None = None,
    out: Impact | None = None,
) -> Impact:
    """Velocity jump of a system striking a one-sided constraint (Kirgetov 1960).

    Solves ``M Δv + Gᵀλ + n μ = 0``, ``G Δv = 0``, ``n·v⁺ = −e n·v`` for every impact of a
    batch: with ``W = M⁻¹ − M⁻¹Gᵀ(GM⁻¹Gᵀ)⁻¹GM⁻¹`` (paper eqs. 2.2–2.4),
    ``μ = (1+e)(n·v)/(nᵀWn)``, ``Δv = −μ W n``, ``λ = −μ (GM⁻¹Gᵀ)⁻¹ G M⁻¹ n``.

    Parameters
    ----------
    v : array_like, shape (..., m)
        Pre-impact velocities, with ``G v = 0``.
    normal : array_like, shape (..., m)
        Gradient ``n = ∂φ/∂q`` of the struck one-sided constraint ``φ(q) ≥ 0``.
    mass : array_like, shape (..., m), optional
        Diagonal masses (point masses in Cartesian coordinates).
    mass_matrix : array_like, shape (..., m, m), optional
        Symmetric positive definite mass matrix (Lagrangian coordinates). Give exactly one of
        ``mass`` and ``mass_matrix``.
    bilateral : array_like, shape (..., k, m), optional
        Jacobian ``G`` of the bilateral constraints kept through the impact (independent
        rows, ``k < m``).
    restitution : float or array_like, shape (...), default 1
        Coefficient ``e ∈ [0, 1]``; 1 is the purely elastic impact of the paper.
    method : {"auto", "reflect", "schur", "kkt"}
        ``"reflect"``: the paper's geometry (§5), an ordered Householder QR in the kinetic
        metric and a reflection; accurate on stiff cases. ``"auto"`` (default):
        ``"reflect"``, and an impact whose condition estimate ``cond`` exceeds
        ``1/sqrt(eps)`` is solved again with ``precision="extended"``.
        ``"schur"``: Cholesky of ``M`` and of ``GM⁻¹Gᵀ``. ``"kkt"``: LU of the saddle-point
        system. The last two are for comparison and fail on nearly redundant constraints.
    precision : {"working", "extended"}
        ``"extended"`` runs the kernel in twice the working precision (double-double for
        float64, float64 for float32) and rounds once: slower, and accurate to the last bit
        on ill-conditioned impacts.
    admissible_tol : float, optional
        An impact is ``INADMISSIBLE`` when ``|G_j v|`` exceeds this fraction of
        ``‖L⁻¹G_jᵀ‖ ‖Lᵀv‖`` (``M = LLᵀ``): a cosine in the kinetic metric. Default
        ``sqrt(eps)`` of the dtype.
    threads : int, optional
        Worker threads (default: all cores).
    outputs : sequence of str, optional
        The optional outputs to compute, among ``"dv"``, ``"lam"``, ``"energy_error"``,
        ``"cond"`` (default: all). ``v``, ``mu`` and ``status`` are always returned; an
        output not asked for is ``None`` and costs neither time nor memory bandwidth.
    out : Impact, optional
        Write the results into these arrays (e.g. the result of an earlier call with the
        same shapes, reused across a Monte Carlo loop: fresh memory costs page faults that
        can exceed the arithmetic). Its arrays must be C-contiguous, writeable, of the
        result's dtype and shapes; its ``None`` fields are not computed. ``out.v`` may be
        ``v`` itself (an update in place; any input an output overlaps is read from a
        copy); outputs that overlap each other raise ``ValueError``. Returns an
        :class:`Impact` holding those same arrays.

    Returns
    -------
    Impact
        Arrays ``v`` (post-impact), ``dv``, ``mu``, ``lam``, ``status``, ``energy_error``,
        ``cond`` over the broadcast batch shape. All inputs broadcast over their leading
        dimensions; operands shared by the whole batch are factored once.

    Notes
    -----
    Problems with a single impact never raise: they get a :class:`Status` code, and a
    flagged impact returns ``v`` unchanged with ``dv = 0``, ``mu = 0``, ``lam = 0``,
    ``energy_error = 0`` and ``cond = 0``. Only what is wrong with the call as a whole
    raises: ``TypeError`` for an argument of the wrong type (a string, an object or complex
    array where real numbers belong, a non-integer ``threads``, a non-string ``method``),
    ``ValueError`` for a wrong value (shapes, unknown names, restitution outside [0, 1]).
    float32 inputs give float32 results (for one impact, ``mu``, ``energy_error`` and
    ``cond`` are NumPy scalars of that dtype); integers and lists of Python numbers are
    converted to float64.

    Every array argument is read in place when each impact's entries are contiguous and
    aligned, at any positive stride between impacts: ``state[:, m:]`` of a state array
    ``[q, v]``, or one field of a table of per-impact parameters, costs no copy. Any other
    layout (Fortran order, negative or zero strides, other dtypes) is copied first; the
    results are the same bits either way.
    """
    if out is None or type(out) is Impact:
        # Arrays the core reads as they are (one dtype, C-contiguous, per impact of the
        # batch or shared; `out` arrays of the result's kind) and plain options: straight
        # to the core (rust/bindings/direct.rs). None: needs the general path.
        want = ALL_OUTPUTS if outputs is None else check_outputs(outputs)
        direct = _core.impact_direct(
            v,
            normal,
            mass,
            mass_matrix,
            bilateral,
            restitution,
            method,
            precision,
            threads,
            admissible_tol,
            want,
            out,
        )
        if direct is not None:
            if out is not None:
                return written(out, want)
            vp, dv, mu, lam, status, energy, cond = direct
            if type(status) is int:
                status = _STATUS[status]
            return Impact(vp, dv, mu, lam, status, energy, cond)
    nthreads = check_options(method, precision, threads)
    want = check_outputs(outputs)
    p = prepare(
        v,
        normal,
        mass=mass,
        mass_matrix=mass_matrix,
        bilateral=bilateral,
        restitution=restitution,
        admissible_tol=admissible_tol,
    )
    check_extended(method, precision, p.dtype)
    args = core_args(p, method, precision, nthreads)
    if out is not None:
        return _into(p, args, out, want)
    run = _core.impact_f32 if p.dtype == np.float32 else _core.impact_f64
    return _package(p, run(*args, want), want)


def _into(p: Problem, args, out, want) -> Impact:
    """Solve into the caller's arrays (see ``out`` of :func:`impact`)."""
    flat = check_out(out, p, want)
    given = [(name, a) for name, a in flat.items() if a is not None]
    inputs = [i for i, x in enumerate(args) if isinstance(x, np.ndarray)]
    # Every pair of arrays whose memory bounds meet (np.may_share_memory's test), in one call.
    copy = set()
    for i, j in _core.overlapping([a for _, a in given] + [args[t] for t in inputs]):
        if j < len(given):
            raise ValueError(f"out.{given[j][0]} and out.{given[i][0]} overlap in memory")
        if i < len(given):
            # An input that is also written (an update in place, out.v is v): solve from a
            # copy.
            copy.add(inputs[j - len(given)])
    args = tuple(x.copy() if t in copy else x for t, x in enumerate(args))
    run = _core.impact_into_f32 if p.dtype == np.float32 else _core.impact_into_f64
    run(*args, tuple(flat.values()))
    return written(out, want)


def _package(p: Problem, out, want=ALL_OUTPUTS) -> Impact:
    v, dv, mu, lam, status, energy_error, cond = out
    b = p.batch_shape

    def shaped(a, core=(), on=True):
        if not on:
            return None
        a = a.reshape(b + core)
        return a[()] if a.ndim == 0 else a  # one impact: NumPy scalars of the dtype

    return Impact(
        v=v.reshape(b + (p.m,)),
        dv=shaped(dv, (p.m,), want[0]),
        mu=shaped(mu),
        lam=shaped(lam, (p.k,), want[1]),
        status=Status(status.item()) if not b else status.reshape(b),
        energy_error=shaped(energy_error, (), want[2]),
        cond=shaped(cond, (), want[3]),
    )


def impact_map(
    normal: ArrayLike,
    *,
    mass: ArrayLike | None = None,
    mass_matrix: ArrayLike | None = None,
    bilateral: ArrayLike | None = None,
    restitution: ArrayLike = 1.0,
    return_status: bool = False,
    threads: int | None = None,
) -> np.ndarray | tuple[np.ndarray, np.ndarray | Status]:
    """The impact map ``P`` with ``v⁺ = P v`` for every admissible approaching ``v``.

    ``P = I − (1+e) W n nᵀ / (nᵀWn)``; for ``e = 1`` it is a reflection, orthogonal in the
    kinetic metric (``Pᵀ M P = M`` on the admissible velocities). Arguments as for
    :func:`impact`, without ``v``.

    Returns
    -------
    P : ndarray, shape (..., m, m)
        The maps, in the dtype of the inputs.
    status : ndarray of uint8, shape (...), or Status
        Only with ``return_status=True``: :class:`Status` codes (a :class:`Status` for one
        problem, as :func:`impact` gives); a flagged problem
        (``DEGENERATE``, ``BAD_MASS``, ``DEPENDENT``, ``NONFINITE``, ``OVERFLOW``,
        ``UNDERFLOW``) gets ``P = I``. Without
        it, a flagged problem raises ``ValueError`` naming its index and status.
    """
    # Arrays the core reads as they are: straight to it (None: the general path).
    direct = _core.impact_map_direct(normal, mass, mass_matrix, bilateral, restitution, threads)
    if direct is not None:
        pm, status = direct
    else:
        nthreads = check_options("auto", "working", threads)
        p = prepare(
            None,
            normal,
            mass=mass,
            mass_matrix=mass_matrix,
            bilateral=bilateral,
            restitution=restitution,
            need_v=False,
        )
        mass_arr, dense = _mass_of(p)
        run = _core.impact_map_f32 if p.dtype == np.float32 else _core.impact_map_f64
        e = p.restitution.reshape(-1, 1)
        pm, status = run(p.normal, mass_arr, dense, p.bilateral, e, nthreads)
        pm = pm.reshape(p.batch_shape + (p.m, p.m))
        status = status.reshape(p.batch_shape)
    if return_status:
        return pm, (Status(int(status)) if status.ndim == 0 else status)
    if status.any():  # anything but Status.OK (0)
        bad = np.flatnonzero(status.reshape(-1) != Status.OK)
        idx = np.unravel_index(bad[0], status.shape) if status.shape else ()
        raise ValueError(
            f"impact_map: problem at index {tuple(int(i) for i in idx)} is "
            f"{Status(int(status.reshape(-1)[bad[0]])).name} ({bad.size} flagged in all); "
            "pass return_status=True to get P = I there instead"
        )
    return pm
