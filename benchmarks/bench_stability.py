"""Time of one stability query (build the diagram, convert to AutoDiffXd, Linearize) per feature set and plant.

Run: ``python benchmarks/bench_stability.py``. Prints the median and best of 5 queries of the
``misaligned`` sensor errors for every feature set, on the free camera and on the kinematic arm.
Not a test: the numbers depend on the machine and its load.
"""

from __future__ import annotations

import statistics
import time

from ptp_drake.arm.stability import arm_linearized_sigma
from ptp_drake.features import FEATURE_SETS
from ptp_drake.stability import StabilityConfig, linearized_sigma


def main(repeats: int = 5) -> None:
    print(f"{'features':20s} {'plant':7s} {'median ms':>10s} {'best ms':>8s}  sigma")
    for fs in FEATURE_SETS:
        cfg = StabilityConfig(features=fs, translation=(0.04, 0.10, 0.09), rotation_deg=(-15.0, 9.0, 12.0))
        for plant, query in (("camera", linearized_sigma), ("arm", arm_linearized_sigma)):
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                out = query(cfg)
                times.append(time.perf_counter() - t0)
            sig = ", ".join(f"{z.real:.4f}{z.imag:+.4f}i" for z in out.sigma)
            print(f"{fs:20s} {plant:7s} {1e3 * statistics.median(times):10.1f} {1e3 * min(times):8.1f}  {sig}")


if __name__ == "__main__":
    main()
