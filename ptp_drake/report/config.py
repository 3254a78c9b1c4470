"""Settings of one report and the two containers the sections fill (:class:`Figure`, :class:`Section`)."""

from __future__ import annotations

import dataclasses as dc
from pathlib import Path
from typing import Any

from ..errors import ConfigError


@dc.dataclass
class ReproduceConfig:
    """Settings of one report.

    Args:
        out: output directory.
        quick: short runs (duration ``quick_duration``), coarse Table 2 and maps, low-resolution figures.
        seed: seed of the pixel noise (Scenario.seed).
        quiet: no progress bar.
        duration: run length of the full report (s).
        quick_duration: run length with ``quick`` (s).
        table2_points: samples per Table 2 sweep (full).
        quick_table2_points: samples per Table 2 sweep (quick).
    """

    out: Path
    quick: bool = False
    seed: int = 0
    quiet: bool = False
    duration: float = 30.0
    quick_duration: float = 4.0
    table2_points: int = 179
    quick_table2_points: int = 7

    @property
    def run_duration(self) -> float:
        """Length of every run (s)."""
        return self.quick_duration if self.quick else self.duration

    @property
    def dpi(self) -> int:
        """Resolution of the run figures."""
        return 50 if self.quick else 80

    @property
    def fig_dir(self) -> Path:
        """Where the PNGs go (``out/fig``)."""
        return Path(self.out) / "fig"


@dc.dataclass
class Figure:
    """A figure of the report: file relative to the report, the paper figure it stands for, its caption."""

    file: str
    paper_figure: str
    caption: str
    section: str

    def to_json(self) -> dict:
        """The JSON form (results.json ``figures``)."""
        return dc.asdict(self)


@dc.dataclass
class Section:
    """One part of the report: HTML body, figures, deterministic data (results.json), wall times."""

    key: str
    title: str
    note: str = ""
    html: str = ""
    figures: list[Figure] = dc.field(default_factory=list)
    data: Any = None
    timings: dict = dc.field(default_factory=dict)


def check_out_dir(out: Path) -> Path:
    """Validate ``--out``: a directory (created with ``fig/`` if missing), not a file.

    Args:
        out: the path.
    Returns:
        The path.
    Raises:
        ConfigError: when it is a file or cannot be created.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {out} exists and is not a directory; give a directory for the report")
    try:
        (out / "fig").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out: cannot create the report directory {out}: {exc.strerror}") from None
    return out
