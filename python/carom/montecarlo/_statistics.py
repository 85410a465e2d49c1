"""One observable's statistics, merged chunk by chunk in chunk order.

Counts, extrema and histogram counts merge exactly; the mean and the sum of squared deviations
by Chan, Golub and LeVeque's pairwise formulas (the same arithmetic in the same order, so the
same bits however the chunks were computed). Quantiles come from a merging digest of a
subsample of each chunk: approximate (see :meth:`Statistic.quantile`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from .. import _core

#: Values of one column a chunk contributes to the quantile digest (a strided subsample of
#: the chunk's values: the samples are independent, so a stride is a random subsample).
SUBSAMPLE = 4096
#: The digest's compression: about this many centroids, finer towards both tails.
DELTA = 2000.0


@dataclass(frozen=True)
class Histogram:
    """Counts of an observable's finite values in bins ``[edges[i], edges[i+1])`` (the last
    bin closed), and of those below the first edge and above the last.

    ``counts`` has shape ``shape + (bins,)``; ``under`` and ``over`` the observable's shape.
    """

    edges: np.ndarray
    counts: np.ndarray
    under: np.ndarray
    over: np.ndarray

    @property
    def density(self) -> np.ndarray:
        """Counts divided by the in-range total and the bin widths: integrates to 1."""
        total = self.counts.sum(axis=-1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.counts / (total * np.diff(self.edges))


class Statistic:
    """The statistics of one observable over a run.

    Every attribute has the observable's shape per sample (a scalar for a scalar observable).
    Non-finite values (and, for the impact fields observed by default, the impacts whose status
    is not ``OK``) are left out: ``count`` is the number of values each statistic is over, and
    ``missing`` the number of non-finite values left out.
    """

    def __init__(self, name: str, shape: tuple[int, ...], edges: np.ndarray | None, quantiles):
        self.name = name
        self.shape = shape
        d = int(np.prod(shape, dtype=np.int64))
        self._d = d
        self._count = np.zeros(d, np.uint64)
        self._missing = np.zeros(d, np.uint64)
        self._mean = np.zeros(d)
        self._m2 = np.zeros(d)
        self._min = np.full(d, np.inf)
        self._max = np.full(d, -np.inf)
        self._edges = edges
        if edges is not None:
            b = len(edges) - 1
            self._hist = np.zeros((d, b), np.uint64)
            self._under = np.zeros(d, np.uint64)
            self._over = np.zeros(d, np.uint64)
        self._digests = [_Digest() for _ in range(d)] if quantiles else None

    # ---------------------------------------------------------------------------------------
    # merging

    def merge(self, part: dict) -> None:
        """Merge one chunk's reduction (``_core.reduce``'s dict, and its subsample) after the
        chunks merged so far."""
        # Chan's formulas column by column, in place (a few microseconds, not a NumPy call
        # per step)
        _core.merge_moments(
            (self._count, self._missing, self._mean, self._m2, self._min, self._max), part
        )
        if self._edges is not None:
            self._hist += part["counts"]
            self._under += part["under"]
            self._over += part["over"]
        if self._digests is not None:
            sub, weight = part["subsample"], part["weight"]
            for j, dg in enumerate(self._digests):
                dg.add(sub[j], weight[j])

    # ---------------------------------------------------------------------------------------
    # what a user reads

    def _shaped(self, a, tail=()):
        """Rows of the observable's components (each row ``tail``-shaped) in its shape."""
        a = np.asarray(a)
        return a.reshape(self.shape + tail)[()] if self.shape else a[0][()]

    def _columns(self, f):
        """``f(j)`` of each component ``j``, stacked on a last axis."""
        return np.stack([f(j) for j in range(self._d)], axis=-1)

    @property
    def count(self):
        """Number of values each statistic is over."""
        return self._shaped(self._count)

    @property
    def missing(self):
        """Number of non-finite values left out."""
        return self._shaped(self._missing)

    @property
    def mean(self):
        """Sample mean (NaN with no values)."""
        return self._shaped(np.where(self._count > 0, self._mean, np.nan))

    @property
    def var(self):
        """Sample variance, ``ddof = 1`` (NaN with fewer than two values)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            v = self._m2 / (self._count.astype(float) - 1.0)
        return self._shaped(np.where(self._count > 1, v, np.nan))

    @property
    def std(self):
        """Sample standard deviation, ``ddof = 1``."""
        return np.sqrt(self.var)

    @property
    def sem(self):
        """Standard error of the mean, ``std / sqrt(count)``."""
        return self.std / np.sqrt(self.count.astype(float) if self.shape else float(self.count))

    @property
    def min(self):
        """Smallest value (``+inf`` with no values)."""
        return self._shaped(self._min)

    @property
    def max(self):
        """Largest value (``-inf`` with no values)."""
        return self._shaped(self._max)

    def ci(self, level: float = 0.95):
        """Confidence interval ``(low, high)`` of the mean at ``level``: ``mean ± t·sem``,
        ``t`` the Student quantile with ``count − 1`` degrees of freedom (exact for normal
        samples, asymptotically right for any law with a finite variance)."""
        if not 0.0 < level < 1.0:
            raise ValueError(f"level must be in (0, 1), got {level!r}")
        df = np.atleast_1d(self._count.astype(float) - 1.0)
        t = np.array([t_quantile(0.5 + level / 2, x) if x >= 1 else np.nan for x in df])
        half = self._shaped(t) * self.sem
        return self.mean - half, self.mean + half

    @property
    def histogram(self) -> Histogram:
        """The histogram of the values (``run(..., bins=...)``)."""
        if self._edges is None:
            raise ValueError(f"{self.name!r} has no histogram: pass bins= to carom.montecarlo.run")
        return Histogram(
            self._edges.copy(),
            self._shaped(self._hist, (-1,)),
            self._shaped(self._under),
            self._shaped(self._over),
        )

    def quantile(self, q):
        """Quantiles ``q`` (a number or array in [0, 1]), approximate.

        From the digest of ``run(..., quantiles=True)``: a subsample of up to 4096 values of
        each chunk, merged in chunk order into about 2000 centroids, finer at the tails, and
        interpolated. Its error is the subsample's sampling error (about
        ``sqrt(q(1 − q)/s)`` in rank, ``s`` the values subsampled in all: every value when
        chunks hold at most 4096) plus a rank resolution of about ``1e-3`` at the median and
        finer towards the tails. Without a digest, from the histogram (linear within a bin;
        outside the edges NaN).
        """
        qa = np.asarray(q, dtype=float)
        if np.any(~(qa >= 0) | ~(qa <= 1)):
            raise ValueError(f"q must be within [0, 1], got {q!r}")
        digests, edges = self._digests, self._edges
        if digests is not None:
            out = self._columns(lambda j: digests[j].quantile(qa, self._min[j], self._max[j]))
        elif edges is not None:
            h, under, over = self._hist, self._under, self._over
            out = self._columns(lambda j: _hist_quantile(edges, h[j], under[j], over[j], qa))
        else:
            raise ValueError(
                f"{self.name!r} has no quantiles: pass quantiles=True (or bins=) to "
                "carom.montecarlo.run"
            )
        return out.reshape(qa.shape + self.shape)[()]

    def __repr__(self) -> str:
        shape = f", shape={self.shape}" if self.shape else ""
        with np.printoptions(precision=6, threshold=8):
            return f"Statistic({self.name!r}{shape}, count={self.count}, mean={self.mean})"


# -------------------------------------------------------------------------------------------
# the quantile digest


class _Digest:
    """A merging digest (Dunning's t-digest with the arcsine scale): weighted centroids,
    compressed in the order values arrive, so the same arrivals give the same bits."""

    def __init__(self):
        self._mean = np.empty(0)
        self._weight = np.empty(0)
        self._buf: list[tuple[np.ndarray, float]] = []
        self._buffered = 0

    def add(self, values: np.ndarray, weight: float) -> None:
        if len(values):
            self._buf.append((values, weight))
            self._buffered += len(values)
            if self._buffered > 8 * DELTA:
                self._compress()

    def _compress(self) -> None:
        if not self._buf:
            return
        mean = np.concatenate([self._mean] + [v for v, _ in self._buf])
        weight = np.concatenate([self._weight] + [np.full(len(v), w) for v, w in self._buf])
        self._buf, self._buffered = [], 0
        order = np.argsort(mean, kind="stable")
        mean, weight = mean[order], weight[order]
        total = weight.sum()
        q = (np.cumsum(weight) - weight / 2) / total
        k = DELTA / (2 * np.pi) * np.arcsin(2 * q - 1)
        group = np.floor(k - k[0]).astype(np.int64)
        starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
        w = np.add.reduceat(weight, starts)
        self._mean = np.add.reduceat(mean * weight, starts) / w
        self._weight = w

    def quantile(self, q: np.ndarray, lo: float, hi: float) -> np.ndarray:
        """Interpolated between centroids, and out to the extremes ``lo`` and ``hi`` at 0, 1."""
        self._compress()
        if not len(self._mean):
            return np.full(q.shape, np.nan)
        cum = (np.cumsum(self._weight) - self._weight / 2) / self._weight.sum()
        return np.interp(q, np.r_[0.0, cum, 1.0], np.r_[lo, self._mean, hi])


def _hist_quantile(edges, counts, under, over, q):
    total = float(counts.sum() + under + over)
    if total == 0:
        return np.full(q.shape, np.nan)
    cum = np.concatenate([[under], under + np.cumsum(counts)]) / total
    out = np.interp(q, cum, edges)
    return np.where((q < cum[0]) | (q > cum[-1]), np.nan, out)


# -------------------------------------------------------------------------------------------
# Student's t quantile, without scipy


def _betacf(a: float, b: float, x: float) -> float:
    # The continued fraction of the incomplete beta function (modified Lentz).
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 400):
        for num in (
            m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1)),
        ):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


def _betainc(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta function ``I_x(a, b)``."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    lbt = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
    front = math.exp(lbt + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, df: float) -> float:
    """Student's t distribution function with ``df`` degrees of freedom."""
    x = df / (df + t * t)
    tail = 0.5 * _betainc(df / 2.0, 0.5, x)
    return 1.0 - tail if t > 0 else tail


def t_quantile(p: float, df: float) -> float:
    """Student's t quantile: ``t_cdf(t_quantile(p, df), df) == p`` to about 1e-13."""
    z = NormalDist().inv_cdf(p)
    if df > 1e7:
        return z
    # Bracket about the normal quantile (the t's is farther out), then bisect and polish.
    lo, hi = (z, abs(z) * 2 + 1) if z > 0 else (-abs(z) * 2 - 1, z)
    while (t_cdf(hi, df) < p) if z > 0 else (t_cdf(lo, df) > p):
        if z > 0:
            lo, hi = hi, hi * 2
        else:
            lo, hi = lo * 2, lo
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-14 * max(1.0, abs(mid)):
            break
    return 0.5 * (lo + hi)
