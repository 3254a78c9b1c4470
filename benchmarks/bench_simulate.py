"""Real-time factor of the default 30 s simulation (and of every feature set), for both sampled camera models.

``discrete``: DiscreteFreeCameraPlant + feedthrough controller (simulate(..., discrete_camera=True));
``mixed``: continuous FreeCameraPlant (RK3, default accuracy) + zero-order-hold controller
(discrete_camera=False). The default of simulate() is the discrete one (diagrams.DISCRETE_CAMERA_DEFAULT;
docs/sampled.md).

Run: ``PYTHONPATH=. python benchmarks/bench_simulate.py [--camera discrete|mixed|both] [--repeat 3] [--quick]``.
Prints one row per scenario (ideal, misaligned), feature set, law and camera model: simulated and wall time
(best of ``--repeat``, building included) and the real-time factor; with both models, max |e_mixed -
e_discrete| / max |e| and the mixed / discrete wall-time ratio; then the totals per model. ``--quick``: the
ideal scenario, corrected and points, constant law, best of 1 (a few seconds).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ptp_drake.config import load_scenario
from ptp_drake.features import FEATURE_SETS
from ptp_drake.simulate import simulate


def best_run(scenario: str, features: str, law: str, cam: str, repeat: int):
    """(result, best wall s) of ``repeat`` simulations."""
    best, r = float("inf"), None
    for _ in range(repeat):
        r = simulate(load_scenario(scenario), features, law, discrete_camera=(cam == "discrete"))
        best = min(best, r.wall_time_s)
    return r, best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--camera", choices=("discrete", "mixed", "both"), default="both")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="ideal, corrected and points, constant, best of 1")
    args = ap.parse_args(argv)
    cameras = ("mixed", "discrete") if args.camera == "both" else (args.camera,)
    if args.quick:
        scenarios, feature_sets, laws, repeat = ("ideal",), ("corrected", "points"), ("constant",), 1
    else:
        scenarios, feature_sets, laws, repeat = (
            ("ideal", "misaligned"),
            FEATURE_SETS,
            ("constant", "current"),
            args.repeat,
        )
    total = {c: [0.0, 0.0] for c in cameras}
    for scenario in scenarios:
        for features in feature_sets:
            for law in laws:
                runs = {}
                for cam in cameras:
                    r, best = best_run(scenario, features, law, cam, repeat)
                    runs[cam] = (r, best)
                    total[cam][0] += r.sim_time_s
                    total[cam][1] += best
                    print(
                        f"{scenario:10s} {features:19s} {law:8s} {cam:8s} sim {r.sim_time_s:5.2f} s  "
                        f"wall {best:6.3f} s  real-time factor {r.sim_time_s / best:7.1f}x  ({r.reason})"
                    )
                if len(runs) == 2:
                    (a, wa), (b, wb) = runs["mixed"], runs["discrete"]
                    n = min(len(a.e), len(b.e))
                    print(
                        f"{'':39s} max |e_mixed - e_discrete| / max |e| = "
                        f"{np.abs(a.e[:n] - b.e[:n]).max() / np.abs(a.e[:n]).max():.2e}, "
                        f"wall mixed / discrete = {wa / wb:.2f}x"
                    )
    for cam, (sim, wall) in total.items():
        print(f"all runs {cam:8s}: sim {sim:.0f} s, wall {wall:.2f} s, real-time factor {sim / wall:.1f}x")
    return 0


if __name__ == "__main__":
    t0 = time.perf_counter()
    code = main()
    print(f"total {time.perf_counter() - t0:.1f} s")
    raise SystemExit(code)
