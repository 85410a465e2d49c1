"""The per-sample outputs of a run, kept as they stream: one Parquet file per chunk in a
directory (``chunk-000000.parquet``, …), written by whichever process computed the chunk.
``pyarrow.parquet.read_table(directory)`` (or ``pandas.read_parquet``) reads them as one
table, in chunk order."""

from __future__ import annotations

import os

import numpy as np


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:  # pragma: no cover - exercised without pyarrow
        raise ImportError(
            "keep= writes Parquet and needs pyarrow: pip install 'carom[montecarlo]'"
        ) from exc
    return pa, pq


def prepare(path) -> str:
    """Check pyarrow is there and the directory can be made (before any chunk runs)."""
    _pyarrow()
    path = os.fspath(path)
    os.makedirs(path, exist_ok=True)
    stale = [f for f in os.listdir(path) if f.startswith("chunk-") and f.endswith(".parquet")]
    if stale:
        raise FileExistsError(
            f"keep: {path!r} already holds {len(stale)} chunk files of an earlier run; "
            "give an empty or new directory"
        )
    return path


def write_part(path: str, i: int, start: int, kept: dict, status, counted) -> None:
    pa, pq = _pyarrow()
    size = next(iter(kept.values()))[0].shape[0] if kept else len(status)
    cols = {"sample": pa.array(np.arange(start, start + size, dtype=np.int64))}
    if status is not None:
        cols[counted] = pa.array(status)
    for name, (x, shape) in kept.items():
        if not shape:
            cols[name] = pa.array(x[:, 0])
            continue
        for j in range(x.shape[1]):
            idx = np.unravel_index(j, shape)
            cols[name + "[" + ",".join(map(str, idx)) + "]"] = pa.array(x[:, j])
    tmp = os.path.join(path, f".chunk-{i:06d}.parquet.tmp")
    pq.write_table(pa.table(cols), tmp)
    os.replace(tmp, os.path.join(path, f"chunk-{i:06d}.parquet"))
