"""Report section ``campaign``: the image feature sets compared by a robustness campaign (batched route).

About 2,000 runs per feature set (100 with ``--quick``), constant law, each run drawing a laser-cross
misalignment, laser direction errors, intrinsic errors and a start pose with the magnitudes of the paper's
Section 5.1.2 errors (translation (4, 10, 9) cm: 8 cm rms per axis; rotation (12, 9, -15) deg: 12 deg rms
per angle), 0.5 px noise, image bounds off (as the paper's simulation, docs/paper_differences.md item 8). The plane features
and the current laws need the Drake route (a plane fit per frame), too slow for this size: not included.
"""

from __future__ import annotations

import shutil
import time

from pydrake.common.yaml import yaml_dump_typed

from ..campaign.run import run_campaign
from ..campaign.spec import CampaignSpec
from ..config import load_scenario
from ..features import FEATURE_SETS, feature_label
from ..progress import Progress
from .config import Figure, ReproduceConfig, Section
from .html import esc, html_table

#: Draw deviations of the report's campaign (CampaignSpec fields).
TRANSLATION_STD, ROTATION_STD, DIRECTION_STD, INTRINSICS_STD = 0.08, 12.0, 0.3, 0.05
TILT_MAX, DISTANCE = 30.0, (0.8, 1.3)
#: Runs per feature set (full report, --quick).
RUNS, QUICK_RUNS = 2000, 100


def report_spec(cfg: ReproduceConfig, scenario_file: str) -> CampaignSpec:
    """The campaign of the report (in-process, deterministic for a seed)."""
    return CampaignSpec(
        features=[f for f, cls in FEATURE_SETS.items() if cls.batched],
        laws=["constant"],
        scenario=scenario_file,
        runs=QUICK_RUNS if cfg.quick else RUNS,
        seed=cfg.seed,
        route="batched",
        workers=0,
        translation_std=TRANSLATION_STD,
        rotation_std=ROTATION_STD,
        direction_std=DIRECTION_STD,
        intrinsics_std=INTRINSICS_STD,
        max_tilt=TILT_MAX,
        distance=list(DISTANCE),
    )


def _table_rows(groups: list[dict]) -> list[list[str]]:
    """HTML cells of the section's table, one row per feature set."""
    return [
        [
            esc(feature_label(g["features"])),
            str(g["runs"]),
            f"{100 * g['converged'] / g['runs']:.1f} % [{100 * g['success_rate_wilson95'][0]:.1f}, "
            f"{100 * g['success_rate_wilson95'][1]:.1f}]",
            esc(", ".join(f"{k} {v}" for k, v in g["reasons"].items())),
            "-" if g["median_final_error_ratio"] is None else f"{g['median_final_error_ratio']:.3f}",
        ]
        for g in groups
    ]


def _note(spec: CampaignSpec) -> str:
    """The section's note: what each run draws and what success means."""
    return (
        f"{spec.runs} runs per feature set, constant law, 30 s at 40 ms, batched route (same outcomes as the "
        f"Drake diagram, tests/test_campaign.py). Each run draws the cross translation (σ = "
        f"{100 * TRANSLATION_STD:.0f} cm per axis) and rotation (σ = {ROTATION_STD:.0f}° "
        f"per angle: the size of the paper's Section 5.1.2 misalignment), laser directions (σ = "
        f"{DIRECTION_STD}°), K_u, K_v, U_0, V_0 (σ = {INTRINSICS_STD}), the initial "
        f"tilt (±{TILT_MAX:.0f}° on each Appendix A angle) and distance "
        f"({DISTANCE[0]}-{DISTANCE[1]} m); 0.5 px noise, no image bounds. Success = "
        "‖e(T)‖ ≤ 0.1 ‖e(0)‖, with its Wilson 95 % interval. Not a paper figure: the paper judges robustness from "
        "one run per scenario. The plane features and the current laws (Drake route only) are not included."
    )


def campaign_section(cfg: ReproduceConfig, bar: Progress | None = None) -> Section:
    """Success rates of the image feature sets over random sensors and start poses (runs.csv in ``campaign/``)."""
    t0 = time.perf_counter()
    out = cfg.out / "campaign"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    sc = load_scenario("ideal")
    sc.name, sc.image_bounds, sc.pixel_noise_std = "campaign", False, 0.5
    (out / "scenario.yaml").write_text(yaml_dump_typed(sc))
    spec = report_spec(cfg, str(out / "scenario.yaml"))
    summary = run_campaign(spec, out, progress=False, dpi=cfg.dpi)
    keys = ("features", "law", "route", "runs", "converged", "success_rate_wilson95", "reasons")
    groups = [{k: g[k] for k in keys + ("median_final_error_ratio",)} for g in summary["groups"]]
    data = {
        "runs_per_feature_set": spec.runs,
        "deviations": {k: getattr(spec, k) for k in ("translation_std", "rotation_std", "direction_std")}
        | {k: getattr(spec, k) for k in ("intrinsics_std", "max_tilt", "distance")},
        "noise_px": 0.5,
        "groups": groups,
    }
    rows = _table_rows(groups)
    note = _note(spec)
    caps = {
        "success_vs_parameters.png": (
            "campaign success rates",
            "Success rate against each drawn parameter (quantile bins, Wilson 95 %).",
        ),
        "domain_of_attraction.png": (
            "campaign domain of attraction",
            "Converged (green) and failed (red) runs over the initial (tilt, distance).",
        ),
    }
    figures = [Figure(f"campaign/{name}", fig, cap, "campaign") for name, (fig, cap) in caps.items()]
    if bar is not None:
        bar.update(label="reproduce: campaign".ljust(48))
    return Section(
        "campaign",
        "Robustness campaign: success rates over random sensors and start poses",
        note=note,
        html=html_table(["features", "runs", "success [95 %]", "end reasons", "median ‖e(T)‖/‖e(0)‖"], rows, "runs"),
        figures=figures,
        data=data,
        timings={"campaign": time.perf_counter() - t0},
    )
