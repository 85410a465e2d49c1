"""Monte Carlo runs of impacts: sampling, streaming statistics, progress, reproducible seeds,
and Dask.

>>> import numpy as np, carom
>>> from carom import montecarlo as mc
>>> wall = mc.Impacts(v=mc.Normal([-1.0], [0.3]), normal=[1.0], mass=[1.0],
...                   restitution=mc.Uniform(0.5, 0.9))
>>> s = mc.run(wall, 100_000, seed=1, progress=False)
>>> s["v"].count.item() + s.status_counts[carom.Status.SEPARATING] == 100_000
True
"""

from __future__ import annotations

from ._chunk import ChunkError
from ._run import run
from ._samplers import Direction, Impacts, Law, LogUniform, Normal, Uniform
from ._statistics import Histogram, Statistic
from ._summary import Summary

__all__ = [
    "ChunkError",
    "Direction",
    "Histogram",
    "Impacts",
    "Law",
    "LogUniform",
    "Normal",
    "Statistic",
    "Summary",
    "Uniform",
    "run",
]
