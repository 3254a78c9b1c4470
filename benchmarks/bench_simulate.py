"""Real-time factor of the default 30 s simulation (and of every feature set).

Run: python benchmarks/bench_simulate.py
"""
import time

from ptp_drake.features import FEATURE_SETS
from ptp_drake.scenarios import load_scenario
from ptp_drake.simulate import simulate


def main() -> None:
    for scenario in ("ideal", "misaligned"):
        for features in FEATURE_SETS:
            for law in ("constant", "current"):
                best = float("inf")
                for _ in range(3):
                    r = simulate(load_scenario(scenario), features, law)
                    best = min(best, r.wall_time_s)
                print(f"{scenario:10s} {features:19s} {law:8s} sim {r.sim_time_s:5.2f} s  wall {best:6.3f} s  "
                      f"real-time factor {r.sim_time_s / best:7.1f}x  ({r.reason})")


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"total {time.perf_counter() - t0:.1f} s")
