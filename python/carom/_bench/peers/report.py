"""The peers table."""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ... import scenes as _scenes
from ..bandwidth import _bytes_per_impact, _Copier, copy_bandwidth
from ..split import _core_only
from ..tables import _fmt_err, _fmt_ns, _fmt_ratio, _table
from ..timing import _best, _interleaved, _per_call, _threads_used
from . import _agreement, _peer_modules, _rel_rows
from .jax_vmap import _jax_funcs, _jax_runner
from .numba_prange import _numba_kernels, _numba_runner
from .numpy_formula import numpy_formula
from .pinocchio_humanoid import _pinocchio_impls, _pinocchio_problem


@dataclass
class _Case:
    key: str
    label: str
    make: Callable[[], _scenes.Scene]
    np_ratio: float | None = None  # target: carom at least this many times NumPy
    bw_share: float | None = None  # target: share of copy bandwidth
    vs_numba: bool = False  # target: not slower than numba


def _supports_outputs() -> bool:
    import carom

    try:
        return "outputs" in inspect.signature(carom.impact).parameters
    except (TypeError, ValueError):  # pragma: no cover
        return False


def peers_table(args) -> list[dict]:
    """carom against hand-vectorised NumPy, numba, JAX and Pinocchio on the issue-4 scenes."""
    import carom
    from carom import reference

    q = args.quick
    f = 50 if q else 1
    repeat = args.repeat or (2 if q else 5)
    budget = 2.0 if q else 30.0
    seed = args.seed
    threads = args.threads
    have = _peer_modules()
    print(
        f"\n== peers (one process; each implementation timed round-robin with the others, "
        f"best of {repeat} rounds)"
    )
    notes = [f"{name}: not installed (or disabled), skipped" for name, ok in have.items() if not ok]

    # The yardstick uses the cores carom uses: one thread's copy is well below the
    # machine's bandwidth (printed too, for comparison with earlier figures).
    used = _threads_used(threads)
    copy_mb = 64 if q else 512
    bw1 = copy_bandwidth(copy_mb, 3 if q else 5)
    bw = max(bw1, copy_bandwidth(copy_mb, 3 if q else 5, used)) if used > 1 else bw1
    print(
        f"memory-copy bandwidth (np.copyto, read + write): {bw / 1e9:.1f} GB/s on {used} "
        f"thread(s), {bw1 / 1e9:.1f} GB/s on one (before the scenes; the scenes with a "
        f"bandwidth target time the copy again in their own rounds)"
    )
    # The yardstick of the scenes with a bandwidth target, timed in the same round-robin as
    # carom: the machine's bandwidth drifts by 10 % and more between minutes here, and a
    # share against a figure taken minutes earlier moved with it.
    copier = _Copier(copy_mb, used)
    copy_name = f"memory copy ({copy_mb} MB np.copyto, {used} thread(s))"

    nb = jx = None
    if have["numba"]:
        try:
            nb = _numba_kernels()
            if threads:
                import numba

                numba.set_num_threads(threads)
        except Exception as exc:  # pragma: no cover - broken install
            notes.append(f"numba: failed to set up ({exc!r}), skipped")
    if have["jax"]:
        try:
            jx = _jax_funcs()
        except Exception as exc:  # pragma: no cover
            notes.append(f"jax: failed to set up ({exc!r}), skipped")

    cases = [
        _Case(
            "p0",
            "particles m=6 diag k=0",
            lambda: _scenes.particles(10**6 // f, 6, 0, seed),
            6.0,
            0.70,
            True,
        ),
        _Case(
            "p1",
            "particles m=6 diag k=1",
            lambda: _scenes.particles(10**6 // f, 6, 1, seed),
            8.0,
            0.40,
            True,
        ),
        _Case(
            "dense",
            "dense M per impact m=12 k=4",
            lambda: _scenes.robot(10**5 // f, 12, 4, seed),
            10.0,
        ),
        _Case(
            "bcast",
            "shared M,G,n broadcast m=12",
            lambda: _scenes.broadcast(2 * 10**6 // f, 12, seed),
            3.0,
            0.30,
        ),
        _Case("m32", "robot-like dense M m=32 k=6", lambda: None),
    ]
    outputs_ok = _supports_outputs()
    records: list[dict] = []
    rows: list[list[str]] = []
    split_rows: list[list[str]] = []
    verdicts: list[tuple[str, str, str, bool | None]] = []

    def add(case_label, n, impl, sec, agree=None, share=None, ratio=None):
        records.append(
            {
                "table": "peers",
                "scene": case_label,
                "impl": impl,
                "n": n,
                "seconds": sec,
                "ns_per_impact": sec / n * 1e9,
                "mimpacts_per_s": n / sec / 1e6,
                "carom_speedup": ratio,
                "bandwidth_share": share,
                "agreement": agree,
            }
        )
        rows.append(
            [
                case_label,
                impl,
                str(n),
                _fmt_ns(sec / n),
                f"{n / sec / 1e6:.2f}",
                _fmt_ratio(ratio) if ratio is not None else "",
                f"{100 * share:.0f}%" if share is not None else "",
                _fmt_err(agree) if agree is not None else "",
            ]
        )

    for case in cases:
        label = case.label
        pp = None
        if case.key == "m32":
            npin = 4000 // (10 if q else 1)
            if have["pinocchio"]:
                pp = _pinocchio_problem(npin, seed)
                scene = pp.scene
            else:
                scene = _scenes.robot(npin, 32, 6, seed)
                label += " (planar chain)"
        else:
            scene = case.make()
        n = scene.n

        def call_carom(scene=scene):
            return carom.impact(scene.v, **scene.kwargs, threads=threads)

        impls: dict[str, Callable] = {"carom": call_carom}
        core = _core_only(call_carom)
        if core is not None:
            impls["carom core call alone"] = core
        sub = ("dv", "lam")
        if outputs_ok:

            def call_sub(scene=scene, sub=sub):
                return carom.impact(scene.v, **scene.kwargs, threads=threads, outputs=sub)

            impls["carom outputs=v,dv,mu,lam"] = call_sub
        if n > 1 and "out" in inspect.signature(carom.impact).parameters:
            reused = call_carom()  # buffers reused across calls, as in a Monte Carlo loop

            def call_out(scene=scene, reused=reused):
                return carom.impact(scene.v, **scene.kwargs, threads=threads, out=reused)

            impls["carom out= (reused buffers)"] = call_out
        if case.bw_share is not None:
            impls[copy_name] = copier
        impls["numpy (vectorised formula)"] = lambda scene=scene: numpy_formula(scene)
        if nb is not None:
            fn = _numba_runner(nb, scene)
            if fn is not None:
                _numba_runner(nb, scene.take(slice(0, min(n, 64))))()  # compile
                impls[f"numba prange ({nb['threads']} threads)"] = fn
        if jx is not None and case.key != "m32":
            fn = _jax_runner(jx, scene)
            fn()  # compile for these shapes
            impls["jax jit(vmap)"] = fn
        if pp is not None:
            impls.update(_pinocchio_impls(pp))

        agree: dict[str, float | None] = {}
        keep: dict = {}

        def first(name, out, agree=agree, keep=keep):
            if name == "carom":
                keep["ours"] = out
            elif isinstance(out, dict) and "ours" in keep:
                agree[name] = _agreement(keep["ours"], out)

        best = _interleaved(impls, repeat, budget, first)
        ours = keep.pop("ours")
        # the oracle (slow): on at most 1e5 impacts, timed apart
        if case.key != "m32":
            sub_n = min(n, 20_000 if q else 100_000)
            small = scene.take(slice(0, sub_n))
            t_ref, res = _best(lambda s=small: reference.impact(s.v, **s.kwargs), 2, budget)
            ref_agree = _rel_rows(res.dv, np.asarray(ours.dv)[:sub_n])
            del res
        del ours

        t_c = best["carom"]
        # This scene's yardstick: the copy timed in its rounds, else the one taken first.
        case_bw = copier.bytes / best[copy_name] if copy_name in best else bw
        share = _bytes_per_impact(scene) * n / t_c / case_bw
        add(label, n, "carom", t_c, None, share, 1.0)
        t_core = best.get("carom core call alone", math.nan)
        split_rows.append(
            [
                label,
                _fmt_ns(t_c / n),
                _fmt_ns(t_core / n),
                _fmt_ns((t_c - t_core) / n),
                f"{_bytes_per_impact(scene)}",
            ]
        )
        for name, sec in best.items():
            if name in ("carom", "carom core call alone"):
                continue
            shr = None
            if name == copy_name:
                # As the time the copy takes for carom's bytes: share 100 %.
                sec = _bytes_per_impact(scene) * n / case_bw
                name = f"memory copy of carom's bytes ({case_bw / 1e9:.1f} GB/s)"
                shr = 1.0
                records.append({"table": "bandwidth", "scene": label, "copy_bytes_per_s": case_bw})
            if name.startswith("carom outputs"):
                shr = _bytes_per_impact(scene, sub) * n / sec / case_bw
            add(label, n, name, sec, agree.get(name), shr, sec / t_c)
        if case.key != "m32":
            add(
                label,
                sub_n,
                "carom.reference (oracle)",
                t_ref,
                ref_agree,
                None,
                t_ref * n / sub_n / t_c,
            )
        rows.append([""] * 8)

        # verdicts
        t_np = best["numpy (vectorised formula)"]
        t_nb = next((t for k, t in best.items() if k.startswith("numba")), None)
        if case.np_ratio is not None:
            r = t_np / t_c
            verdicts.append(
                (label, f">= {case.np_ratio:g}x NumPy", _fmt_ratio(r), r >= case.np_ratio)
            )
        if case.vs_numba:
            if t_nb is None:
                verdicts.append((label, "not slower than numba", "numba absent", None))
            else:
                r = t_nb / t_c
                verdicts.append((label, "not slower than numba", _fmt_ratio(r), r >= 1.0))
        if case.bw_share is not None:
            verdicts.append(
                (
                    label,
                    f">= {100 * case.bw_share:.0f}% of copy bandwidth",
                    f"{100 * share:.0f}%",
                    share >= case.bw_share,
                )
            )
        if case.key == "m32":
            if pp is None:
                verdicts.append((label, ">= 2x Pinocchio", "pinocchio absent", None))
            else:
                r = best["pinocchio impulseDynamics(M given)"] / t_c
                verdicts.append((label, ">= 2x Pinocchio (M given)", _fmt_ratio(r), r >= 2))
                r = best["pinocchio impulseDynamics(q, ...)"] / t_c
                verdicts.append((label, "   (vs impulseDynamics with crba)", _fmt_ratio(r), r >= 2))
        del scene, impls, pp

    # ---- one impact from Python
    label = "one impact from Python m=6"
    one = _scenes.particles(1, 6, 0, seed)
    v1 = np.ascontiguousarray(one.v[0])
    n1 = np.ascontiguousarray(one.kwargs["normal"][0])
    m1 = np.ascontiguousarray(one.kwargs["mass"][0])

    def call_one():
        return carom.impact(v1, n1, mass=m1)

    t1 = _per_call(call_one)
    core1 = _core_only(call_one)
    t1c = _per_call(core1) if core1 else math.nan
    add(label, 1, "carom.impact (1-D arrays)", t1, None, None, 1.0)
    add(label, 1, "  of which the core call", t1c)
    split_rows.append([label, _fmt_ns(t1), _fmt_ns(t1c), _fmt_ns(t1 - t1c), ""])
    lists = (v1.tolist(), n1.tolist(), m1.tolist())
    t1l = _per_call(lambda: carom.impact(lists[0], lists[1], mass=lists[2]))
    add(label, 1, "carom.impact (Python lists)", t1l, None, None, t1l / t1)
    sc1 = one.take(slice(0, 1))
    t1n = _per_call(lambda: numpy_formula(sc1))
    add(label, 1, "numpy formula, batch of 1", t1n, None, None, t1n / t1)
    verdicts.append((label, "<= 3 µs per call", f"{t1 * 1e6:.2f} µs", t1 <= 3e-6))

    copier.close()
    header = ["scene", "implementation", "N", "ns/impact", "M/s", "carom x", "copy bw", "agree"]
    print(_table(rows, header, right={2, 3, 4, 5, 6, 7}))
    print(
        "(carom x: how many times faster carom is than that row; copy bw: carom's bytes in + "
        "out per impact × impacts/s as a share of the copy bandwidth; agree: max relative "
        "difference from carom's v, dv, mu, lam)"
    )
    print("\ncarom's time split (ns/impact): the Python layer = carom.impact − the core call alone")
    print(
        _table(
            split_rows,
            ["scene", "carom.impact", "core", "python layer", "bytes/impact"],
            right={1, 2, 3, 4},
        )
    )
    for r in split_rows:
        records.append(
            {
                "table": "split",
                "scene": r[0],
                "carom_ns": r[1],
                "core_ns": r[2],
                "python_ns": r[3],
                "bytes_per_impact": r[4],
            }
        )
    print("\ntargets (issue 4)")
    vrows = []
    for scene_label, target, got, ok in verdicts:
        vrows.append(
            [scene_label, target, got, "skip" if ok is None else ("PASS" if ok else "FAIL")]
        )
        records.append(
            {"table": "targets", "scene": scene_label, "target": target, "got": got, "pass": ok}
        )
    print(_table(vrows, ["scene", "target", "measured", ""], right={2}))
    records.append({"table": "bandwidth", "copy_bytes_per_s": bw, "one_thread_bytes_per_s": bw1})
    for note in notes:
        print("note:", note)
    return records
