"""Checking and broadcasting the arguments of an impact call.

Shared by the Rust-backed :func:`carom.impact` and the NumPy oracle :mod:`carom.reference`, so
both raise the same errors and see the same batch: ``TypeError`` for an argument of the wrong
type (a string or an object array where an array of numbers belongs, a float for
``threads``), ``ValueError`` for a wrong value (shapes, ranges, unknown names). Every operand
comes out as a 2-D array ``(rows, core)`` with contiguous rows (C-contiguous, or a view of a
larger array read in place) whose ``rows`` is either the batch size ``N`` (one entry per
impact) or 1 (shared by the whole batch, so the core can factor it once).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from ._result import Impact

_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))
_SQRT_EPS = {d: float(np.sqrt(np.finfo(d).eps)) for d in _FLOATS}

METHODS = ("auto", "reflect", "schur", "kkt")
PRECISIONS = ("working", "extended")
OPTIONAL_OUTPUTS = ("dv", "lam", "energy_error", "cond")
ALL_OUTPUTS = (True, True, True, True)
#: The fields of :class:`carom.Impact` and the core's outputs, in order.
FIELDS = ("v", "dv", "mu", "lam", "status", "energy_error", "cond")
_REQUIRED = ("v", "mu", "status")


def check_options(method, precision, threads) -> int:
    """``method`` and ``precision`` checked; ``threads`` as the core takes it (0: all)."""
    for name, value, allowed in (("method", method, METHODS), ("precision", precision, PRECISIONS)):
        if not isinstance(value, str):
            raise TypeError(f"{name} must be a str, one of {allowed}, got {type(value).__name__}")
        if value not in allowed:
            raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
    if threads is None:
        return 0
    if isinstance(threads, (bool, np.bool_)) or not isinstance(threads, (int, np.integer)):
        raise TypeError(f"threads must be a positive integer or None, got {type(threads).__name__}")
    if threads < 1:
        raise ValueError(f"threads must be a positive integer or None, got {int(threads)}")
    return int(threads)


def check_extended(method: str, precision: str, dtype) -> None:
    """Double-double (``precision="extended"`` for float64) exists for the reflection only."""
    if method in ("schur", "kkt") and precision == "extended" and dtype == np.float64:
        raise ValueError(
            f"precision='extended' for float64 (double-double) is available for "
            f"method='reflect' only, got method={method!r}"
        )


def check_outputs(outputs) -> tuple[bool, bool, bool, bool]:
    """Which of :data:`OPTIONAL_OUTPUTS` to compute."""
    if outputs is None:
        return ALL_OUTPUTS
    if isinstance(outputs, str):
        outputs = (outputs,)
    try:
        names = list(outputs)
    except TypeError:
        raise TypeError(
            f"outputs must be a sequence of str, got {type(outputs).__name__}"
        ) from None
    odd = [type(x).__name__ for x in names if not isinstance(x, str)]
    if odd:
        raise TypeError(f"outputs must be a sequence of str, got an item of type {odd[0]}")
    unknown = set(names) - set(OPTIONAL_OUTPUTS) - set(_REQUIRED)
    if unknown:
        raise ValueError(
            f"outputs must name some of {OPTIONAL_OUTPUTS} (v, mu and status are always "
            f"returned), got {sorted(unknown)}"
        )
    return tuple(name in names for name in OPTIONAL_OUTPUTS)  # type: ignore[return-value]


def check_out(out, p: Problem, want) -> dict[str, np.ndarray | None]:
    """The arrays of ``out`` (a :class:`carom.Impact`) to write, flat, by field name:
    ``None`` for an optional output not given or not asked for. Their memory is not
    checked here (see the callers)."""
    if not isinstance(out, Impact):
        raise TypeError(f"out must be a carom.Impact, got {type(out).__name__}")
    b = p.batch_shape
    shapes = (b + (p.m,), b + (p.m,), b, b + (p.k,), b, b, b)
    flat: dict[str, np.ndarray | None] = {}
    for name, shape, a in zip(FIELDS, shapes, out, strict=True):
        asked = name in _REQUIRED or want[OPTIONAL_OUTPUTS.index(name)]
        if a is None or not asked:
            if name in _REQUIRED:
                raise ValueError(f"out.{name} is required")
            flat[name] = None
            continue
        dtype = np.dtype(np.uint8) if name == "status" else p.dtype
        if not isinstance(a, np.ndarray) or a.dtype != dtype:
            got = f"dtype {a.dtype}" if isinstance(a, np.ndarray) else type(a).__name__
            raise TypeError(f"out.{name} must be a {dtype} array, got {got}")
        if a.shape != shape or not a.flags.c_contiguous or not a.flags.writeable:
            raise ValueError(
                f"out.{name} must be a writeable C-contiguous {dtype} array of shape "
                f"{shape}, got {a.dtype} {a.shape}"
                + ("" if a.flags.writeable else ", read-only")
                + ("" if a.flags.c_contiguous else ", not C-contiguous")
            )
        flat[name] = a.reshape(-1)
    return flat


def written(out, want):
    """``out``'s arrays as the result: ``None`` for an optional output not written (not
    given, or not asked for)."""
    return out._replace(
        **{
            name: None
            for name, asked in zip(OPTIONAL_OUTPUTS, want, strict=True)
            if not asked or getattr(out, name) is None
        }
    )


def _square(a: np.ndarray) -> bool:
    return a.ndim >= 2 and a.shape[-1] == a.shape[-2]


_MASS_HINT = "; mass is the diagonal (..., m); for a full matrix pass mass_matrix="


def check_tol(admissible_tol, dtype) -> float:
    """``admissible_tol`` as a float (default ``sqrt(eps)`` of ``dtype``)."""
    if admissible_tol is None:
        return _SQRT_EPS[dtype]
    if isinstance(admissible_tol, bool) or not isinstance(admissible_tol, numbers.Real):
        raise TypeError(
            f"admissible_tol must be a real number or None, got {type(admissible_tol).__name__}"
        )
    try:
        tol = float(admissible_tol)
    except OverflowError:
        tol = math.inf
    if not (tol >= 0 and math.isfinite(tol)):
        raise ValueError(f"admissible_tol must be a finite number >= 0, got {tol!r}")
    return tol


@dataclass(frozen=True)
class Problem:
    """A validated, flattened batch of impact problems."""

    batch_shape: tuple[int, ...]
    n: int  # number of impacts, prod(batch_shape)
    m: int  # degrees of freedom
    k: int  # bilateral rows
    dtype: np.dtype
    v: np.ndarray  # (N|1, m)
    normal: np.ndarray  # (N|1, m)
    mass: np.ndarray | None  # (N|1, m) diagonal masses
    mass_matrix: np.ndarray | None  # (N|1, m*m)
    bilateral: np.ndarray | None  # (N|1, k*m), None when k == 0
    restitution: np.ndarray  # (N|1,)
    admissible_tol: float


def _as_array(x, name: str) -> np.ndarray:
    if x is None:
        raise TypeError(f"{name} is required (an array), got None")
    if isinstance(x, (str, bytes)):
        raise TypeError(f"{name} must be an array of real numbers, got {type(x).__name__}")
    try:
        a = np.asarray(x)
    except ValueError as exc:  # ragged lists and the like
        raise ValueError(f"{name} could not be converted to an array: {exc}") from None
    except Exception as exc:
        raise TypeError(f"{name} could not be converted to an array: {exc}") from None
    kind = a.dtype.kind
    if kind == "f":
        if a.dtype.itemsize < 4:
            a = a.astype(np.float32)
        elif a.dtype.itemsize > 8:
            a = a.astype(np.float64)
    elif kind in "biu":
        a = a.astype(np.float64)
    elif kind == "O":
        raise TypeError(f"{name} must be an array of real numbers, got an object array")
    else:
        raise TypeError(f"{name} must be a real floating or integer array, got dtype {a.dtype}")
    return a


def _need_ndim(a: np.ndarray, name: str, ndim: int, what: str) -> None:
    if a.ndim < ndim:
        raise ValueError(f"{name} must have shape {what}, got shape {a.shape}")


def _contiguous(a: np.ndarray, dtype) -> np.ndarray:
    """``a`` as a C-contiguous, aligned array of ``dtype`` (a copy only if it is not)."""
    flags = a.flags
    if flags.c_contiguous and flags.aligned and a.dtype == dtype:
        return a  # the common case, without np.require's few µs
    return np.require(a, dtype=dtype, requirements=["C", "A"])


def _rows(a: np.ndarray, dtype) -> np.ndarray:
    """``a`` (2-D) itself if the core can read it in place — of ``dtype``, aligned, each row
    contiguous, the rows at a positive stride (C-contiguous, or a view of some columns of a
    larger array) — else a C-contiguous copy."""
    flags = a.flags
    if flags.c_contiguous and flags.aligned and a.dtype == dtype:
        return a
    size = a.itemsize
    in_place = (
        a.dtype == dtype
        and flags.aligned
        and (a.shape[1] <= 1 or a.strides[1] == size)
        and a.strides[0] > 0
        and a.strides[0] % size == 0
        and a.strides[0] >= a.shape[1] * size
    )
    return a if in_place else _contiguous(a, dtype)


def _flatten(a: np.ndarray, core_ndim: int, batch_shape, n: int, dtype) -> np.ndarray:
    """``a`` (batch..., core...) as a (N|1, prod(core)) array of ``dtype`` whose rows are
    contiguous (C-contiguous, or a view with its rows in place: no copy)."""
    core = a.shape[a.ndim - core_ndim :]
    size = math.prod(core)
    own = a.shape[: a.ndim - core_ndim]
    if math.prod(own) == 1:
        return _contiguous(a.reshape(1, size), dtype)
    if own == tuple(batch_shape):  # the common case: no broadcasting needed
        return _rows(a.reshape(n, size), dtype)
    full = np.broadcast_to(a, tuple(batch_shape) + core).reshape(n, size)
    return _contiguous(full, dtype)


def prepare(
    v,
    normal,
    *,
    mass=None,
    mass_matrix=None,
    bilateral=None,
    restitution=1.0,
    admissible_tol=None,
    need_v: bool = True,
) -> Problem:
    """Validate the arguments of an impact call and flatten them to one batch."""
    if (mass is None) == (mass_matrix is None):
        raise ValueError(
            "give exactly one of mass (..., m) or mass_matrix (..., m, m); got "
            + ("both" if mass is not None else "neither")
        )
    arrays: dict[str, np.ndarray] = {}
    if need_v:
        arrays["v"] = _as_array(v, "v")
        _need_ndim(arrays["v"], "v", 1, "(..., m)")
    arrays["normal"] = _as_array(normal, "normal")
    _need_ndim(arrays["normal"], "normal", 1, "(..., m)")
    m = arrays["normal"].shape[-1]
    if m == 0:
        raise ValueError("normal must have at least one component (m >= 1), got shape (..., 0)")

    if mass is not None:
        arrays["mass"] = _as_array(mass, "mass")
        _need_ndim(arrays["mass"], "mass", 1, "(..., m)")
        if arrays["mass"].shape[-1] != m:
            raise ValueError(
                f"mass has shape {arrays['mass'].shape} but normal has shape "
                f"{arrays['normal'].shape}: the last dimensions (m) must agree"
                + _MASS_HINT
                * _square(arrays["mass"])
            )
    else:
        mm = arrays["mass_matrix"] = _as_array(mass_matrix, "mass_matrix")
        _need_ndim(mm, "mass_matrix", 2, "(..., m, m)")
        if mm.shape[-1] != mm.shape[-2] or mm.shape[-1] != m:
            raise ValueError(
                f"mass_matrix has shape {mm.shape} but normal has shape "
                f"{arrays['normal'].shape}: mass_matrix must be (..., m, m) with m = {m}"
            )
    if need_v and arrays["v"].shape[-1] != m:
        raise ValueError(
            f"v has shape {arrays['v'].shape} but normal has shape {arrays['normal'].shape}: "
            "the last dimensions (m) must agree"
        )
    k = 0
    empty_rows_batch: tuple[int, ...] = ()
    if bilateral is not None:
        g = _as_array(bilateral, "bilateral")
        _need_ndim(g, "bilateral", 2, "(..., k, m)")
        if g.shape[-1] != m:
            raise ValueError(
                f"bilateral has shape {g.shape} but normal has shape {arrays['normal'].shape}: "
                f"bilateral must be (..., k, m) with m = {m}"
            )
        k = g.shape[-2]
        empty_rows_batch = g.shape[:-2]  # k = 0 rows still take part in broadcasting
        if k >= m:
            raise ValueError(
                f"bilateral has shape {g.shape}: k = {k} rows leave no freedom for m = {m} "
                "(need k < m, independent rows)"
            )
        if k > 0:
            arrays["bilateral"] = g

    e = _as_array(restitution, "restitution")
    if e.ndim == 0:
        if not 0.0 <= float(e) <= 1.0:
            raise ValueError(f"restitution must lie in [0, 1], got {float(e)!r}")
    elif e.size and not np.all((e >= 0) & (e <= 1)):
        first = int(np.flatnonzero(~((e >= 0) & (e <= 1)))[0])
        idx = tuple(int(i) for i in np.unravel_index(first, e.shape))
        raise ValueError(f"restitution must lie in [0, 1], got {e[idx].item()!r} at index {idx}")

    floats = {a.dtype for a in arrays.values() if a.dtype in _FLOATS}
    if len(floats) == 1:
        dtype = floats.pop()
    else:
        dtype = np.dtype(np.result_type(*floats)) if floats else np.dtype(np.float64)

    core_ndim = {"v": 1, "normal": 1, "mass": 1, "mass_matrix": 2, "bilateral": 2}
    shapes = {name: a.shape[: a.ndim - core_ndim[name]] for name, a in arrays.items()}
    shapes["restitution"] = e.shape
    if k == 0 and empty_rows_batch:
        shapes["bilateral"] = empty_rows_batch
    try:
        distinct = set(shapes.values()) - {()}
        if len(distinct) <= 1:  # all equal (or scalar): nothing to work out
            batch_shape = distinct.pop() if distinct else ()
        else:
            batch_shape = np.broadcast_shapes(*shapes.values())
    except ValueError:
        listed = ", ".join(f"{name} {s}" for name, s in shapes.items())
        square = "mass" in arrays and _square(arrays["mass"])
        raise ValueError(
            f"the batch dimensions do not broadcast: {listed}" + _MASS_HINT * square
        ) from None
    n = math.prod(batch_shape)

    flat = {name: _flatten(a, core_ndim[name], batch_shape, n, dtype) for name, a in arrays.items()}
    if n != 1 and all(a.shape[0] == 1 for a in flat.values()) and e.size == 1:
        # Only an empty operand (bilateral with k = 0 rows) carries the batch shape.
        key = "v" if need_v else "normal"
        flat[key] = _contiguous(np.broadcast_to(flat[key], (n, m)), dtype)
    tol = check_tol(admissible_tol, dtype)
    return Problem(
        batch_shape=tuple(batch_shape),
        n=n,
        m=m,
        k=k,
        dtype=dtype,
        v=flat["v"] if "v" in flat else np.zeros((1, m), dtype),
        normal=flat["normal"],
        mass=flat.get("mass"),
        mass_matrix=flat.get("mass_matrix"),
        bilateral=flat.get("bilateral"),
        restitution=(
            np.full(1, e, dtype)
            if e.ndim == 0
            else _flatten(e.reshape(e.shape + (1,)), 1, batch_shape, n, dtype).reshape(-1)
        ),
        admissible_tol=tol,
    )
