"""Ctrl-C while the command line starts: deferring SIGINT over the imports, and telling an ImportError it caused.

:mod:`ptp_drake.cli` imports every command under :func:`deferred_interrupt`; :mod:`ptp_drake.cli.main` asks
:func:`caused_by_interrupt` whether an ImportError is a Ctrl-C inside a Drake extension's initialisation.
"""

from __future__ import annotations

import contextlib
import signal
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
