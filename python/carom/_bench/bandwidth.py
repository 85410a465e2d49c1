"""The memory-copy yardstick: copy bandwidth and the bytes carom moves per impact."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import scenes as _scenes
from .timing import best


class Copier:
    """``np.copyto`` of ``mbytes`` MB, split over ``threads`` threads (NumPy releases the GIL
    for the copy), as a callable: the yardstick of the bandwidth shares, timed alongside
    carom. ``bytes`` counts what one call reads and writes."""

    def __init__(self, mbytes: int, threads: int = 1):
        from concurrent.futures import ThreadPoolExecutor

        n = mbytes * (1 << 20) // 8
        self.src = np.ones(n)
        self.dst = np.zeros(n)
        self.bytes = 2 * 8 * n
        self.threads = max(1, int(threads))
        cuts = np.linspace(0, n, self.threads + 1).astype(int)
        self.parts = [
            (self.dst[a:b], self.src[a:b]) for a, b in zip(cuts[:-1], cuts[1:], strict=True)
        ]
        self.pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None

    def __call__(self) -> None:
        if self.pool is None:
            np.copyto(self.dst, self.src)
            return
        for f in [self.pool.submit(np.copyto, d, s) for d, s in self.parts]:
            f.result()

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown()


@dataclass(frozen=True)
class Bandwidth:
    """One copy's bytes (read + written), its best time and the threads that shared it."""

    bytes: int
    seconds: float
    threads: int

    @property
    def bytes_per_s(self) -> float:
        return self.bytes / self.seconds

    def record(self, **where) -> dict:
        """The JSON record of this yardstick; ``where`` says which scene it served."""
        return {
            "table": "bandwidth",
            **where,
            "copy_bytes": self.bytes,
            "copy_seconds": self.seconds,
            "copy_threads": self.threads,
            "copy_bytes_per_s": self.bytes_per_s,
        }


def copy_bandwidth(mbytes: int = 512, repeat: int = 5, threads: int = 1) -> Bandwidth:
    """The best of ``repeat`` copies of ``mbytes`` MB by ``np.copyto``, split over ``threads``
    threads: one core alone does not reach the machine's bandwidth. Copies of a few hundred
    MB or more, which glibc's ``memcpy`` streams past the caches (smaller ones it writes
    through them, at a lower speed)."""
    copier = Copier(mbytes, threads)
    try:
        sec, _ = best(copier, repeat)
    finally:
        copier.close()
    return Bandwidth(copier.bytes, sec, copier.threads)


def bytes_per_impact(scene: _scenes.Scene, outputs: tuple[str, ...] | None = None) -> int:
    """Bytes carom reads and writes per impact: the per-impact inputs (shared operands are
    read once per batch) plus the outputs it writes (v, dv, mu, lam, energy_error, cond in
    float64 and a status byte; ``outputs`` restricts the optional ones)."""
    m, k = scene.m, scene.k
    nbytes = scene.v.itemsize * m
    for key, a in scene.kwargs.items():
        if key in ("restitution",) and np.ndim(a) == 0:
            continue
        if not scene.is_shared(key):
            a = np.asarray(a)
            nbytes += a.itemsize * (a.size // a.shape[0])
    opt = {"dv": m, "lam": k, "energy_error": 1, "cond": 1}
    if outputs is not None:
        opt = {key: w for key, w in opt.items() if key in outputs}
    nbytes += 8 * (m + 1 + sum(opt.values())) + 1  # v, mu, optional ones, status
    return nbytes
