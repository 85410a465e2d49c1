"""Placeholder for ``python -m carom precision`` (stub: the real module is someone else's)."""

from __future__ import annotations


def add_parser(subparsers):
    p = subparsers.add_parser("precision", help="precision study (not yet)")
    p.set_defaults(run=lambda args: print("not yet"))
    return p
