"""A dependency-free text progress bar for long batch jobs (maps, reproduce)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """``with Progress(total, "maps") as bar: bar.update()`` draws ``label [####....] 45% 450/1000 1.2 s``.

    Args:
        total: number of work units (> 0).
        label: text in front of the bar.
        stream: where to draw (stderr by default, so stdout stays parseable).
        enabled: False draws nothing (quiet mode).
        min_interval: seconds between redraws.
    """

    def __init__(
        self,
        total: int,
        label: str = "",
        stream: TextIO | None = None,
        enabled: bool = True,
        width: int = 30,
        min_interval: float = 0.1,
    ):
        if total <= 0:
            raise ValueError(f"total: must be > 0, got {total}")
        self.total, self.label, self.width = int(total), label, width
        self.stream = stream if stream is not None else sys.stderr
        self.enabled, self.min_interval = enabled, min_interval
        self.done, self._t0, self._last = 0, time.perf_counter(), -1.0

    def __enter__(self) -> Progress:
        self._draw(force=True)
        return self

    def __exit__(self, *exc) -> None:
        self._draw(force=True)
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()

    def update(self, n: int = 1, label: str | None = None) -> None:
        """Advance by ``n`` units (optionally changing the label)."""
        self.done = min(self.total, self.done + n)
        if label is not None:
            self.label = label
        self._draw()

    def _draw(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last < self.min_interval and self.done < self.total:
            return
        self._last = now
        frac = self.done / self.total
        fill = int(round(frac * self.width))
        self.stream.write(
            f"\r{self.label} [{'#' * fill}{'.' * (self.width - fill)}] {100 * frac:3.0f}% "
            f"{self.done}/{self.total} {now - self._t0:.1f} s"
        )
        self.stream.flush()
