"""Final accuracy of the servo loop with a calibrated cross, per calibration seed: the table of docs/calibration.md.

For each seed: ``calibrate --simulate`` of ``misaligned-in-image`` (the view plan below; rendered or analytic
observations), then the servo loop with that sensor file and s* predicted by the model (``--desired model``),
constant law, on the analytic route (no pixel noise in the loop: the calibration's part of the error) and, for the
first ``--rendered-seeds`` seeds, on the rendered route (the frames rendered, formed and detected: the whole error).
Prints one row per seed (RMS, line errors at Z*, stated 1-sigma, final depth / parallelism errors) and the worst
of each column:

    PYTHONPATH=. python benchmarks/calibration_accuracy.py [--seeds 20] [--views 20] [--depths 0.6 1.2] \
        [--max-tilt 15] [--cal-sensing rendered] [--noise 0] [--rendered-seeds 20] [--json FILE]
    PYTHONPATH=. python benchmarks/calibration_accuracy.py --from-json docs/calibration_accuracy.json
    PYTHONPATH=. python benchmarks/calibration_accuracy.py --quick   # 2 seeds, analytic, 5 s runs

It also prints its rate (servo runs/s, wall time).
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
from ptp_drake.config import load_scenario
from ptp_drake.simulate import simulate

SCENARIO = "misaligned-in-image"
#: Gain and duration of the servo runs: the slowest mode of `points` here decays by exp(-1 * 20 * sigma); the
#: analytic runs of the same length show the settled error (``--duration`` to check it with a longer run).
GAIN = 1.0
DURATION_S = 20.0


def one_seed(seed: int, plan: ViewPlan, a: argparse.Namespace, rendered: bool) -> dict[str, Any]:
    """Calibrate with ``seed`` and run the loop on the analytic (and, if ``rendered``, the rendered) route."""
    cal = simulate_calibration(load_scenario(SCENARIO), plan, a.noise, seed, "cross", a.cal_sensing)
    j = cal.result.to_json()
    row: dict[str, Any] = {
        "seed": seed,
        "rms_px": j["rms_px"],
        "noise_px": j["noise_px"],
        "n_views": j["n_views"],
        "rejected": len(j["rejected"]),
        "line_error_mm": float(cal.position_error_m.max() * 1e3),
        "direction_error_deg": float(np.degrees(cal.direction_error_rad.max())),
        "stated_se_mm": float(max(u["position_m"] for u in j["line_uncertainty"]) * 1e3),
        "runs": {},
    }
    sc = load_scenario(SCENARIO)
    sc.duration, sc.gain, sc.pixel_noise_std = a.duration, a.gain, 0.0
    routes = ["analytic", "rendered"] if rendered else ["analytic"]
    for route in routes:
        for f in a.features:
            t0 = time.perf_counter()
            s = simulate(sc, f, "constant", model=cal.result.sensor(), desired="model", sensing=route).summary()
            row["runs"][f"{route}/{f}"] = {
                "reason": s["reason"],
                "depth_mm": s["final_depth_error_mm"],
                "parallelism_deg": s["final_parallelism_error_deg"],
                "wall_s": time.perf_counter() - t0,
            }
    return row


def _cell(run: dict | None) -> str:
    if run is None:
        return ""
    if run["reason"] != "converged":
        return run["reason"]
    return f"{run['depth_mm']:+.3f} / {run['parallelism_deg']:.4f}"


def markdown(result: dict) -> str:
    """One row per seed; the run cells are final depth error (mm) / parallelism error (deg)."""
    keys = [f"{r}/{f}" for r in ("analytic", "rendered") for f in result["features"]]
    keys = [k for k in keys if any(k in row["runs"] for row in result["rows"])]
    head = ["seed", "RMS (px)", "line error at Z* (mm)", "direction error (deg)", "stated 1σ at Z* (mm)"]
    head += [f"{k.replace('/', ' loop, ')}: depth (mm) / parallelism (deg)" for k in keys]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in result["rows"]:
        cells = [str(row["seed"]), f"{row['rms_px']:.3f}", f"{row['line_error_mm']:.4f}"]
        cells += [f"{row['direction_error_deg']:.4f}", f"{row['stated_se_mm']:.4f}"]
        cells += [_cell(row["runs"].get(k)) for k in keys]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\n" + worst(result, keys)


def worst(result: dict, keys: list[str]) -> str:
    """The ranges of the calibration columns and the worst |depth| and parallelism error of each loop."""
    rows = result["rows"]

    def rng(name: str) -> str:
        v = [r[name] for r in rows]
        return f"{min(v):.4g}-{max(v):.4g}"

    out = [
        f"* {len(rows)} calibrations: RMS {rng('rms_px')} px, line error at Z* {rng('line_error_mm')} mm, direction "
        f"{rng('direction_error_deg')} deg, stated 1-sigma {rng('stated_se_mm')} mm"
    ]
    for k in keys:
        runs = [r["runs"][k] for r in rows if k in r["runs"]]
        ok = [r for r in runs if r["reason"] == "converged"]
        if not ok:
            out.append(f"* {k}: none of {len(runs)} converged")
            continue
        d = max(abs(r["depth_mm"]) for r in ok)
        p = max(r["parallelism_deg"] for r in ok)
        out.append(
            f"* {k}: {len(ok)} of {len(runs)} converged, worst |depth error| {d:.4f} mm, parallelism {p:.4f} deg"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Run the seeds and print the table (``--from-json FILE`` only reprints a saved one)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--from-json", help="print the table of saved results instead of running")
    p.add_argument("--seeds", type=int, default=20, help="calibration seeds 0 .. N-1")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--views", type=int, default=20)
    p.add_argument("--depths", type=float, nargs=2, default=[0.6, 1.2], metavar=("MIN", "MAX"))
    p.add_argument("--max-tilt", type=float, default=15.0)
    p.add_argument("--cal-sensing", choices=["analytic", "rendered"], default="rendered")
    p.add_argument("--noise", type=float, default=0.0, help="pixel noise of the calibration (added, if rendered)")
    p.add_argument("--features", nargs="+", default=["corrected", "points"])
    p.add_argument("--rendered-seeds", type=int, default=0, help="run the rendered loop for the first K seeds")
    p.add_argument("--duration", type=float, default=DURATION_S)
    p.add_argument("--gain", type=float, default=GAIN)
    p.add_argument("--json", help="also write the rows as JSON")
    p.add_argument("--quick", action="store_true", help="2 seeds, 6 analytic views, analytic loop, 5 s runs")
    a = p.parse_args(argv)
    if a.from_json:
        print(markdown(json.load(open(a.from_json))))
        return 0
    if a.quick:
        a.seeds, a.views, a.cal_sensing, a.noise, a.rendered_seeds, a.duration = 2, 6, "analytic", 0.3, 0, 5.0
    plan = ViewPlan(a.views, (a.depths[0], a.depths[1]), a.max_tilt).validate()
    t0 = time.perf_counter()
    rows = []
    for seed in range(a.first_seed, a.first_seed + a.seeds):
        rows.append(one_seed(seed, plan, a, seed - a.first_seed < a.rendered_seeds))
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    result = {
        "scenario": SCENARIO,
        "plan": {"views": a.views, "depths": list(a.depths), "max_tilt_deg": a.max_tilt},
        "cal_sensing": a.cal_sensing,
        "noise_px": a.noise,
        "features": list(a.features),
        "duration_s": a.duration,
        "gain": a.gain,
        "rows": rows,
    }
    print(markdown(result))
    n = sum(len(r["runs"]) for r in rows)
    print(
        f"\n{n} servo runs of {a.duration:g} s and {len(rows)} calibrations in {wall:.1f} s wall: {n / wall:.3g} runs/s"
    )
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(result, fh, indent=1, allow_nan=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
