"""Real-time factor of the default 30 s simulation (and of every feature set), for both sampled camera models.

``discrete``: DiscreteFreeCameraPlant + feedthrough controller (simulate(..., discrete_camera=True));
``mixed``: continuous FreeCameraPlant (RK3, default accuracy) + zero-order-hold controller
(discrete_camera=False). The default of simulate() is the discrete one (diagrams.DISCRETE_CAMERA_DEFAULT;
docs/sampled.md).

Run: python benchmarks/bench_simulate.py [--camera discrete|mixed|both] [--repeat 3]
"""

import argparse
import time

import numpy as np

from ptp_drake.config import load_scenario
from ptp_drake.features import FEATURE_SETS
from ptp_drake.simulate import simulate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--camera", choices=("discrete", "mixed", "both"), default="both")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cameras = ("mixed", "discrete") if args.camera == "both" else (args.camera,)
    total = {c: [0.0, 0.0] for c in cameras}
    for scenario in ("ideal", "misaligned"):
        for features in FEATURE_SETS:
            for law in ("constant", "current"):
                runs = {}
                for cam in cameras:
                    best = float("inf")
                    for _ in range(args.repeat):
                        r = simulate(load_scenario(scenario), features, law, discrete_camera=(cam == "discrete"))
                        best = min(best, r.wall_time_s)
                    runs[cam] = r
                    total[cam][0] += r.sim_time_s
                    total[cam][1] += best
                    print(
                        f"{scenario:10s} {features:19s} {law:8s} {cam:8s} sim {r.sim_time_s:5.2f} s  "
                        f"wall {best:6.3f} s  real-time factor {r.sim_time_s / best:7.1f}x  ({r.reason})"
                    )
                if len(runs) == 2:
                    a, b = runs["mixed"].e, runs["discrete"].e
                    n = min(len(a), len(b))
                    print(
                        f"{'':39s} max |e_mixed - e_discrete| / max |e| = "
                        f"{np.abs(a[:n] - b[:n]).max() / np.abs(a[:n]).max():.2e}"
                    )
    for cam, (sim, wall) in total.items():
        print(f"all runs {cam:8s}: sim {sim:.0f} s, wall {wall:.2f} s, real-time factor {sim / wall:.1f}x")


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"total {time.perf_counter() - t0:.1f} s")
