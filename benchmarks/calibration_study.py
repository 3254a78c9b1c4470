"""What the calibration is worth: final depth and parallelism errors with s* from the model (``--desired model``).

For each feature set (constant law) and scenario, the servo loop runs with s* predicted by the nominal model (the
ideal cross), by models calibrated from simulated views (``calibrate --simulate``, several calibration seeds) and by
the true model. Prints the Markdown table of the README and docs/calibration.md:

    PYTHONPATH=. python benchmarks/calibration_study.py [--scenarios ...] [--sensing analytic|rendered ...] [--json FILE]
    PYTHONPATH=. python benchmarks/calibration_study.py --from-json docs/calibration_study_analytic.json
    PYTHONPATH=. python benchmarks/calibration_study.py --quick   # one scenario, one seed, corrected, 5 s runs

It also prints how many servo runs it made and their rate (runs/s, wall time).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from ptp_drake.calibration.observations import ViewPlan
from ptp_drake.calibration.simulated import simulate_calibration
from ptp_drake.choices import SENSING, check_choice
from ptp_drake.config import load_scenario
from ptp_drake.features import FEATURE_SETS
from ptp_drake.sensor import Sensor
from ptp_drake.simulate import simulate

#: Gain and duration: the slowest mode of the table (`points` under `misaligned`, sigma = 0.35) decays by
#: exp(-0.5 * 0.35 * 150) = 4e-12, so the final pose is the equilibrium plus the pixel noise's jitter.
GAIN = 0.5
DURATION_S = 150.0


def study(
    scenario_name: str,
    sensing: str = "analytic",
    calibration_seeds: tuple[int, ...] = (0, 1, 2),
    features: tuple[str, ...] = tuple(FEATURE_SETS),
    duration: float = DURATION_S,
    gain: float = GAIN,
    views: int = 10,
    calibration_noise_px: float = 0.3,
    servo_noise: bool = False,
) -> dict:
    """{features: {"nominal" | "calibrated" | "true": [run summaries]}} plus the calibrations' line errors.

    ``servo_noise`` False runs the servo loop without the scenario's pixel noise, so the final errors are the
    model's alone (the true model then ends at the goal); the calibrations always see ``calibration_noise_px``.
    """
    check_choice(sensing, SENSING, "sensing")
    sc = load_scenario(scenario_name)
    sc.duration, sc.gain = duration, gain
    cal_sc = load_scenario(scenario_name)
    if not servo_noise:
        sc.pixel_noise_std = 0.0
    cals = [
        simulate_calibration(cal_sc, ViewPlan(views), calibration_noise_px, seed, "cross", sensing)
        for seed in calibration_seeds
    ]
    models = {
        "nominal": [Sensor.from_scenario(sc, "nominal")],
        "calibrated": [c.result.sensor() for c in cals],
        "true": [Sensor.from_scenario(sc, "true")],
    }
    out: dict[str, Any] = {
        "scenario": scenario_name,
        "sensing": sensing,
        "duration_s": duration,
        "gain": gain,
        "servo_noise": servo_noise,
        "calibration": {
            "seeds": list(calibration_seeds),
            "max_position_error_mm": float(max(c.position_error_m.max() for c in cals) * 1e3),
            "max_direction_error_deg": float(max(np.degrees(c.direction_error_rad.max()) for c in cals)),
        },
        "runs": {},
    }
    kw: dict[str, Any] = {"sensing": sensing} if sensing != "analytic" else {}
    for f in features:
        out["runs"][f] = {}
        for name, ms in models.items():
            rows = []
            for m in ms:
                s = simulate(sc, f, "constant", model=m, desired="model", **kw).summary()
                rows.append({k: s[k] for k in ("reason", "final_depth_error_mm", "final_parallelism_error_deg")})
            out["runs"][f][name] = rows
    return out


def _cell(rows: list[dict]) -> str:
    if any(r["reason"] != "converged" for r in rows):
        bad = sorted({r["reason"] for r in rows if r["reason"] != "converged"})
        n_bad = sum(r["reason"] != "converged" for r in rows)
        return f"{'/'.join(bad)}" + (f" ({n_bad} of {len(rows)})" if len(rows) > 1 else "")
    d = max(abs(r["final_depth_error_mm"]) for r in rows)
    a = max(r["final_parallelism_error_deg"] for r in rows)
    return " / ".join(f"{v:.2g}" if v >= 1e-6 else "<1e-6" for v in (d, a))


def markdown(results: list[dict]) -> str:
    """Rows: feature sets; columns: scenario x model; cells |depth error| (mm) / parallelism error (deg)."""
    head = ["features"] + [
        f"`{r['scenario']}` ({r['sensing']}): {m}" for r in results for m in ("nominal", "calibrated", "true")
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for f in results[0]["runs"]:
        cells = [_cell(r["runs"][f][m]) for r in results for m in ("nominal", "calibrated", "true")]
        lines.append(f"| {f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the study and print the Markdown table (``--from-json FILE`` only reprints a saved one)."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--from-json", nargs="+", help="print the table of saved results instead of running")
    p.add_argument("--scenarios", nargs="+", default=["misaligned", "misaligned-in-image"])
    p.add_argument("--sensing", nargs="+", choices=list(SENSING), default=["analytic", "analytic"])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--duration", type=float, default=DURATION_S)
    p.add_argument("--servo-noise", action="store_true", help="keep the scenario's pixel noise in the servo runs")
    p.add_argument("--json", help="also write the runs as JSON")
    p.add_argument("--quick", action="store_true", help="misaligned-in-image, analytic, seed 0, corrected, 5 s")
    a = p.parse_args(argv)
    if a.from_json:
        results = [r for f in a.from_json for r in json.load(open(f))]
        print(markdown(results))
        return 0
    if len(a.sensing) != len(a.scenarios):
        p.error("--sensing takes one value per scenario")
    if a.quick:
        a.scenarios, a.sensing, a.seeds, a.duration = ["misaligned-in-image"], ["analytic"], [0], 5.0
    features = ("corrected",) if a.quick else tuple(FEATURE_SETS)
    t0 = time.perf_counter()
    results = [
        study(s, m, tuple(a.seeds), features=features, duration=a.duration, servo_noise=a.servo_noise)
        for s, m in zip(a.scenarios, a.sensing)
    ]
    wall = time.perf_counter() - t0
    print(markdown(results))
    n = len(results) * len(features) * (len(a.seeds) + 2)  # nominal, each calibration, true
    print(
        f"\n{n} servo runs of {a.duration:g} s (and {len(results) * len(a.seeds)} calibration fits) in {wall:.1f} s "
        f"wall: {n / wall:.3g} runs/s"
    )
    for r in results:
        c = r["calibration"]
        print(
            f"\n{r['scenario']} ({r['sensing']}): calibrations (seeds {c['seeds']}) within "
            f"{c['max_position_error_mm']:.3f} mm at Z* and {c['max_direction_error_deg']:.4f} deg"
        )
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(results, fh, indent=1, allow_nan=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
