"""Command line: ``ptp-drake simulate | stability | table2 | maps | reproduce``; one module per command.

``main`` imports the commands (and Drake) when called, so a Ctrl-C while Drake loads also ends with
one line and exit 130 instead of a traceback.
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """Run ``ptp-drake`` (``cli.main.main``): exit 0, 1 (a run that did not converge), 2 (bad input), 130 (Ctrl-C)."""
    try:
        from .main import main as run
    except KeyboardInterrupt:
        print("ptp-drake: interrupted while loading", file=sys.stderr)
        return 130
    return run(argv)


def build_parser():
    """The ``ptp-drake`` argument parser (``cli.main.build_parser``)."""
    from .main import build_parser as build

    return build()


__all__ = ["build_parser", "main"]
