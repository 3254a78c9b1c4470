"""``ptp-drake reproduce``: the paper's simulation study regenerated into one HTML report.

Modules: :mod:`.figures` (the paper's figures, claims and our known differences), :mod:`.runs`
(simulation and run records), :mod:`.sections` (one function per section), :mod:`.html` (the page),
:mod:`.diagram` (the loop picture). ``results.json`` holds only numbers that a rerun with the same
seed reproduces bit for bit; wall times go to ``timings.json``.
"""

from __future__ import annotations

import dataclasses as dc
import json
import time

from ..outputs import staged_dir
from ..progress import Progress
from ..table2 import check_table2_args
from ..validation import check_fields, check_number, check_seed
from . import sections as S
from .campaign import campaign_section
from .config import Figure, ReproduceConfig, Section, check_out_dir
from .curved import curved_section
from .diagram import diagram_blocks, render_diagram
from .figures import ARM_CLAIM_RUNS, ARM_FIGURES, EXTRA_FIGURES, SIM_FIGURES
from .html import PAPER_CITATION, build_html
from .layouts import layouts_section
from .runs import run_matrix, write_runs_csv
from .sensing import sensing_section, sensing_units

__all__ = ["ReproduceConfig", "Figure", "Section", "reproduce", "check_out_dir", "render_diagram", "diagram_blocks"]


def reproduce(cfg: ReproduceConfig) -> dict:
    """Regenerate the simulation study into ``cfg.out`` (index.html, fig/*.png, results.json, runs.csv,
    timings.json).

    Args:
        cfg: report settings.
    Returns:
        The content of results.json.
    Raises:
        ConfigError: on a bad output directory or seed.

    The report is built in a directory beside ``cfg.out`` and swapped into place when complete
    (outputs.staged_dir): an interrupted or failed run leaves the previous complete report, or nothing.
    """
    check_fields(cfg)
    check_seed(cfg.seed, "--seed")
    for name in ("duration", "quick_duration"):
        check_number(getattr(cfg, name), name, 0.0, 3600.0, lo_open=True)
    check_table2_args(0.6, 0.15, cfg.quick_table2_points if cfg.quick else cfg.table2_points)
    with staged_dir(cfg.out, markers=REPORT_MARKERS) as stage:
        return _build_report(dc.replace(cfg, out=stage))


#: Files that mark a directory as a previous report (staged_dir replaces only such a directory).
REPORT_MARKERS = ("index.html", "results.json")


def _build_report(cfg: ReproduceConfig) -> dict:
    """Write the whole report into ``cfg.out`` (a fresh staging directory) and return results.json's content."""
    check_out_dir(cfg.out)
    t_start = time.perf_counter()
    total = (
        1
        + len(S.camera_runs())
        + len(SIM_FIGURES)
        + len(EXTRA_FIGURES)
        + 3  # diagram, runs, figs, 26/T2/maps
        + len(S.ARM_RUNS)
        + len(ARM_FIGURES)
        + len(ARM_CLAIM_RUNS)
        + 4  # curved and moving parts, layouts, campaign
        + sensing_units(cfg)
    )
    with Progress(total, "reproduce".ljust(48), enabled=not cfg.quiet) as bar:
        diagram = S.diagram_section(cfg, bar)
        results, walls = run_matrix(S.camera_runs(), cfg, bar=bar)
        runs = S.runs_section(results, walls)
        figures = S.figures_section(results, cfg, bar)
        sections = [
            diagram,
            runs,
            figures,
            S.fig26_section(cfg, bar),
            S.table2_section(cfg, bar),
            S.maps_section(cfg, bar),
            S.arm_section(cfg, bar),
            curved_section(cfg, bar),
            layouts_section(cfg, bar),
            campaign_section(cfg, bar),
            sensing_section(cfg, bar),
        ]
    by_key = {s.key: s for s in sections}
    all_runs = list(runs.data) + list(by_key["arm"].data)
    results_json = {
        "paper": PAPER_CITATION,
        "quick": cfg.quick,
        "seed": cfg.seed,
        "duration_s": cfg.run_duration,
        "runs": all_runs,
        "epipolar": figures.data["epipolar"],
        "fig26": by_key["fig26"].data,
        "table2": by_key["table2"].data,
        "maps": by_key["maps"].data,
        "curved": by_key["curved"].data,
        "layouts": by_key["layouts"].data,
        "campaign": by_key["campaign"].data,
        "sensing": by_key["sensing"].data,
        "figures": [f.to_json() for s in sections for f in s.figures],
        "sections": {s.key: s.title for s in sections},
    }
    (cfg.out / "results.json").write_text(
        json.dumps(results_json, indent=1, allow_nan=False, ensure_ascii=False) + "\n"
    )
    write_runs_csv(cfg.out / "runs.csv", all_runs)
    (cfg.out / "index.html").write_text(build_html(sections, cfg))
    timings = {k: v for s in sections for k, v in s.timings.items()}
    timings["total"] = time.perf_counter() - t_start
    (cfg.out / "timings.json").write_text(json.dumps(timings, indent=1) + "\n")
    return results_json
