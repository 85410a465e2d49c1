"""Two builds of carom side by side: the same bits, and which is faster.

    python benches/builds.py OLD NEW [--systems stadium,galperin] [--rounds 5] [--log [states]]

``OLD`` and ``NEW`` are folders holding a ``carom`` package with its compiled core (a
worktree's ``python/`` after its ``.so`` is copied in, or a wheel unpacked). Both are loaded
into one process as ``carom_old`` and ``carom_new``, so they share the machine's moment, and
each event-driven system is timed alternately (old, new, new, old, …; best of the rounds,
one thread). Before timing, a digest of the ends of event runs of every kind (lanes and the
scalar loop, elastic and lossy, `t_final`, a bouncing ball, Galperin alone and batched) must
match between the builds, at the SIMD level ``CAROM_SIMD`` selects. Prints one line per
system: each build's time per impact and their ratio. ``--log`` times the runs with their log
(``--log states``: with the states at each impact too).

    python benches/builds.py OLD NEW --montecarlo [particles,broadcast,wall] [--rounds 25]

times Monte Carlo runs instead (both cores): per experiment the bare ``carom.impact`` calls on
pre-drawn chunks, the run's general path on those chunks, and the fused run, each build's in
turn, and says whether the two builds' fused summaries have the same bits (a change to a
sampler's law changes them; nothing else should).
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import pathlib
import shutil
import sys
import tempfile
import time

import numpy as np


def load(folder: pathlib.Path, name: str, into: pathlib.Path):
    """The ``carom`` package under ``folder``, copied to ``into/name`` and imported as it."""
    shutil.copytree(folder / "carom", into / name, ignore=shutil.ignore_patterns("__pycache__"))
    return importlib.import_module(name)


def digest(carom) -> tuple[int, str]:
    """Impacts and a SHA-256 of the ends of event runs of every kind."""
    ev, s = carom.events, carom.events.systems
    rng = np.random.default_rng(7)
    q = rng.uniform(0.1, 0.9, (500, 3))
    v = rng.normal(size=(500, 3))
    box = [
        ev.Plane(np.eye(3)[j] * sign, offset, restitution=0.9 if j == 0 else 1.0)
        for j in range(3)
        for sign, offset in ((1.0, 0.0), (-1.0, -1.0))
    ]
    q3 = rng.uniform(-0.3, 0.3, (1000, 3))
    v3 = rng.normal(size=(1000, 3))
    pentagon = np.array([[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 6)[:-1]])
    runs = [s.stadium(3000, length=x, seed=1).simulate(max_events=300) for x in (0, 1e-9, 2, 50)]
    runs += [
        s.stadium(50, seed=1).simulate(max_events=300, log=True),
        s.sinai(3000, seed=2).simulate(max_events=300),
        s.ellipse(3000, seed=3).simulate(max_events=300),
        s.circle(3000, seed=3).simulate(max_events=300),
        s.polygon(pentagon, 2000, seed=3).simulate(max_events=300),
        s.disks_in_box(4, 1000, radius=0.1, seed=4).simulate(max_events=200),
        s.disks_in_box(2, 1000, radius=0.1, seed=5).simulate(max_events=200),
        s.galperin(4, 2000, seed=1).simulate(max_events=10**6),
        s.galperin(3, 200, seed=2).simulate(max_events=10**6, t_final=np.linspace(0.5, 3, 200)),
        s.galperin(5).simulate(max_events=10**7),
        s.bouncing_ball(restitution=0.8).simulate(max_events=10**4),
        ev.simulate(q, v, mass=rng.uniform(0.5, 2, (500, 3)), constraints=box, max_events=400),
        ev.simulate(q, v, constraints=box, t_final=rng.uniform(1, 5, 500), max_events=10**5),
    ]
    for e in (1.0, 0.7):
        capsule = ev.Capsule([0, 1, 2], [-1, 0, 0], [1, 0.5, 0], radius=1.0, restitution=e)
        runs.append(ev.simulate(q3, v3, constraints=[capsule], max_events=300))
    h = hashlib.sha256()
    for r in runs:
        for x in (r.q, r.v, r.t, r.events, r.outcome, r.energy_error):
            h.update(np.ascontiguousarray(x).tobytes())
    return sum(int(np.sum(r.events)) for r in runs), h.hexdigest()


def job(carom, name: str, log: bool | str = False):
    """A timed run of system ``name`` (one thread, with ``log``) and its impacts."""
    s = carom.events.systems
    if name == "galperin1":
        return lambda: s.galperin(7).simulate(max_events=10**12, log=log)
    make, stop = {
        "ellipse": (lambda: s.ellipse(20_000, seed=1), 1000),
        "stadium": (lambda: s.stadium(20_000, seed=1), 1000),
        "galperin": (lambda: s.galperin(4, 20_000, seed=1), 10**12),
        "disks": (lambda: s.disks_in_box(4, 5000, radius=0.1, seed=1), 500),
    }[name]
    system = make()
    return lambda: system.simulate(max_events=stop, threads=1, log=log)


def montecarlo(builds: dict, names: str, rounds: int) -> None:
    """Each build's bare impacts, general path and fused path on each experiment."""
    n, chunk = 2_000_000, 1 << 18  # carom.montecarlo's default chunk
    for c in builds.values():
        importlib.import_module(c.__name__ + ".montecarlo.experiments")
    for name in names.split(","):
        exs = {k: c.montecarlo.experiments.ALL[name]() for k, c in builds.items()}
        s = exs["new"].sample
        key = s.key(0)
        chunks = [s.draw(key, i, min(chunk, n - i)) for i in range(0, n, chunk)]
        best: dict = {}
        sums = {}
        for r in range(rounds):
            for k in ("old", "new") if r % 2 == 0 else ("new", "old"):
                c = builds[k]
                it = iter(chunks)

                def bare(c=c, chunks=chunks):
                    for kw in chunks:
                        c.impact(**kw)

                jobs = {
                    "bare": bare,
                    "drawn": lambda c=c, it=it: c.montecarlo.run(
                        lambda rng, size: next(it), n, chunk=chunk, progress=False
                    ),
                    "fused": lambda c=c, sample=exs[k].sample: c.montecarlo.run(
                        sample, n, chunk=chunk, progress=False
                    ),
                }
                for what, f in jobs.items():
                    t = time.perf_counter()
                    out = f()
                    t = (time.perf_counter() - t) / n * 1e9
                    best[k, what] = min(best.get((k, what), np.inf), t)
                    if what == "fused":
                        sums[k] = out["v"].mean.tobytes()
        same = "same bits" if sums["old"] == sums["new"] else "different bits"
        cells = "  ".join(
            f"{w} {best['old', w]:6.2f} → {best['new', w]:6.2f} ns "
            f"({best['new', w] / best['old', w]:.3f})"
            for w in ("bare", "drawn", "fused")
        )
        print(f"{name:10s} {cells}  fused summaries: {same}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("old", type=pathlib.Path)
    ap.add_argument("new", type=pathlib.Path)
    ap.add_argument("--systems", default="ellipse,stadium,galperin,disks,galperin1")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--log", nargs="?", const="true", choices=("true", "states"))
    ap.add_argument(
        "--montecarlo",
        nargs="?",
        const="particles,broadcast,wall",
        help="time Monte Carlo runs of these experiments instead of event runs",
    )
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        sys.path.insert(0, tmp)
        builds = {
            k: load(getattr(args, k), f"carom_{k}", pathlib.Path(tmp)) for k in ("old", "new")
        }
        level = builds["new"].show_config("dicts")["simd"]["level"]
        if args.montecarlo:
            print(f"{level}: old → new, best of {args.rounds} alternated rounds, both cores")
            montecarlo(builds, args.montecarlo, args.rounds)
            return
        digests = {k: digest(c) for k, c in builds.items()}
        for k, (n, d) in digests.items():
            print(f"{k}: {level}, {n} impacts, digest {d[:16]}")
        if digests["old"] != digests["new"]:
            sys.exit("the builds give different bits")
        for name in args.systems.split(","):
            log = {None: False, "true": True, "states": "states"}[args.log]
            runs = {k: job(c, name, log) for k, c in builds.items()}
            best = dict.fromkeys(runs, np.inf)
            for r in range(args.rounds):
                for k in ("old", "new") if r % 2 == 0 else ("new", "old"):
                    t = time.perf_counter()
                    out = runs[k]()
                    t = time.perf_counter() - t
                    best[k] = min(best[k], t / int(np.sum(out.events)) * 1e9)
            print(
                f"{level:8s} {name:10s} log={log!s:6s} old {best['old']:8.2f} ns"
                f"  new {best['new']:8.2f} ns  new/old {best['new'] / best['old']:.3f}"
            )


if __name__ == "__main__":
    main()
