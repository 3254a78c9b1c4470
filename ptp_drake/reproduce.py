"""Compatibility module: the report lives in :mod:`ptp_drake.report`.

``from ptp_drake.reproduce import render_diagram`` and ``python -m ptp_drake.reproduce --out DIR``
keep working.
"""

from __future__ import annotations

import sys

from .report import Figure, ReproduceConfig, Section, check_out_dir, diagram_blocks, render_diagram, reproduce

__all__ = [
    "ReproduceConfig",
    "Figure",
    "Section",
    "reproduce",
    "check_out_dir",
    "render_diagram",
    "diagram_blocks",
    "main",
]


def main(argv: list[str] | None = None) -> int:
    """``python -m ptp_drake.reproduce --out DIR [--quick]`` (same as ``ptp-drake reproduce``)."""
    from .cli import main as cli_main

    return cli_main(["reproduce", *(argv if argv is not None else sys.argv[1:])])


if __name__ == "__main__":
    sys.exit(main())
