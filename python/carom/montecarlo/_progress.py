"""Progress of a run: a bar with rate and ETA (tqdm when installed, else a line of its own on
stderr), a callback, or nothing."""

from __future__ import annotations

import sys
import time


class _Null:
    def update(self, done: int) -> None:
        pass

    def close(self) -> None:
        pass


class _Callback:
    def __init__(self, f, total: int):
        self.f, self.total, self.t0 = f, total, time.perf_counter()

    def update(self, done: int) -> None:
        self.f(done, self.total, time.perf_counter() - self.t0)

    def close(self) -> None:
        pass


class _Line:
    """``[#####.....] 52% 5.2e+06/1e+07 3.1e+06/s ETA 1.6 s`` rewritten in place."""

    def __init__(self, total: int, desc: str, stream):
        self.total, self.desc, self.stream = total, desc, stream
        self.t0 = time.perf_counter()
        self.last = 0.0

    def update(self, done: int) -> None:
        now = time.perf_counter()
        if done < self.total and now - self.last < 0.2:
            return
        self.last = now
        el = now - self.t0
        rate = done / el if el > 0 else 0.0
        frac = done / self.total
        eta = (self.total - done) / rate if rate > 0 else float("inf")
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        self.stream.write(
            f"\r{self.desc} [{bar}] {100 * frac:3.0f}% {done:.3g}/{self.total:.3g} "
            f"{rate:.3g}/s ETA {eta:.1f} s "
        )
        self.stream.flush()

    def close(self) -> None:
        self.stream.write("\n")
        self.stream.flush()


class _Tqdm:
    def __init__(self, total: int, desc: str):
        from tqdm.auto import tqdm

        self.bar = tqdm(total=total, desc=desc, unit="sample", unit_scale=True, smoothing=0.1)
        self.done = 0

    def update(self, done: int) -> None:
        self.bar.update(done - self.done)
        self.done = done

    def close(self) -> None:
        self.bar.close()


def progress_for(progress, total: int, desc: str = "carom.montecarlo"):
    """``progress``: None (a bar when stderr is a terminal), True, False, or a callable
    ``(done, total, elapsed_seconds)`` called after each chunk."""
    if progress is None:
        progress = sys.stderr.isatty()
    if callable(progress) and not isinstance(progress, bool):
        return _Callback(progress, total)
    if not progress:
        return _Null()
    try:
        return _Tqdm(total, desc)
    except ImportError:
        return _Line(total, desc, sys.stderr)
