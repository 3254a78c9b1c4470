"""Real-time factor of a 30 s servo run on the 6-DOF arm in each mode (building included).

Run: python benchmarks/bench_arm.py
"""

import time

from ptp_drake.config import load_scenario
from ptp_drake.simulate import simulate


def main() -> None:
    for mode in ("kinematic", "dynamic"):
        for scenario, features in (("ideal", "corrected"), ("coarse", "corrected"), ("coarse", "points")):
            best = float("inf")
            for _ in range(3 if mode == "kinematic" else 1):
                r = simulate(load_scenario(scenario), features, "constant", plant="arm", arm_mode=mode)
                best = min(best, r.wall_time_s)
            print(
                f"{mode:9s} {scenario:8s} {features:10s} constant  sim {r.sim_time_s:5.2f} s  wall {best:6.3f} s  "
                f"real-time factor {r.sim_time_s / best:7.1f}x  ({r.reason})"
            )
    r = simulate(load_scenario("ideal"), "corrected", "constant")
    print(
        f"camera    ideal    corrected  constant  sim {r.sim_time_s:5.2f} s  wall {r.wall_time_s:6.3f} s  "
        f"real-time factor {r.sim_time_s / r.wall_time_s:7.1f}x  (free camera, for reference)"
    )


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"total {time.perf_counter() - t0:.1f} s")
