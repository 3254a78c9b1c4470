"""Real-time factor of a 30 s servo run on the 6-DOF arm in each mode (building included).

Run: ``PYTHONPATH=. python benchmarks/bench_arm.py [--quick]``. Prints, for the kinematic and the dynamic arm
and the (ideal, corrected), (coarse, corrected) and (coarse, points) runs of the constant law, simulated and
wall time (best of 3 kinematic, 1 dynamic) and the real-time factor, then the free camera's run for reference
and each arm mode's wall-time ratio to it (same run). ``--quick``: (ideal, corrected) only, 2 s simulated,
best of 1 (a few seconds).
"""

from __future__ import annotations

import argparse
import time

from ptp_drake.config import load_scenario
from ptp_drake.simulate import simulate


def run(scenario: str, features: str, duration: float | None, **kw):
    """One constant-law simulation of ``scenario`` (``duration`` s if given)."""
    sc = load_scenario(scenario)
    if duration is not None:
        sc.duration = duration
    return simulate(sc, features, "constant", **kw)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="ideal/corrected only, 2 s simulated, best of 1")
    args = ap.parse_args(argv)
    cases = [("ideal", "corrected"), ("coarse", "corrected"), ("coarse", "points")]
    duration = None
    if args.quick:
        cases, duration = cases[:1], 2.0
    first_wall = {}
    for mode in ("kinematic", "dynamic"):
        for scenario, features in cases:
            best = float("inf")
            for _ in range(3 if mode == "kinematic" and not args.quick else 1):
                r = run(scenario, features, duration, plant="arm", arm_mode=mode)
                best = min(best, r.wall_time_s)
            first_wall.setdefault(mode, best)
            print(
                f"{mode:9s} {scenario:8s} {features:10s} constant  sim {r.sim_time_s:5.2f} s  wall {best:6.3f} s  "
                f"real-time factor {r.sim_time_s / best:7.1f}x  ({r.reason})"
            )
    r = run("ideal", "corrected", duration)
    print(
        f"camera    ideal    corrected  constant  sim {r.sim_time_s:5.2f} s  wall {r.wall_time_s:6.3f} s  "
        f"real-time factor {r.sim_time_s / r.wall_time_s:7.1f}x  (free camera, for reference)"
    )
    for mode, wall in first_wall.items():
        print(f"ideal/corrected wall time, {mode} arm / free camera = {wall / r.wall_time_s:.1f}x")
    return 0


if __name__ == "__main__":
    t0 = time.perf_counter()
    code = main()
    print(f"total {time.perf_counter() - t0:.1f} s")
    raise SystemExit(code)
