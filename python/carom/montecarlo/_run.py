"""``carom.montecarlo.run``: a Monte Carlo run of impacts, chunk by chunk."""

from __future__ import annotations

import numbers
import time

import numpy as np

from ._chunk import Plan, compute, status_names
from ._progress import progress_for
from ._statistics import Statistic
from ._summary import Summary

#: Samples per chunk by default: a chunk's fixed cost (its generator, the calls, the merge:
#: about 0.1 ms) a few per cent of the cheapest impacts' time, and its operands tens of MB
#: (40 MB for m = 6 point masses).
CHUNK = 1 << 18


def _check_seed(seed):
    if isinstance(seed, bool) or not (
        isinstance(seed, numbers.Integral)
        or (
            isinstance(seed, (list, tuple))
            and all(isinstance(s, numbers.Integral) and not isinstance(s, bool) for s in seed)
        )
    ):
        raise TypeError(f"seed must be a non-negative int (or a sequence of them), got {seed!r}")
    if any(int(s) < 0 for s in np.atleast_1d(seed)):
        raise ValueError(f"seed must be non-negative, got {seed!r}")
    return int(seed) if isinstance(seed, numbers.Integral) else tuple(int(s) for s in seed)


def _check_count(name, x, allow_none=False):
    if x is None and allow_none:
        return None
    if isinstance(x, bool) or not isinstance(x, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {x!r}")
    if x <= 0:
        raise ValueError(f"{name} must be > 0, got {x}")
    return int(x)


def _check_bins(bins):
    if bins is None:
        return None
    if isinstance(bins, dict):
        return {str(k): _check_bins(v) for k, v in bins.items()}
    if isinstance(bins, numbers.Integral) and not isinstance(bins, bool):
        if bins < 1:
            raise ValueError(f"bins must be >= 1, got {bins}")
        return int(bins)
    e = np.asarray(bins, dtype=float)
    if e.ndim != 1 or len(e) < 2 or not np.all(np.isfinite(e)) or np.any(np.diff(e) <= 0):
        raise ValueError(
            "bins: edges must be a 1-D array of at least two finite, increasing values"
        )
    return e


def _check_observe(observe):
    if observe is None:
        return None
    if not isinstance(observe, dict) or not observe:
        raise TypeError("observe must be a non-empty dict {name: callable(result) -> array}")
    for k, f in observe.items():
        if not isinstance(k, str) or not callable(f):
            raise TypeError(f"observe[{k!r}] must be a callable, keyed by a str name")
    return dict(observe)


def run(
    sample,
    n,
    *,
    evaluate=None,
    observe=None,
    seed=0,
    chunk=None,
    bins=None,
    quantiles=False,
    progress=None,
    client=None,
    keep=None,
    fused=None,
) -> Summary:
    """Monte Carlo run: ``n`` samples, drawn, evaluated and reduced to statistics chunk by
    chunk, in memory O(chunk) whatever ``n``.

    Parameters
    ----------
    sample : callable or :class:`Impacts`
        ``sample(rng, size) -> dict`` of keyword arguments for ``evaluate`` (``size``
        samples; ``rng`` a ``numpy.random.Generator``), e.g. ``{"v": ..., "normal": ...}``
        for :func:`carom.impact`; or a built-in sampler (:class:`Impacts`), drawn in the core.
    n : int
        Number of samples (> 0).
    evaluate : callable, default :func:`carom.impact`
        Called as ``evaluate(**sample(rng, size))``; :func:`carom.events.simulate` makes each
        sample a whole event-driven run.
    observe : dict, optional
        ``{name: callable(result) -> array (size,) or (size, ...)}``, the observables. Default:
        every numeric field of the result — for :func:`carom.impact`, ``v``, ``dv``, ``mu``,
        ``lam`` (with bilateral rows), ``energy_error`` and ``cond`` over the impacts whose
        status is ``OK`` (``summary.status_counts`` counts the others); for a
        :class:`carom.events.Run`, ``q``, ``v``, ``t``, ``events`` and ``energy_error`` of every
        system (``summary.outcome_counts``). Non-finite values are left out and counted
        (``Statistic.missing``).
    seed : int or sequence of int
        A callable sampler's chunk ``i`` draws from ``SeedSequence(seed).spawn(...)[i]``'s
        PCG64 stream (an :class:`Impacts` sampler draws impact ``j`` from a stream of its own,
        keyed by ``seed`` and ``j``), and the chunks' statistics merge in chunk order: the
        same ``seed``, ``n`` and ``chunk`` give the same bits on any number of threads,
        locally or on Dask.
    chunk : int, default 262144
        Samples per chunk (the last may be shorter).
    bins : int, array or dict, optional
        Histograms: edges shared by every observable (an array), or ``bins`` even bins over
        the range chunk 0 sees (an int; values outside later count in ``under``/``over``), or
        ``{name: int or edges}`` per observable. One set of edges serves all of an
        observable's components.
    quantiles : bool or list of str
        Keep a quantile digest (all observables, or those named): :meth:`Statistic.quantile`.
    progress : bool or callable, optional
        A bar with rate and ETA on stderr (tqdm when installed); default on when stderr is a
        terminal. A callable is called as ``progress(done, n, elapsed_seconds)`` after each
        chunk.
    client : dask.distributed.Client, optional
        Run the chunks as tasks on its workers (chunk 0 first, then a bounded number in
        flight), merged in chunk order: the same Summary as a local run.
    keep : path, optional
        A directory to write every sample's observables into, one Parquet file per chunk
        (needs pyarrow), with the sample's index and status.
    fused : bool, optional
        Whether a chunk of impacts may be struck and reduced in the core block by block,
        without its outputs in memory — and, with an :class:`Impacts` sampler, drawn there
        too — whenever nothing asks for the outputs themselves (``observe``, ``keep``,
        ``quantiles``, another ``evaluate``; the default). ``False`` calls ``evaluate`` and
        reduces its result; either gives the same bits.

    Returns
    -------
    Summary

    Raises
    ------
    TypeError, ValueError
        For bad arguments, naming them.
    ChunkError
        When a chunk fails (the sampler, the evaluation or an observer raised, or returned the
        wrong shapes): names the chunk and its samples, the cause chained. No partial Summary
        is returned; Ctrl-C stops the run (and its Dask tasks) and raises KeyboardInterrupt.
    """
    from ._samplers import Impacts

    n = _check_count("n", n)
    chunk = _check_count("chunk", chunk, allow_none=True) or min(n, CHUNK)
    seed = _check_seed(seed)
    if not callable(sample):
        raise TypeError(
            f"sample must be a callable (rng, size) -> dict or a sampler, got {sample!r}"
        )
    if evaluate is None:
        from .._impact import impact as evaluate
    elif not callable(evaluate):
        raise TypeError(f"evaluate must be callable, got {evaluate!r}")
    if not (isinstance(quantiles, bool) or all(isinstance(q, str) for q in quantiles)):
        raise TypeError("quantiles must be a bool or a list of observable names")
    if not isinstance(quantiles, bool):
        quantiles = frozenset(quantiles)
    if client is not None and not hasattr(client, "submit"):
        raise TypeError(f"client must be a dask.distributed.Client, got {client!r}")
    if keep is not None:
        from ._keep import prepare

        keep = prepare(keep)
    del Impacts
    plan = Plan(
        sample=sample,
        evaluate=evaluate,
        observe=_check_observe(observe),
        seed=seed,
        n=n,
        chunk=chunk,
        bins=_check_bins(bins),
        quantiles=quantiles,
        keep=keep,
        fused=None if fused is None else bool(fused),
    )
    return _drive(plan, client, progress)


def _drive(plan: Plan, client, progress) -> Summary:
    bar = progress_for(progress, plan.n)
    t0 = time.perf_counter()
    stats: dict[str, Statistic] = {}
    tally = None
    kind = None
    done = 0
    workers = None
    try:
        first = compute(plan, 0, {})
        edges = dict(first.edges)
        if client is not None:
            from ._distributed import parts, worker_count

            workers = worker_count(client)
            rest = parts(client, plan, edges, 1)
        else:
            rest = (compute(plan, i, edges) for i in range(1, plan.chunks))
        for part in _chain(first, rest):
            if part.index == 0:
                kind = status_names(part.counted)
                for name, shape in part.shapes.items():
                    stats[name] = Statistic(name, shape, part.edges.get(name), _wants(plan, name))
                tally = np.zeros(256, np.uint64) if part.tally is not None else None
            _merge(plan, stats, part)
            if tally is not None and part.tally is not None:
                tally += part.tally
            done += part.size
            bar.update(done)
    finally:
        bar.close()
    return Summary(
        n=plan.n,
        seed=plan.seed,
        chunk=plan.chunk,
        stats=stats,
        tally=tally,
        kind=kind,
        elapsed=time.perf_counter() - t0,
        workers=workers,
    )


def _chain(first, rest):
    yield first
    yield from rest


def _wants(plan: Plan, name: str) -> bool:
    q = plan.quantiles
    return q if isinstance(q, bool) else name in q


def _merge(plan: Plan, stats: dict, part) -> None:
    if set(part.shapes) != set(stats):
        raise _mismatch(plan, part, f"observables {sorted(part.shapes)}, chunk 0 {sorted(stats)}")
    for name, r in part.stats.items():
        s = stats[name]
        if part.shapes[name] != s.shape:
            raise _mismatch(
                plan, part, f"observable {name!r} of shape {part.shapes[name]}, chunk 0 {s.shape}"
            )
        s.merge(r)


def _mismatch(plan, part, what):
    from ._chunk import ChunkError

    r = plan.rows(part.index)
    return ChunkError(
        f"chunk {part.index} (samples {r.start}..{r.stop - 1}): {what}: every chunk must "
        "observe the same things",
        part.index,
    )
