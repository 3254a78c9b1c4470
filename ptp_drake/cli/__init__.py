"""Command line: ``ptp-drake simulate | stability | table2 | maps | reproduce``; one module per command.

Importing this package loads every command and Drake (about a second). A Ctrl-C in that window is
deferred to the end of the imports (inside a Drake extension's initialisation it would print a
traceback) and :func:`main` then ends with one line and exit 130 before any work.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from collections.abc import Iterator


def caused_by_interrupt(exc: BaseException) -> bool:
    """True if a KeyboardInterrupt is ``exc`` or in its cause/context chain."""
    seen = set()
    link: BaseException | None = exc
    while link is not None and id(link) not in seen:
        if isinstance(link, KeyboardInterrupt):
            return True
        seen.add(id(link))
        link = link.__cause__ or link.__context__
    return False


@contextlib.contextmanager
def deferred_interrupt() -> Iterator[list[int]]:
    """Record a SIGINT instead of raising it inside the block (main thread, SIGINT not ignored); yields the
    list that receives it."""
    pending: list[int] = []
    try:
        old = signal.getsignal(signal.SIGINT)
        if old is signal.SIG_IGN or old is None:
            raise ValueError("SIGINT is ignored or not handled by Python")
        signal.signal(signal.SIGINT, lambda signum, frame: pending.append(signum))
    except ValueError:  # not the main thread, or ignored: leave the handler alone
        yield pending
        return
    try:
        yield pending
    finally:
        signal.signal(signal.SIGINT, old)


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
