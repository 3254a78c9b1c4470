"""Command line: ``ptp-drake simulate | stability | table2 | maps | reproduce``; one module per command.

Importing this package loads every command and Drake (about a second). A Ctrl-C in that window is
deferred to the end of the imports (inside a Drake extension's initialisation it would print a
traceback) and :func:`main` then ends with one line and exit 130 before any work.
"""

from __future__ import annotations

import sys

from .interrupt import caused_by_interrupt, deferred_interrupt

with deferred_interrupt() as _pending:
    from .. import simulate as _simulate  # noqa: F401 (the heavy imports, all under the deferral)
    from .main import build_parser
    from .main import main as _run

    build_parser()  # imports every command module

#: A Ctrl-C arrived while this package was imported: :func:`main` exits 130 at once.
INTERRUPTED_WHILE_LOADING = bool(_pending)


def main(argv: list[str] | None = None) -> int:
    """Run ``ptp-drake`` (``cli.main.main``): exit 0, 1 (a run that did not converge), 2 (bad input), 130 (Ctrl-C)."""
    if INTERRUPTED_WHILE_LOADING:
        print("ptp-drake: interrupted while loading", file=sys.stderr)
        return 130
    return _run(argv)


__all__ = ["build_parser", "caused_by_interrupt", "deferred_interrupt", "main"]
