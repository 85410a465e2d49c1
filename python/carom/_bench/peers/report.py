"""``bench --peers``: carom against its peers, with the speed targets.

The speed targets are what carom is built to reach on each scene: a multiple of
hand-vectorised NumPy's speed, a share of the memory-copy bandwidth where a scene is bound by
memory traffic, no slower than numba's parallel loops, twice the speed of Pinocchio's
``impulseDynamics`` on a humanoid, and at most 3 µs for one impact called from Python.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ... import scenes as _scenes
from ..bandwidth import Bandwidth, Copier, bytes_per_impact, copy_bandwidth
from ..split import Split, core_call
from ..tables import fmt_err, fmt_ns, fmt_ratio, table
from ..timing import best, interleaved, interleaved_per_call, threads_used
from . import agreement, available, numpy_formula, rel_rows


@dataclass(frozen=True)
class Case:
    """A scene of the report and its speed targets."""

    key: str
    label: str
    make: Callable[[], _scenes.Scene]
    np_ratio: float | None = None  # carom at least this many times as fast as NumPy
    bw_share: float | None = None  # carom's bytes at least this share of the copy bandwidth
    vs_numba: bool = False  # carom not slower than numba
    vs_pinocchio: float | None = None  # carom at least this many times as fast as Pinocchio


@dataclass(frozen=True)
class Settings:
    """The options of a run, from the command line."""

    quick: bool
    repeat: int
    budget: float
    seed: int
    threads: int | None
    used: int  # the threads carom runs on
    copy_mb: int

    @classmethod
    def of(cls, args) -> Settings:
        q = bool(args.quick)
        return cls(
            quick=q,
            repeat=args.repeat or (2 if q else 5),
            budget=2.0 if q else 30.0,
            seed=args.seed,
            threads=args.threads,
            used=threads_used(args.threads),
            copy_mb=64 if q else 512,
        )


def _humanoid_size(s: Settings) -> int:
    return 4000 // (10 if s.quick else 1)


def cases(s: Settings) -> list[Case]:
    """The scenes of the report, smaller by 50 (the humanoid by 10) with ``--quick``."""
    f = 50 if s.quick else 1
    seed = s.seed
    return [
        Case(
            "p0",
            "particles m=6 diag k=0",
            lambda: _scenes.particles(10**6 // f, m=6, k=0, seed=seed),
            np_ratio=6.0,
            bw_share=0.70,
            vs_numba=True,
        ),
        Case(
            "p1",
            "particles m=6 diag k=1",
            lambda: _scenes.particles(10**6 // f, m=6, k=1, seed=seed),
            np_ratio=8.0,
            bw_share=0.40,
            vs_numba=True,
        ),
        Case(
            "dense",
            "dense M per impact m=12 k=4",
            lambda: _scenes.robot(10**5 // f, m=12, k=4, seed=seed),
            np_ratio=10.0,
        ),
        Case(
            "bcast",
            "shared M,G,n broadcast m=12",
            lambda: _scenes.broadcast(2 * 10**6 // f, m=12, seed=seed),
            np_ratio=3.0,
            bw_share=0.30,
        ),
        Case(
            "m32",
            "robot-like dense M m=32 k=6",
            lambda: _scenes.robot(_humanoid_size(s), m=32, k=6, seed=seed),
            vs_pinocchio=2.0,
        ),
    ]


# ---- names of the rows that the report computes with

CAROM = "carom"
CORE = "carom core call alone"
NUMPY = "numpy (vectorised formula)"
SUBSET = ("dv", "lam")
CAROM_SUBSET = "carom outputs=v,dv,mu,lam"
PIN_FULL = "pinocchio impulseDynamics(q, ...)"
PIN_GIVEN = "pinocchio impulseDynamics(M given)"


@dataclass
class Report:
    """What the report prints and records, gathered scene by scene."""

    records: list[dict] = field(default_factory=list)
    rows: list[list[str]] = field(default_factory=list)
    split_rows: list[list[str]] = field(default_factory=list)
    verdicts: list[list[str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def add(self, scene, n, impl, sec, agree=None, share=None, ratio=None, nbytes=None):
        """A row: ``impl`` took ``sec`` for ``n`` impacts; ``ratio`` is its time per impact
        over carom's, ``share`` the share of the copy bandwidth that ``nbytes`` per impact
        moved at that speed reach."""
        self.records.append(
            {
                "table": "peers",
                "scene": scene,
                "impl": impl,
                "n": n,
                "seconds": sec,
                "ns_per_impact": sec / n * 1e9,
                "mimpacts_per_s": n / sec / 1e6,
                "carom_speedup": ratio,
                "bandwidth_share": share,
                "bytes_per_impact": nbytes,
                "agreement": agree,
            }
        )
        self.rows.append(
            [
                scene,
                impl,
                str(n),
                fmt_ns(sec / n),
                f"{n / sec / 1e6:.2f}",
                fmt_ratio(ratio) if ratio is not None else "",
                f"{100 * share:.0f}%" if share is not None else "",
                fmt_err(agree) if agree is not None else "",
            ]
        )

    def add_split(self, scene: str, n: int, split: Split, nbytes: int | None = None):
        """carom's time on ``n`` impacts split into the core's and the Python layer's."""
        py = split.python
        self.records.append(
            {
                "table": "split",
                "scene": scene,
                "n": n,
                "carom_ns": split.total / n * 1e9,
                "core_ns": split.core / n * 1e9,
                "python_ns": None if py is None else py / n * 1e9,
                "noise_ns": split.noise / n * 1e9,
                "bytes_per_impact": nbytes,
            }
        )
        self.split_rows.append(
            [
                scene,
                fmt_ns(split.total / n),
                fmt_ns(split.core / n),
                fmt_ns(py / n) if py is not None else f"< {fmt_ns(split.noise / n)}",
                "" if nbytes is None else str(nbytes),
            ]
        )

    def verdict(self, scene: str, target: str, got: str, ok: bool | None):
        """A speed target: met (``True``), missed, or not measured here (``None``)."""
        self.verdicts.append(
            [scene, target, got, "skip" if ok is None else ("PASS" if ok else "FAIL")]
        )
        self.records.append(
            {"table": "targets", "scene": scene, "target": target, "got": got, "pass": ok}
        )

    def print(self):
        header = ["scene", "implementation", "N", "ns/impact", "M/s", "carom x", "copy bw", "agree"]
        print(table(self.rows, header, right={2, 3, 4, 5, 6, 7}))
        print(
            "(carom x: that row's time per impact over carom's; copy bw: the row's bytes in + "
            "out per impact × impacts/s as a share of the copy bandwidth; agree: max relative "
            "difference from carom's v, dv, mu, lam)"
        )
        print(
            "\ncarom's time split (ns/impact): python layer = carom.impact − the core call "
            "alone, or '< x' where that difference is within the timing noise x"
        )
        print(
            table(
                self.split_rows,
                ["scene", "carom.impact", "core", "python layer", "bytes/impact"],
                right={1, 2, 3, 4},
            )
        )
        print("\nspeed targets")
        print(table(self.verdicts, ["scene", "target", "measured", ""], right={2}))
        for note in self.notes:
            print("note:", note)


@dataclass
class Peers:
    """The optional peers that are installed and set up (``None``/``False`` if not)."""

    numba: object = None  # the module numba_prange
    jax: object = None  # the module jax_vmap
    jax_kernels: dict | None = None  # jax_vmap.compiled()
    pinocchio: bool = False

    @classmethod
    def load(cls, threads: int | None, notes: list[str]) -> Peers:
        have = available()
        notes += [
            f"{name}: not installed (or disabled), skipped" for name, ok in have.items() if not ok
        ]
        peers = cls(pinocchio=have["pinocchio"])
        if have["numba"]:
            try:
                cpu = _numba_cpu_for_carom_level()
                if cpu:
                    notes.append(f"numba: compiled for {cpu}, carom's SIMD level")
                from . import numba_prange

                if threads:
                    numba_prange.numba.set_num_threads(threads)
                peers.numba = numba_prange
            except Exception as exc:  # pragma: no cover - broken install
                notes.append(f"numba: failed to set up ({exc!r}), skipped")
        if have["jax"]:
            try:
                from . import jax_vmap

                peers.jax_kernels = jax_vmap.compiled()
                peers.jax = jax_vmap
            except Exception as exc:  # pragma: no cover
                notes.append(f"jax: failed to set up ({exc!r}), skipped")
        return peers


def _yardstick(s: Settings, report: Report) -> Bandwidth:
    """The copy bandwidth before the scenes, on carom's threads (one thread's copy is well
    below the machine's bandwidth: printed too), for the scenes that do not time it in
    their own rounds."""
    one = copy_bandwidth(s.copy_mb, 3 if s.quick else 5)
    bw = one
    if s.used > 1:
        bw = max(one, copy_bandwidth(s.copy_mb, 3 if s.quick else 5, s.used), key=_speed)
    print(
        f"memory-copy bandwidth (np.copyto, read + write): {bw.bytes_per_s / 1e9:.1f} GB/s on "
        f"{bw.threads} thread(s), {one.bytes_per_s / 1e9:.1f} GB/s on one (before the scenes; "
        f"the scenes with a bandwidth target time the copy again in their own rounds)"
    )
    report.records.append(bw.record(when="before the scenes"))
    report.records.append(one.record(when="before the scenes, one thread"))
    return bw


def _speed(b: Bandwidth) -> float:
    return b.bytes_per_s


def _carom_impls(scene: _scenes.Scene, threads: int | None) -> dict[str, Callable]:
    """carom on the scene: as called, its core call alone, a subset of the outputs, and
    into reused buffers."""
    import carom

    def call(scene=scene):
        return carom.impact(scene.v, **scene.kwargs, threads=threads)

    impls: dict[str, Callable] = {
        CAROM: call,
        CORE: core_call(scene.v, **scene.kwargs, threads=threads),
    }

    def call_sub(scene=scene):
        return carom.impact(scene.v, **scene.kwargs, threads=threads, outputs=SUBSET)

    impls[CAROM_SUBSET] = call_sub
    reused = call()  # buffers reused across calls, as in a Monte Carlo loop

    def call_out(scene=scene, reused=reused):
        return carom.impact(scene.v, **scene.kwargs, threads=threads, out=reused)

    impls["carom out= (reused buffers)"] = call_out
    return impls


def _peer_impls(
    case: Case, scene: _scenes.Scene, peers: Peers, pin, notes: list[str]
) -> dict[str, Callable]:
    """NumPy's formula and the installed peers that have a kernel for the scene (each
    compiled for its shapes first)."""
    impls: dict[str, Callable] = {NUMPY: lambda scene=scene: numpy_formula.solve(scene)}
    if peers.numba is not None:
        fn = peers.numba.runner(scene)
        if fn is not None:
            try:
                peers.numba.runner(scene.take(slice(0, min(scene.n, 64))))()  # compile
                impls[f"numba prange ({peers.numba.threads()} threads)"] = fn
            except Exception as exc:  # numba's linear algebra needs scipy, for one
                notes.append(f"numba: no kernel for {case.label} ({_first_line(exc)}), skipped")
    if peers.jax is not None and case.vs_pinocchio is None:
        fn = peers.jax.runner(peers.jax_kernels, scene)
        fn()  # compile for these shapes
        impls["jax jit(vmap)"] = fn
    if pin is not None:
        from . import pinocchio_humanoid

        impls.update(pinocchio_humanoid.impls(pin))
    return impls


def _first_line(exc: Exception) -> str:
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return f"{type(exc).__name__}: {lines[-1] if lines else ''}"


def _scene_of(case: Case, s: Settings, peers: Peers):
    """The case's scene and label, and Pinocchio's problem for the humanoid case when
    Pinocchio is installed (else a planar chain of the same size stands in)."""
    if case.vs_pinocchio is None:
        return case.label, case.make(), None
    if not peers.pinocchio:
        return f"{case.label} (planar chain)", case.make(), None
    from . import pinocchio_humanoid

    pin = pinocchio_humanoid.problem(_humanoid_size(s), s.seed)
    return case.label, pin.scene, pin


def _oracle(scene: _scenes.Scene, ours, s: Settings):
    """carom.reference on at most 1e5 impacts (2e4 quick), timed apart (it is slow), and its
    agreement with carom's Δv: (impacts, seconds, agreement)."""
    from carom import reference

    sub_n = min(scene.n, 20_000 if s.quick else 100_000)
    small = scene.take(slice(0, sub_n))
    t_ref, res = best(lambda: reference.impact(small.v, **small.kwargs), 2, s.budget)
    return sub_n, t_ref, rel_rows(res.dv, np.asarray(ours.dv)[:sub_n])


def _run_case(case: Case, s: Settings, peers: Peers, copier: Copier, bw: Bandwidth, report):
    """One scene: carom and its peers timed round-robin, their rows, carom's split and the
    case's verdicts."""
    label, scene, pin = _scene_of(case, s, peers)
    n = scene.n
    impls = _carom_impls(scene, s.threads)
    copy_name = None
    if case.bw_share is not None:
        copy_name = f"memory copy ({s.copy_mb} MB np.copyto, {copier.threads} thread(s))"
        impls[copy_name] = copier
    impls.update(_peer_impls(case, scene, peers, pin, report.notes))

    agree: dict[str, float] = {}
    keep: dict = {}

    def first(name, out):
        if name == CAROM:
            keep["ours"] = out
        elif isinstance(out, dict) and "ours" in keep:
            agree[name] = agreement(keep["ours"], out)

    runs = interleaved(impls, s.repeat, s.budget, first)
    oracle = _oracle(scene, keep["ours"], s) if case.vs_pinocchio is None else None
    keep.clear()
    t = {name: min(r) for name, r in runs.items()}
    t_c = t[CAROM]

    # This scene's yardstick: the copy timed in its rounds, else the one taken first.
    if copy_name is not None:
        bw = Bandwidth(copier.bytes, t[copy_name], copier.threads)
        report.records.append(bw.record(scene=label, when="in the scene's rounds"))
    else:
        report.records.append(bw.record(scene=label, when="before the scenes"))
    nbytes = bytes_per_impact(scene)
    share = nbytes * n / t_c / bw.bytes_per_s
    report.add(label, n, CAROM, t_c, None, share, 1.0, nbytes)
    report.add_split(label, n, Split.of(runs[CAROM], runs[CORE]), nbytes)
    for name, sec in t.items():
        if name in (CAROM, CORE):
            continue
        if name == copy_name:
            # carom's bytes at the copy's speed: the time a share of 100 % would take
            sec = nbytes * n / bw.bytes_per_s
            name = f"memory copy of carom's bytes ({bw.bytes_per_s / 1e9:.1f} GB/s)"
            report.add(label, n, name, sec, None, 1.0, sec / t_c, nbytes)
            continue
        sub = bytes_per_impact(scene, SUBSET) if name == CAROM_SUBSET else None
        shr = None if sub is None else sub * n / sec / bw.bytes_per_s
        report.add(label, n, name, sec, agree.get(name), shr, sec / t_c, sub)
    if oracle is not None:
        sub_n, t_ref, ref_agree = oracle
        ratio = (t_ref / sub_n) / (t_c / n)
        report.add(label, sub_n, "carom.reference (oracle)", t_ref, ref_agree, None, ratio)
    report.rows.append([""] * 8)
    _judge(case, label, t, share, pin, report)


def _judge(case: Case, label: str, t: dict[str, float], share: float, pin, report: Report):
    """The case's speed targets against the best times ``t``."""
    t_c = t[CAROM]
    if case.np_ratio is not None:
        r = t[NUMPY] / t_c
        report.verdict(label, f">= {case.np_ratio:g}x NumPy", fmt_ratio(r), r >= case.np_ratio)
    if case.vs_numba:
        t_nb = next((sec for name, sec in t.items() if name.startswith("numba")), None)
        if t_nb is None:
            report.verdict(label, "not slower than numba", "numba absent", None)
        else:
            r = t_nb / t_c
            report.verdict(label, "not slower than numba", fmt_ratio(r), r >= 1.0)
    if case.bw_share is not None:
        report.verdict(
            label,
            f">= {100 * case.bw_share:.0f}% of copy bandwidth",
            f"{100 * share:.0f}%",
            share >= case.bw_share,
        )
    if case.vs_pinocchio is not None:
        x = case.vs_pinocchio
        if pin is None:
            report.verdict(label, f">= {x:g}x Pinocchio", "pinocchio absent", None)
        else:
            r = t[PIN_GIVEN] / t_c
            report.verdict(label, f">= {x:g}x Pinocchio (M given)", fmt_ratio(r), r >= x)
            r = t[PIN_FULL] / t_c
            report.verdict(label, "   (vs impulseDynamics with crba)", fmt_ratio(r), r >= x)


def _one_impact(s: Settings, report: Report):
    """One impact (m = 6, diagonal) from Python: 1-D arrays, their core call alone, Python
    lists, and NumPy's formula on a batch of one, timed side by side."""
    import carom

    label = "one impact from Python m=6"
    one = _scenes.particles(1, m=6, k=0, seed=s.seed)
    v1 = np.ascontiguousarray(one.v[0])
    n1 = np.ascontiguousarray(one.kwargs["normal"][0])
    m1 = np.ascontiguousarray(one.kwargs["mass"][0])
    lists = (v1.tolist(), n1.tolist(), m1.tolist())
    impls = {
        "carom.impact (1-D arrays)": lambda: carom.impact(v1, n1, mass=m1),
        CORE: core_call(v1, n1, mass=m1),
        "carom.impact (Python lists)": lambda: carom.impact(lists[0], lists[1], mass=lists[2]),
        "numpy formula, batch of 1": lambda: numpy_formula.solve(one),
    }
    runs = interleaved_per_call(impls, repeat=5)
    t = {name: min(r) for name, r in runs.items()}
    t1 = t["carom.impact (1-D arrays)"]
    report.add(label, 1, "carom.impact (1-D arrays)", t1, None, None, 1.0)
    report.add(label, 1, "  of which the core call", t[CORE])
    report.add_split(label, 1, Split.of(runs["carom.impact (1-D arrays)"], runs[CORE]))
    for name in ("carom.impact (Python lists)", "numpy formula, batch of 1"):
        report.add(label, 1, name, t[name], None, None, t[name] / t1)
    report.verdict(label, "<= 3 µs per call", f"{t1 * 1e6:.2f} µs", t1 <= 3e-6)


def peers_table(args) -> list[dict]:
    """carom against hand-vectorised NumPy, numba, JAX and Pinocchio on the scenes of the
    speed targets: a table of times, carom's time split, and the targets met or missed."""
    s = Settings.of(args)
    report = Report()
    print(
        f"\n== peers (one process; each implementation timed round-robin with the others, "
        f"best of {s.repeat} rounds)"
    )
    peers = Peers.load(s.threads, report.notes)
    bw = _yardstick(s, report)
    # The copy is timed again in the rounds of the scenes with a bandwidth target: the
    # machine's bandwidth drifts between minutes, and a share moved with it.
    copier = Copier(s.copy_mb, s.used)
    try:
        for case in cases(s):
            _run_case(case, s, peers, copier, bw, report)
        _one_impact(s, report)
    finally:
        copier.close()
    report.print()
    return report.records


# The LLVM CPU whose instructions match each of carom's SIMD levels.
_NUMBA_CPUS = {"portable": "x86-64-v2", "avx2": "haswell"}


def _numba_cpu_for_carom_level() -> str | None:
    """Compile numba's loops for carom's SIMD level (``NUMBA_CPU_NAME``, read when numba is
    first imported) unless the caller chose a CPU; the best level is the host's, numba's
    default. Returns the CPU set, if any."""
    import os
    import sys

    import carom

    level = carom.show_config("dicts")["simd"]["level"]
    cpu = _NUMBA_CPUS.get(level)
    if cpu is None or "NUMBA_CPU_NAME" in os.environ or "numba" in sys.modules:
        return None
    os.environ["NUMBA_CPU_NAME"] = cpu
    return cpu
