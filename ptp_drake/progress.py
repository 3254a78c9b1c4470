"""Progress of the long batch jobs (maps, reproduce), drawn by tqdm.

On a terminal the bar updates in place; into a file or a pipe (a CI log, ``2> log``) no
carriage-return updates are written, only one line when the job ends.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

from tqdm import tqdm

#: Labels are cut or padded to this width, so a long label never moves the bar.
LABEL_WIDTH = 36


def _fixed(label: str) -> str:
    label = " ".join(label.split())
    return label[:LABEL_WIDTH].ljust(LABEL_WIDTH)


class Progress:
    """``with Progress(total, "maps") as bar: bar.update()``: a tqdm bar with a fixed-width label.

    Args:
        total: number of work units (> 0).
        label: text in front of the bar (cut or padded to ``LABEL_WIDTH``).
        stream: where to draw (stderr by default, so stdout stays parseable).
        enabled: False draws nothing (quiet mode).
        min_interval: seconds between redraws on a terminal.
    """

    def __init__(
        self,
        total: int,
        label: str = "",
        stream: TextIO | None = None,
        enabled: bool = True,
        min_interval: float = 0.1,
    ):
        if total <= 0:
            raise ValueError(f"total: must be > 0, got {total}")
        self.total, self.label, self._first_label = int(total), label, label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.is_terminal = bool(getattr(self.stream, "isatty", lambda: False)())
        self.done, self._t0 = 0, time.perf_counter()
        self._bar: tqdm | None = None
        if enabled and self.is_terminal:
            self._bar = tqdm(
                total=self.total,
                desc=_fixed(label),
                file=self.stream,
                mininterval=min_interval,
                dynamic_ncols=True,
                leave=True,
                bar_format="{desc} {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} {elapsed}",
            )

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """End the bar: on a terminal tqdm's last line, elsewhere one summary line."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif self.enabled:
            label = " ".join(self._first_label.split())
            self.stream.write(f"{label}: {self.done}/{self.total} in {time.perf_counter() - self._t0:.1f} s\n")
            self.stream.flush()
        self.enabled = False  # a second close writes nothing

    def update(self, n: int = 1, label: str | None = None) -> None:
        """Advance by ``n`` units (optionally changing the label)."""
        n = max(0, min(int(n), self.total - self.done))
        self.done += n
        if label is not None:
            self.label = label
        if self._bar is not None:
            if label is not None:
                self._bar.set_description_str(_fixed(label), refresh=False)
            self._bar.update(n)
