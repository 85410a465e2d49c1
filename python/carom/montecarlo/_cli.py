"""``python -m carom montecarlo``: a built-in experiment run and summarised as a table."""

from __future__ import annotations

import sys


def add_parser(sub) -> None:
    from .experiments import ALL

    p = sub.add_parser(
        "montecarlo",
        help="a Monte Carlo run of a built-in experiment, summarised as a table",
        description="Run a built-in Monte Carlo experiment of impacts (carom.montecarlo) and "
        "print its statistics, with the closed-form values where the experiment has them.",
    )
    p.add_argument("experiment", nargs="?", default="wall", choices=sorted(ALL))
    p.add_argument("--n", type=float, default=1e6, help="samples (default 1e6)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--chunk", type=int, default=None, help="samples per chunk (default 262144)")
    p.add_argument("--bins", type=int, default=None, help="histogram bins per observable")
    p.add_argument("--quantiles", action="store_true", help="keep quantile digests")
    p.add_argument("--level", type=float, default=0.95, help="confidence level (default 0.95)")
    p.add_argument(
        "--scheduler", metavar="ADDRESS", default=None, help="a Dask scheduler to run the chunks on"
    )
    p.add_argument("--keep", metavar="DIR", default=None, help="write every sample (Parquet)")
    p.add_argument("--plot", metavar="FILE", default=None, help="save the summary's plot")
    p.add_argument(
        "--progress", action="store_true", default=None, help="a progress bar (default: on a tty)"
    )
    p.add_argument("--no-progress", dest="progress", action="store_false")
    p.set_defaults(run=_main)


def _main(args) -> int:
    from . import run
    from .experiments import ALL

    n = int(args.n)
    if n != args.n or n <= 0:
        print(f"--n must be a positive whole number, got {args.n:g}", file=sys.stderr)
        return 2
    ex = ALL[args.experiment]()
    client = None
    if args.scheduler:
        from dask.distributed import Client

        client = Client(args.scheduler)
    print(f"{ex.name}: {ex.description}")
    try:
        s = run(
            ex.sample,
            n,
            seed=args.seed,
            chunk=args.chunk,
            bins=args.bins or (50 if args.plot else None),
            quantiles=args.quantiles,
            progress=args.progress,
            client=client,
            keep=args.keep,
        )
    except KeyboardInterrupt:
        print("\ninterrupted: no summary", file=sys.stderr)
        return 130
    finally:
        if client is not None:
            client.close()
    print(s.table(args.level, truth=ex.truth))
    counts = s.status_counts or {}
    for name, p in ex.p_status.items():
        got = next((v for k, v in counts.items() if k.name == name), 0)
        print(f"P({name}) = {got / n:.6g} (exact {p:.6g})")
    if args.plot:
        s.plot(args.plot)
        print(f"wrote {args.plot}")
    return 0
