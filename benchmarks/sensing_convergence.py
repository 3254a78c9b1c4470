"""Rendered loop vs analytic loop: convergence and max |e_rendered(t) - e_analytic(t)|.

For corrected, area-angles and plane (constant law), free camera, 30 s, under ``ideal``, ``coarse``,
``large-misalignment`` (6 cm, 7 deg: the largest misalignment of the built-in scenarios, inside this
camera's image) and the Section 5.1.2 misalignment scaled to 5 % (the image admits at most 5.4 % of it
with a 10 px margin: at full size the desired spot 1 is at v = 981 px in a 582 px image). The analytic
run is noise-free; the rendered run has the default image noise. Prints one row per run, and with
``--arm`` the same on the kinematic arm for ``coarse``.

    PYTHONPATH=. python benchmarks/sensing_convergence.py [--arm] [--duration 30]
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np

from ptp_drake.scenarios import load_scenario
from ptp_drake.sensing.accuracy import study_scenarios
from ptp_drake.simulate import simulate


def compare(sc, features: str, plant: str = "camera") -> dict:
    """One rendered run and its noise-free analytic twin."""
    a_sc = copy.deepcopy(sc)
    a_sc.pixel_noise_std = 0.0
    a = simulate(a_sc, features, "constant", plant=plant)
    t0 = time.perf_counter()
    r = simulate(copy.deepcopy(sc), features, "constant", plant=plant, sensing="rendered")
    wall = time.perf_counter() - t0
    n = min(len(a.e), len(r.e))
    de = np.abs(r.e[:n] - a.e[:n])
    ratio = lambda res: float(np.linalg.norm(res.e[-1]) / np.linalg.norm(res.e[0]))  # noqa: E731
    return {
        "scenario": sc.name,
        "features": features,
        "plant": plant,
        "rendered": r.reason,
        "analytic": a.reason,
        "ratio_rendered": ratio(r),
        "ratio_analytic": ratio(a),
        "max_abs_de": float(de.max()),
        "max_rel_de": float(de.max() / np.linalg.norm(a.e[0])),
        "det_rms_px": r.extra["detection_rms_px"],
        "det_max_px": r.extra["detection_max_px"],
        "lost_frames": r.extra["lost_frames"],
        "x_real_time": r.sim_time_s / wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arm", action="store_true", help="also the kinematic arm under coarse")
    ap.add_argument("--duration", type=float, default=30.0)
    args = ap.parse_args()
    rows = []
    runs = [(sc, f, "camera") for sc in study_scenarios() for f in ("corrected", "area-angles", "plane")]
    if args.arm:
        runs += [(load_scenario("coarse"), f, "arm") for f in ("corrected", "area-angles", "plane")]
    print(
        "scenario | features | plant | rendered | analytic | |e(T)|/|e(0)| rendered / analytic | max|de| "
        "(rel. to |e(0)|) | detection rms / max px | lost frames | x real time"
    )
    for sc, f, plant in runs:
        sc.duration = args.duration
        row = compare(sc, f, plant)
        rows.append(row)
        print(
            f"{row['scenario']} | {f} | {plant} | {row['rendered']} | {row['analytic']} | "
            f"{row['ratio_rendered']:.4f} / {row['ratio_analytic']:.4f} | {row['max_abs_de']:.4f} "
            f"({row['max_rel_de']:.2e}) | {row['det_rms_px']:.3f} / {row['det_max_px']:.3f} | {row['lost_frames']} | "
            f"{row['x_real_time']:.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
