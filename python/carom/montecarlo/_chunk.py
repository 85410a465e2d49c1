"""One chunk of a run, wherever it runs (this process or a Dask worker): its samples drawn
from the stream of ``(seed, chunk)``, evaluated, observed, and reduced to statistics that
merge in chunk order."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import _core
from .._status import Status
from ._statistics import SUBSAMPLE

#: The impact fields observed by default (over the impacts whose status is OK).
IMPACT_FIELDS = ("v", "dv", "mu", "lam", "energy_error", "cond")
#: The fields of an event-driven run observed by default (every system).
RUN_FIELDS = ("q", "v", "t", "events", "energy_error")


class ChunkError(RuntimeError):
    """A chunk of a Monte Carlo run failed: ``chunk`` is its index, ``__cause__`` the error."""

    def __init__(self, message: str, chunk: int):
        super().__init__(message)
        self.chunk = chunk

    def __reduce__(self):
        return (ChunkError, (self.args[0], self.chunk))


@dataclass(frozen=True)
class Plan:
    """What every chunk of a run needs (sent whole to Dask workers)."""

    sample: Any
    evaluate: Any
    observe: dict | None
    seed: Any
    n: int
    chunk: int
    bins: Any
    quantiles: Any
    keep: str | None
    fused: bool | None = None

    @property
    def chunks(self) -> int:
        return -(-self.n // self.chunk)

    def rows(self, i: int) -> range:
        return range(i * self.chunk, min(self.n, (i + 1) * self.chunk))


@dataclass
class Part:
    """One chunk's statistics: per observable its shape and ``_core.reduce``'s columns."""

    index: int
    size: int
    shapes: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)
    edges: dict = field(default_factory=dict)
    tally: np.ndarray | None = None
    counted: str | None = None  # "status" or "outcome"


def generator(seed, i: int) -> np.random.Generator:
    """Chunk ``i``'s stream: ``SeedSequence(seed).spawn(i + 1)[i]``, made directly."""
    entropy = seed if isinstance(seed, (int, np.integer)) else list(seed)
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy, spawn_key=(i,))))


def _fail(plan: Plan, i: int, what: str, exc: BaseException | None = None):
    r = plan.rows(i)
    msg = f"chunk {i} (samples {r.start}..{r.stop - 1}): {what}"
    if exc is not None:
        msg += f": {type(exc).__name__}: {exc}"
    err = ChunkError(msg, i)
    if exc is not None:
        raise err from exc
    raise err


def _observations(plan: Plan, i: int, result) -> tuple[dict, np.ndarray | None, str | None]:
    """``{name: (values, masked)}`` and the status (or outcome) codes of the result."""
    codes, counted = None, None
    for name in ("status", "outcome"):
        c = getattr(result, name, None)
        if c is None and isinstance(result, dict):
            c = result.get(name)
        if c is not None:
            codes, counted = c, name
            break
    obs: dict = {}
    if plan.observe is not None:
        for name, f in plan.observe.items():
            try:
                obs[name] = (f(result), False)
            except Exception as exc:
                _fail(plan, i, f"observe[{name!r}] raised", exc)
        return obs, codes, counted
    masked = counted == "status"
    if isinstance(result, dict):
        items = result.items()
    elif hasattr(result, "_fields"):
        items = ((f, getattr(result, f)) for f in result._fields)
    elif dataclasses.is_dataclass(result):
        items = ((f.name, getattr(result, f.name)) for f in dataclasses.fields(result))
    else:
        _fail(
            plan,
            i,
            f"evaluate returned a {type(result).__name__}: pass observe= to say what to "
            "measure (the defaults read a carom.Impact, a carom.events.Run or a dict of arrays)",
        )
    for name, a in items:
        if name in ("status", "outcome") or a is None or not isinstance(a, np.ndarray):
            continue
        if a.dtype.kind not in "fiub" or a.ndim == 0 or a.size == 0:
            continue
        obs[name] = (a, masked)
    return obs, codes, counted


def _as_rows(plan: Plan, i: int, name: str, a, size: int) -> tuple[np.ndarray, tuple]:
    try:
        arr = np.asarray(a)
    except Exception as exc:
        _fail(plan, i, f"observable {name!r} is not an array", exc)
    if arr.dtype.kind not in "fiub":
        _fail(plan, i, f"observable {name!r} has dtype {arr.dtype}, not a number")
    if arr.ndim == 0 or arr.shape[0] != size:
        _fail(
            plan,
            i,
            f"observable {name!r} has shape {arr.shape}; it needs one row per sample, "
            f"({size}, ...)",
        )
    shape = arr.shape[1:]
    x = np.ascontiguousarray(arr.reshape(size, -1) if arr.ndim != 2 else arr, dtype=np.float64)
    if x.shape[1] == 0:
        _fail(plan, i, f"observable {name!r} has no values per sample (shape {arr.shape})")
    return x, shape


def auto_edges(x: np.ndarray, status: np.ndarray | None, bins: int) -> np.ndarray:
    """``bins`` even bins over the finite values' range (widened by 1 % each side)."""
    v = x if status is None else x[status == 0]
    v = v[np.isfinite(v)]
    if not v.size:
        lo, hi = -1.0, 1.0
    else:
        lo, hi = float(v.min()), float(v.max())
        pad = 0.01 * (hi - lo) if hi > lo else 0.5 * max(abs(lo), 1.0)
        lo, hi = lo - pad, hi + pad
    return np.linspace(lo, hi, bins + 1)


def _edges_for(plan: Plan, name: str, edges: dict):
    """The edges of ``name``: fixed, given, or ``int`` (to be made from chunk 0)."""
    if name in edges:
        return edges[name]
    b = plan.bins
    if isinstance(b, dict):
        b = b.get(name)
    return b


def _quantiles_for(plan: Plan, name: str) -> bool:
    q = plan.quantiles
    return bool(q) if isinstance(q, bool) else name in q


def _impact_edges(plan: Plan, edges: dict, names) -> list | None:
    """The edges of the default impact observables ``names`` when a chunk may be struck and
    reduced in the core, or None: something asks for the outputs themselves, or edges wait for
    chunk 0's data."""
    from .._impact import impact

    if plan.fused is False or plan.evaluate is not impact:
        return None
    if plan.observe is not None or plan.keep is not None:
        return None
    out = []
    for name in names:
        if _quantiles_for(plan, name):
            return None
        e = _edges_for(plan, name, edges)
        if isinstance(e, (int, np.integer)) and not isinstance(e, bool):
            return None
        out.append(None if e is None else np.asarray(e, dtype=float).tolist())
    return out


def _fusable(plan: Plan, edges: dict) -> list | None:
    """As :func:`_impact_edges`, for a sampler the core draws (the fused path)."""
    from ._samplers import Impacts

    s = plan.sample
    if not isinstance(s, Impacts) or not s.fusable:
        return None
    return _impact_edges(plan, edges, s.observables())


#: What :func:`carom.impact`'s checks take; a sample with other keywords is evaluated whole.
_STRUCK_KEYS = {"v", "normal", "mass", "mass_matrix", "bilateral", "restitution", "admissible_tol"}


def _impact_names(m: int, k: int) -> dict:
    """The default impact observables and their shapes for ``m`` coordinates, ``k`` rows."""
    names = {"v": (m,), "dv": (m,), "mu": ()}
    if k:
        names["lam"] = (k,)
    names.update({"energy_error": (), "cond": ()})
    return names


def _struck(plan: Plan, i: int, kwargs: dict, edges: dict, threads: int) -> Part | None:
    """The chunk's impacts struck and reduced in the core without their outputs in memory
    (the bits of ``carom.impact`` and then the reduction), or None where that cannot be."""
    from .. import _core
    from .._impact import core_args
    from .._inputs import prepare

    if not set(kwargs) <= _STRUCK_KEYS or "v" not in kwargs or "normal" not in kwargs:
        return None
    size = len(plan.rows(i))
    part = _struck_direct(plan, i, kwargs, edges, size, threads)
    if part is not None:
        return part
    p = prepare(**kwargs)
    if p.dtype != np.float64 or p.batch_shape != (size,):
        return None
    names = _impact_names(p.m, p.k)
    e = _impact_edges(plan, edges, names)
    if e is None:
        return None
    cols, tally = _core.impact_reduce(*core_args(p, threads=threads), e)
    return _part(i, size, names, cols, tally, e)


def _struck_direct(plan: Plan, i: int, kwargs: dict, edges: dict, size: int, threads: int):
    """As :func:`_struck` for arrays the core reads as they are (float64, C-contiguous, per
    impact or shared), checked there: a Python check of the chunk's arrays costs more than
    striking a few thousand impacts. None for anything else (the checked path decides)."""
    from .. import _core

    normal, g = kwargs["normal"], kwargs.get("bilateral")
    if not isinstance(normal, np.ndarray) or normal.ndim < 1:
        return None
    if g is None:
        k = 0
    elif isinstance(g, np.ndarray) and g.ndim >= 2:
        k = g.shape[-2]
    else:
        return None
    names = _impact_names(normal.shape[-1], k)
    e = _impact_edges(plan, edges, names)
    if e is None:
        return None
    r = _core.impact_reduce_direct(
        kwargs["v"],
        normal,
        kwargs.get("mass"),
        kwargs.get("mass_matrix"),
        g,
        kwargs.get("restitution", 1.0),
        kwargs.get("admissible_tol"),
        size,
        threads,
        e,
    )
    return None if r is None else _part(i, size, names, *r, e)


def _part(i, size, names: dict, cols, tally, edges) -> Part:
    part = Part(i, size, counted="status", tally=tally)
    for (name, shape), r, e in zip(names.items(), cols, edges, strict=True):
        part.shapes[name] = shape
        part.stats[name] = dict(r)
        if e is not None:
            part.edges[name] = np.asarray(e, dtype=float)
    return part


def _fused(plan: Plan, i: int, key, edges: list, threads: int) -> Part:
    rows = plan.rows(i)
    s = plan.sample
    cols, tally = s.fused(key, rows.start, len(rows), edges, threads)
    return _part(i, len(rows), s.observables(), cols, tally, edges)


def compute(plan: Plan, i: int, edges: dict, threads: int = 0) -> Part:
    """Chunk ``i``: sample, evaluate, observe, reduce (and keep the per-sample outputs); the
    core's own work (drawing, reducing) on ``threads`` threads (0: all)."""
    from ._samplers import Impacts

    rows = plan.rows(i)
    size = len(rows)
    try:
        if isinstance(plan.sample, Impacts):
            key = plan.sample.key(plan.seed)
            fused_edges = _fusable(plan, edges)
            if fused_edges is not None:
                return _fused(plan, i, key, fused_edges, threads)
            kwargs = plan.sample.draw(key, rows.start, size)
        else:
            kwargs = plan.sample(generator(plan.seed, i), size)
    except ChunkError:
        raise
    except Exception as exc:
        _fail(plan, i, "sample raised", exc)
    if not isinstance(kwargs, dict):
        _fail(plan, i, f"sample returned a {type(kwargs).__name__}, not a dict of keywords")
    try:
        part = _struck(plan, i, kwargs, edges, threads)
        if part is not None:
            return part
        result = plan.evaluate(**kwargs)
    except Exception as exc:
        _fail(plan, i, f"{getattr(plan.evaluate, '__name__', 'evaluate')} raised", exc)
    obs, codes, counted = _observations(plan, i, result)
    part = Part(i, size, counted=counted)
    status = None
    if codes is not None:
        c = np.asarray(codes)
        if c.shape != (size,):
            _fail(plan, i, f"the result's {counted} has shape {c.shape}, not ({size},)")
        status = np.ascontiguousarray(c, dtype=np.uint8)
        part.tally = _core.tally(status)
    kept = {}
    for name, (a, masked) in obs.items():
        x, shape = _as_rows(plan, i, name, a, size)
        where = status if masked else None
        e = _edges_for(plan, name, edges)
        if isinstance(e, (int, np.integer)) and not isinstance(e, bool):
            if int(e) < 1:
                raise ValueError(f"bins must be >= 1, got {e}")
            e = auto_edges(x, where, int(e))
        if e is not None:
            e = np.ascontiguousarray(e, dtype=np.float64)
            part.edges[name] = e
        r = dict(_core.reduce(x, where, e, threads))
        if _quantiles_for(plan, name):
            _subsample(x, where, r)
        part.shapes[name] = shape
        part.stats[name] = r
        kept[name] = (x, shape)
    if plan.keep is not None:
        from ._keep import write_part

        write_part(plan.keep, i, rows.start, kept, status, counted)
    return part


def compute_many(plan: Plan, first: int, stop: int, edges: dict) -> list[Part]:
    """Chunks ``first .. stop - 1`` (a Dask task): one thread each, as the worker's threads
    are Dask's to share out."""
    return [compute(plan, i, edges, threads=1) for i in range(first, stop)]


def _subsample(x: np.ndarray, where, r: dict) -> None:
    """A strided subsample of each column (the finite, kept values), with its weight."""
    step = max(1, -(-x.shape[0] // SUBSAMPLE))
    sub = x[::step]
    if where is not None:
        sub = sub[where[::step] == 0]
    cols, weights = [], []
    for j in range(x.shape[1]):
        c = sub[:, j]
        c = c[np.isfinite(c)]
        cols.append(np.sort(c))
        weights.append(float(r["count"][j]) / len(c) if len(c) else 0.0)
    r["subsample"], r["weight"] = cols, weights


def status_names(counted: str | None):
    if counted == "status":
        return Status
    if counted == "outcome":
        from ..events import Outcome

        return Outcome
    return None
