"""Command line: ``python -m carom bench`` (error against run time of carom's methods, and
against its peers) and ``python -m carom precision`` (the work-precision diagram)."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m carom", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    try:
        from . import _bench, _precision
    except ImportError as exc:
        if exc.name != "mpmath":
            raise
        parser.exit(2, f"{parser.prog}: {exc}\n")  # both commands measure against mpmath

    _bench.add_parser(sub)
    _precision.add_parser(sub)
    args = parser.parse_args(argv)
    return int(args.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
