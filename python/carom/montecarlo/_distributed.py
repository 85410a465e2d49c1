"""Chunks as tasks on a ``dask.distributed.Client``'s workers, a bounded number in flight,
their statistics handed back in chunk order."""

from __future__ import annotations

from ._chunk import Plan, compute


def parts(client, plan: Plan, edges: dict, first: int, window: int | None = None):
    """Yield the parts of chunks ``first, first + 1, …`` in order, computed on the workers."""
    import uuid

    from dask.distributed import as_completed

    token = uuid.uuid4().hex

    workers = max(1, len(client.scheduler_info().get("workers", {})))
    window = window or 2 * workers + 1
    todo = iter(range(first, plan.chunks))
    running = {}
    done: dict = {}
    nxt = first

    def submit():
        i = next(todo, None)
        if i is not None:
            f = client.submit(compute, plan, i, edges, key=f"carom-chunk-{token}-{i}", pure=False)
            running[f] = i
            pending.add(f)

    pending = as_completed()
    try:
        for _ in range(window):
            submit()
        for f in pending:
            i = running.pop(f)
            done[i] = f.result()  # a chunk's error is raised here, at once
            f.release()
            submit()
            while nxt in done:
                yield done.pop(nxt)
                nxt += 1
    finally:
        if running:
            client.cancel(list(running))


def worker_count(client) -> int:
    return len(client.scheduler_info().get("workers", {}))
