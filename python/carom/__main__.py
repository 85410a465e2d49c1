"""Command line: ``python -m carom bench`` (error against run time of carom's methods, and
against its peers), ``python -m carom precision`` (the work-precision diagram) and
``python -m carom montecarlo`` (a Monte Carlo run of a built-in experiment)."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m carom", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    from .montecarlo import _cli

    _cli.add_parser(sub)
    try:
        from . import _bench, _precision
    except ImportError as exc:
        if exc.name != "mpmath":
            raise
        # Both measure against mpmath: say so when one of them is asked for.
        argv = sys.argv[1:] if argv is None else argv
        if argv and argv[0] in ("bench", "precision"):
            parser.exit(2, f"{parser.prog}: {exc}\n")
    else:
        _bench.add_parser(sub)
        _precision.add_parser(sub)
    args = parser.parse_args(argv)
    return int(args.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
