"""Command line: ``python -m carom bench`` (error against run time of carom's methods, and
against its peers) and ``python -m carom precision`` (the work-precision diagram)."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m carom", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    from . import _bench, _precision

    _bench.add_parser(sub)
    _precision.add_parser(sub)
    args = parser.parse_args(argv)
    return int(args.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
