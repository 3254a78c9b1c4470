"""Command line: ``ptp-drake simulate | stability | table2 | maps | reproduce``; one module per command.

``main`` imports the commands (and Drake) when called, so a Ctrl-C while Drake loads also ends with
one line and exit 130 instead of a traceback.
"""

from __future__ import annotations

import contextlib
import signal
import sys


def main(argv: list[str] | None = None) -> int:
    """Run ``ptp-drake`` (``cli.main.main``): exit 0, 1 (a run that did not converge), 2 (bad input), 130 (Ctrl-C)."""
    with _deferred_interrupt() as pending:  # Ctrl-C inside a Drake extension's init would print its traceback
        from .. import simulate  # noqa: F401 (the heavy imports, all of them under the deferral)
        from .main import build_parser as build
        from .main import main as run

        build()  # imports every command module
    if pending:
        print("ptp-drake: interrupted while loading", file=sys.stderr)
        return 130
    return run(argv)


@contextlib.contextmanager
def _deferred_interrupt():
    """Record a SIGINT instead of raising it inside the block (main thread, SIGINT not ignored); yields the
    list that receives it."""
    pending: list[int] = []
    try:
        old = signal.getsignal(signal.SIGINT)
        if old is signal.SIG_IGN:
            raise ValueError("SIGINT is ignored")
        signal.signal(signal.SIGINT, lambda signum, frame: pending.append(signum))
    except ValueError:  # not the main thread, or ignored: leave the handler alone
        yield pending
        return
    try:
        yield pending
    finally:
        signal.signal(signal.SIGINT, old)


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


def build_parser():
    """The ``ptp-drake`` argument parser (``cli.main.build_parser``)."""
    from .main import build_parser as build

    return build()


__all__ = ["build_parser", "main"]
