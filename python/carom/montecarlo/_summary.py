"""A run's result: every observable's :class:`Statistic`, the status counts, and the run's
size, seed and rate."""

from __future__ import annotations

import numpy as np

from ._statistics import Statistic


class Summary:
    """What :func:`carom.montecarlo.run` returns.

    ``summary[name]`` is the :class:`Statistic` of observable ``name`` (``summary.names``
    lists them); ``status_counts`` maps every :class:`carom.Status` to its count over the run
    (impacts), ``outcome_counts`` every :class:`carom.events.Outcome` (event-driven runs);
    ``n``, ``seed``, ``chunk``, ``chunks``, ``elapsed`` (seconds) and ``rate`` (samples per
    second) describe the run.
    """

    def __init__(self, *, n, seed, chunk, stats, tally, kind, elapsed, workers):
        self.n = n
        self.seed = seed
        self.chunk = chunk
        self.chunks = -(-n // chunk)
        self.elapsed = elapsed
        self.workers = workers
        self._stats: dict[str, Statistic] = stats
        self._tally = tally
        self._kind = kind

    @property
    def rate(self) -> float:
        """Samples per second over the whole run (sampling, evaluation, reduction)."""
        return self.n / self.elapsed if self.elapsed > 0 else float("inf")

    @property
    def names(self) -> list[str]:
        """The observables, in the order they were observed."""
        return list(self._stats)

    def __getitem__(self, name: str) -> Statistic:
        try:
            return self._stats[name]
        except KeyError:
            raise KeyError(f"no observable {name!r}; the run observed {self.names}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._stats

    def __iter__(self):
        return iter(self._stats)

    def __len__(self) -> int:
        return len(self._stats)

    def _counts(self, kind: str):
        if self._kind is None or self._kind.__name__ != kind:
            return None
        return {s: int(self._tally[int(s)]) for s in self._kind}

    @property
    def status_counts(self) -> dict | None:
        """``{carom.Status: count}`` over every status (impacts; None otherwise)."""
        return self._counts("Status")

    @property
    def outcome_counts(self) -> dict | None:
        """``{carom.events.Outcome: count}`` (event-driven runs; None otherwise)."""
        return self._counts("Outcome")

    # ---------------------------------------------------------------------------------------
    # tables

    def rows(self, level: float = 0.95) -> list[dict]:
        """One row per component of every observable: its statistics and confidence interval."""
        out = []
        for name, s in self._stats.items():
            low, high = s.ci(level)
            cols = {
                "count": s.count,
                "mean": s.mean,
                "std": s.std,
                "sem": s.sem,
                "ci_low": low,
                "ci_high": high,
                "min": s.min,
                "max": s.max,
                "missing": s.missing,
            }
            flat = {k: np.atleast_1d(np.asarray(v)).reshape(-1) for k, v in cols.items()}
            for j in range(len(flat["count"])):
                idx = np.unravel_index(j, s.shape) if s.shape else ()
                label = name + ("[" + ",".join(map(str, idx)) + "]" if s.shape else "")
                row = {"observable": name, "component": label}
                row.update({k: v[j].item() for k, v in flat.items()})
                out.append(row)
        return out

    def to_frame(self, level: float = 0.95):
        """A pandas DataFrame, one row per component (index: the component's label)."""
        import pandas as pd

        return pd.DataFrame(self.rows(level)).set_index("component")

    def to_xarray(self):
        """An xarray Dataset: per observable, variables ``{name}_{statistic}`` over its
        component dimensions, and the status counts."""
        import xarray as xr

        data = {}
        for name, s in self._stats.items():
            dims = tuple(f"{name}_dim{d}" for d in range(len(s.shape)))
            for stat in ("count", "mean", "std", "sem", "min", "max", "missing"):
                data[f"{name}_{stat}"] = (dims, np.asarray(getattr(s, stat)))
        attrs = {"n": self.n, "seed": str(self.seed), "chunk": self.chunk}
        ds = xr.Dataset(data, attrs=attrs)
        if self._kind is not None:
            names = [m.name for m in self._kind]
            ds[self._kind.__name__.lower() + "_counts"] = (
                (self._kind.__name__.lower(),),
                np.array([self._tally[int(m)] for m in self._kind]),
            )
            ds = ds.assign_coords({self._kind.__name__.lower(): names})
        return ds

    def table(self, level: float = 0.95, truth: dict | None = None) -> str:
        """The summary as a text table (what ``python -m carom montecarlo`` prints)."""
        rows = self.rows(level)
        pct = f"{100 * level:g}%"
        head = ["component", "count", "mean", "sem", f"{pct} CI", "std", "min", "max"]
        if truth:
            head.append("truth")
        lines = []
        for r in rows:
            line = [
                r["component"],
                f"{r['count']:d}",
                f"{r['mean']:.6g}",
                f"{r['sem']:.2g}",
                f"[{r['ci_low']:.6g}, {r['ci_high']:.6g}]",
                f"{r['std']:.4g}",
                f"{r['min']:.4g}",
                f"{r['max']:.4g}",
            ]
            if truth:
                t = truth.get(r["component"])
                line.append("" if t is None else f"{t:.6g}")
            lines.append(line)
        widths = [
            max(len(h), *(len(x[c]) for x in lines)) if lines else len(h)
            for c, h in enumerate(head)
        ]

        def fmt(cells):
            return "  ".join(
                f"{x:<{w}}" if c == 0 else f"{x:>{w}}"
                for c, (x, w) in enumerate(zip(cells, widths, strict=True))
            )

        out = [fmt(head), fmt(["-" * w for w in widths])]
        out += [fmt(x) for x in lines]
        counts = self.status_counts or self.outcome_counts
        if counts:
            out.append("")
            out.append("counts: " + ", ".join(f"{k.name}={v}" for k, v in counts.items() if v))
        out.append(
            f"n={self.n} seed={self.seed} chunk={self.chunk} ({self.chunks} chunks"
            + (f", {self.workers} workers" if self.workers else "")
            + f"), {self.elapsed:.3g} s, {self.rate:.3g} samples/s"
        )
        return "\n".join(out)

    def plot(self, path=None, names=None):
        """Histograms (observables run with ``bins=``) or means with confidence intervals, one
        panel per observable, and the status counts; saved to ``path`` when given. Returns
        the matplotlib Figure."""
        import matplotlib

        if path is not None:
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        names = list(names) if names is not None else self.names
        counts = self.status_counts or self.outcome_counts
        panels = len(names) + (1 if counts else 0)
        cols = min(3, max(1, panels))
        rows = -(-panels // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
        flat = axes.ravel()
        for ax, name in zip(flat, names, strict=False):
            s = self[name]
            if s._edges is not None:
                h = s.histogram
                dens = np.atleast_2d(h.density.reshape(-1, len(h.edges) - 1))
                for j, dj in enumerate(dens):
                    ax.stairs(dj, h.edges, label=f"[{j}]" if len(dens) > 1 else None)
                if len(dens) > 1:
                    ax.legend(fontsize=7)
                ax.set_ylabel("density")
            else:
                mean = np.atleast_1d(s.mean).ravel()
                low, high = (np.atleast_1d(x).ravel() for x in s.ci())
                ax.errorbar(
                    np.arange(len(mean)),
                    mean,
                    yerr=[mean - low, high - mean],
                    fmt="o",
                    capsize=3,
                )
                ax.set_xlabel("component")
                ax.set_ylabel("mean, 95% CI")
            ax.set_title(name)
        if counts:
            ax = flat[len(names)]
            shown = {k.name: v for k, v in counts.items() if v}
            ax.bar(list(shown), list(shown.values()))
            ax.set_yscale("log")
            ax.set_title("counts")
            ax.tick_params(axis="x", rotation=30)
        for ax in flat[panels:]:
            ax.set_visible(False)
        fig.suptitle(f"carom.montecarlo: n = {self.n:,}, seed = {self.seed}")
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=110)
        return fig

    def __repr__(self) -> str:
        return (
            f"Summary(n={self.n}, chunks={self.chunks}, observables={self.names}, "
            f"rate={self.rate:.3g}/s)"
        )
