"""The public entry points backed by the Rust core."""

from __future__ import annotations

import numpy as np

from . import _core
from ._inputs import Problem, prepare
from ._result import Impact
from ._status import Status

METHODS = ("auto", "reflect", "schur", "kkt")
PRECISIONS = ("working", "extended")
OPTIONAL_OUTPUTS = ("dv", "lam", "energy_error", "cond")
_STATUS = list(Status)


_ALL_OUTPUTS = (True, True, True, True)


def _check_outputs(outputs) -> tuple[bool, bool, bool, bool]:
    if outputs is None:
        return _ALL_OUTPUTS
    if isinstance(outputs, str):
        outputs = (outputs,)
    names = set(outputs)
    unknown = names - set(OPTIONAL_OUTPUTS) - {"v", "mu", "status"}
    if unknown:
        raise ValueError(
            f"outputs must name some of {OPTIONAL_OUTPUTS} (v, mu and status are always "
            f"returned), got {sorted(unknown)}"
        )
    return tuple(name in names for name in OPTIONAL_OUTPUTS)  # type: ignore[return-value]


def _check_options(method: str, precision: str, threads) -> int:
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if threads is None:
        return 0
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"threads must be a positive integer or None, got {threads!r}")
    return int(threads)


def _mass_of(p: Problem) -> tuple[np.ndarray, bool]:
    return (p.mass, False) if p.mass is not None else (p.mass_matrix, True)


def impact(
    v,
    normal,
    *,
    mass=None,
    mass_matrix=None,
    bilateral=None,
    restitution=1.0,
    method: str = "auto",
    precision: str = "working",
    admissible_tol: float | None = None,
    threads: int | None = None,
    outputs=None,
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
    ``energy_error = 0`` and ``cond = 0``. ``ValueError`` is raised only for what is wrong
    with the call as a whole (shapes, dtypes, options, restitution outside [0, 1]).
    float32 inputs give float32 results; integers are converted to float64.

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
        want = _ALL_OUTPUTS if outputs is None else _check_outputs(outputs)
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
                return _written(out, want)
            vp, dv, mu, lam, status, energy, cond = direct
            if type(status) is int:
                status = _STATUS[status]
            return Impact(vp, dv, mu, lam, status, energy, cond)
    nthreads = _check_options(method, precision, threads)
    want = _check_outputs(outputs)
    p = prepare(
        v,
        normal,
        mass=mass,
        mass_matrix=mass_matrix,
        bilateral=bilateral,
        restitution=restitution,
        admissible_tol=admissible_tol,
    )
    if method in ("schur", "kkt") and precision == "extended" and p.dtype == np.float64:
        raise ValueError(
            f"precision='extended' for float64 (double-double) is available for "
            f"method='reflect' only, got method={method!r}"
        )
    mass_arr, dense = _mass_of(p)
    args = (
        p.v,
        p.normal,
        mass_arr,
        dense,
        p.bilateral,
        p.restitution.reshape(-1, 1),
        method,
        precision,
        p.admissible_tol,
        nthreads,
    )
    if out is not None:
        return _into(p, args, out, want)
    run = _core.impact_f32 if p.dtype == np.float32 else _core.impact_f64
    return _package(p, run(*args, want), want)


def _into(p: Problem, args, out, want) -> Impact:
    """Solve into the caller's arrays (see ``out`` of :func:`impact`)."""
    if not isinstance(out, Impact):
        raise ValueError(f"out must be a carom.Impact, got {type(out).__name__}")
    b = p.batch_shape
    shapes = {
        "v": b + (p.m,),
        "dv": b + (p.m,),
        "mu": b,
        "lam": b + (p.k,),
        "status": b,
        "energy_error": b,
        "cond": b,
    }
    flat = {}
    for name, shape in shapes.items():
        a = getattr(out, name)
        asked = name in ("v", "mu", "status") or want[OPTIONAL_OUTPUTS.index(name)]
        if a is None or not asked:
            if name in ("v", "mu", "status"):
                raise ValueError(f"out.{name} is required")
            flat[name] = None
            continue
        dtype = np.dtype(np.uint8) if name == "status" else p.dtype
        if (
            not isinstance(a, np.ndarray)
            or a.shape != shape
            or a.dtype != dtype
            or not a.flags.c_contiguous
            or not a.flags.writeable
        ):
            got = f"{a.dtype} {a.shape}" if isinstance(a, np.ndarray) else type(a).__name__
            raise ValueError(
                f"out.{name} must be a writeable C-contiguous {dtype} array of shape "
                f"{shape}, got {got}"
            )
        flat[name] = a.reshape(-1)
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
    return _written(out, want)


def _written(out: Impact, want) -> Impact:
    """``out``'s arrays as the result: ``None`` for an optional output not written (not
    given, or not asked for)."""
    return out._replace(
        **{
            name: None
            for name, asked in zip(OPTIONAL_OUTPUTS, want, strict=True)
            if not asked or getattr(out, name) is None
        }
    )


def _package(p: Problem, out, want=(True, True, True, True)) -> Impact:
    v, dv, mu, lam, status, energy_error, cond = out
    b = p.batch_shape

    def shaped(a, core=(), on=True):
        if not on:
            return None
        a = a.reshape(b + core)
        return a.item() if a.ndim == 0 else a  # one impact: Python scalars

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
    normal,
    *,
    mass=None,
    mass_matrix=None,
    bilateral=None,
    restitution=1.0,
    return_status: bool = False,
    threads: int | None = None,
):
    """The impact map ``P`` with ``v⁺ = P v`` for every admissible approaching ``v``.

    ``P = I − (1+e) W n nᵀ / (nᵀWn)``; for ``e = 1`` it is a reflection, orthogonal in the
    kinetic metric (``Pᵀ M P = M`` on the admissible velocities). Arguments as for
    :func:`impact`, without ``v``.

    Returns
    -------
    P : ndarray, shape (..., m, m)
        The maps, in the dtype of the inputs.
    status : ndarray of uint8, shape (...)
        Only with ``return_status=True``: :class:`Status` codes; a flagged problem
        (``DEGENERATE``, ``BAD_MASS``, ``DEPENDENT``, ``NONFINITE``) gets ``P = I``. Without
        it, a flagged problem raises ``ValueError`` naming its index and status.
    """
    # Arrays the core reads as they are: straight to it (None: the general path).
    direct = _core.impact_map_direct(normal, mass, mass_matrix, bilateral, restitution, threads)
    if direct is not None:
        pm, status = direct
    else:
        nthreads = _check_options("auto", "working", threads)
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
        return pm, status
    if status.any():  # anything but Status.OK (0)
        bad = np.flatnonzero(status.reshape(-1) != Status.OK)
        idx = np.unravel_index(bad[0], status.shape) if status.shape else ()
        raise ValueError(
            f"impact_map: problem at index {tuple(int(i) for i in idx)} is "
            f"{Status(int(status.reshape(-1)[bad[0]])).name} ({bad.size} flagged in all); "
            "pass return_status=True to get P = I there instead"
        )
    return pm
