"""``python -m carom bench``: error against run time on the built-in scenes.

Four reports, each measured in one process so that the ratios are fair on a noisy machine
(every timing is the best of several runs):

* default: every method of carom (and the NumPy oracle :mod:`carom.reference`) on the
  scenes of :mod:`carom.scenes`, with the kinetic-energy-norm relative error of ``Δv``
  against 60-digit mpmath truth on a subsample of each batch;
* ``--peers``: carom (default method, float64, all cores) against hand-vectorised NumPy,
  a numba ``prange`` loop, ``jax.jit(jax.vmap(...))`` and Pinocchio's ``impulseDynamics``
  where installed, with the share of memory-copy bandwidth each carom run reaches, the
  split of carom's time between its Python layer and the core, and pass/fail against the
  speed targets (a multiple of NumPy's speed, a share of the copy bandwidth, no slower
  than numba, twice Pinocchio's speed, 3 µs for one impact from Python);
* ``--scaling``: time per impact against the number of coordinates ``m`` and the batch
  size, one impact given as arrays against the same given as Python lists, and the peak
  memory of a ten-million-impact batch;
* ``--events``: event-driven runs of :mod:`carom.events` (billiards, Galperin's blocks,
  disks in a box) against a numba loop written for each system, a Python loop calling
  :func:`carom.impact`, and the PyPI ``billiards`` package, as impacts per second per core;
* ``--montecarlo``: :func:`carom.montecarlo.run` beside the bare impacts on the same chunks
  (the run's overhead), with its sampling, and on a two-process Dask cluster.

``m`` is the number of degrees of freedom (coordinates), ``k`` the number of bilateral
constraint rows kept through the impact.
"""

# One job a module: methods (the default report), peers/ (one module per peer, and
# peers/report.py: the --peers report with its speed targets), scaling (--scaling), events
# (--events, its numba peers in peers/numba_events.py), montecarlo (--montecarlo),
# bandwidth (the memory-copy yardstick), split (carom's time split into Python layer and
# core), timing and tables (how everything is timed and printed).

from __future__ import annotations

import argparse
import json
import time

from .events import events_table
from .methods import methods_table
from .montecarlo import montecarlo_table
from .peers.report import peers_table
from .scaling import scaling_table
from .tables import header, jsonable, meta


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``bench`` subcommand."""
    p = subparsers.add_parser(
        "bench",
        help="error against run time of carom's methods on the built-in scenes",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--quick", action="store_true", help="small batches, few repeats (seconds)")
    p.add_argument(
        "--threads", type=int, default=None, help="worker threads for carom (default: all)"
    )
    p.add_argument(
        "--size",
        type=int,
        default=None,
        help="impacts per scene (default 100000; robot scenes get a fifth)",
    )
    p.add_argument("--repeat", type=int, default=None, help="best of this many runs")
    p.add_argument(
        "--truth", type=int, default=None, help="impacts per scene checked against mpmath"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the scenes (default 0)")
    p.add_argument("--json", metavar="PATH", help="write the measurements as JSON records")
    p.add_argument(
        "--peers",
        action="store_true",
        help="carom against NumPy, numba, JAX, Pinocchio, with the speed targets",
    )
    p.add_argument(
        "--events",
        action="store_true",
        help="event-driven runs (carom.events) against numba loops, a Python loop, billiards",
    )
    p.add_argument(
        "--montecarlo",
        action="store_true",
        help="carom.montecarlo.run beside the bare impacts, with its sampling, and on Dask",
    )
    p.add_argument(
        "--scaling",
        action="store_true",
        help="time per impact against m and batch size; one impact as arrays and as lists",
    )
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Entry point of ``python -m carom bench``."""
    if args.threads is not None and args.threads < 1:
        raise SystemExit("--threads must be >= 1")
    records: list[dict] = []
    t0 = time.perf_counter()
    print(header(args))
    if not (args.peers or args.scaling or args.events or args.montecarlo):
        records += methods_table(args)
    if args.peers:
        records += peers_table(args)
    if args.scaling:
        records += scaling_table(args)
    if args.events:
        records += events_table(args)
    if args.montecarlo:
        records += montecarlo_table(args)
    print(f"\ntotal {time.perf_counter() - t0:.1f} s")
    if args.json:
        doc = {"meta": meta(args), "records": records}
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=1, default=jsonable)
        print(f"wrote {len(records)} records to {args.json}")
    return 0
