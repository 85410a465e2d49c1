"""Chunks as tasks on a ``dask.distributed.Client``'s workers — runs of consecutive chunks, a
bounded number in flight — their statistics handed back in chunk order."""

from __future__ import annotations

from ._chunk import Plan, compute_many

#: Tasks per worker thread the chunks are cut into (enough to balance the load, few enough
#: that a task's overhead stays small beside its chunks).
TASKS_PER_THREAD = 4
#: At most this many chunks a task.
MAX_PER_TASK = 64


def parts(client, plan: Plan, edges: dict, first: int):
    """Yield the parts of chunks ``first, first + 1, …`` in order, computed on the workers."""
    import uuid

    from dask.distributed import as_completed

    token = uuid.uuid4().hex
    threads = max(1, worker_threads(client))
    left = plan.chunks - first
    per = max(1, min(MAX_PER_TASK, -(-left // (TASKS_PER_THREAD * threads))))
    spans = iter([(a, min(a + per, plan.chunks)) for a in range(first, plan.chunks, per)])
    window = 2 * threads + 1
    running: dict = {}
    done: dict = {}
    nxt = first
    pending = as_completed()

    def submit():
        span = next(spans, None)
        if span is not None:
            f = client.submit(
                compute_many, plan, *span, edges, key=f"carom-chunks-{token}-{span[0]}", pure=False
            )
            running[f] = span
            pending.add(f)

    try:
        for _ in range(window):
            submit()
        for f in pending:
            running.pop(f)
            for part in f.result():  # a chunk's error is raised here, at once
                done[part.index] = part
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


def worker_threads(client) -> int:
    workers = client.scheduler_info().get("workers", {})
    return sum(int(w.get("nthreads", 1)) for w in workers.values())
