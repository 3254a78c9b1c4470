"""Time of one stability query (build the diagram, convert to AutoDiffXd, Linearize) per feature set and plant.

Run: ``PYTHONPATH=. python benchmarks/bench_stability.py [--repeat 5] [--quick]``. Prints the median and best of
``--repeat`` queries of the ``misaligned`` sensor errors for every feature set, on the free camera and on the
kinematic arm, with the eigenvalues sigma, queries per second and the arm / camera ratio of the best times
(same run). ``--quick``: best of 2 (a few seconds).
Not a test: the numbers depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import statistics
import time

from ptp_drake.arm.stability import arm_linearized_sigma
from ptp_drake.features import FEATURE_SETS
from ptp_drake.stability import StabilityConfig, linearized_sigma


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="queries per feature set and plant (default 5)")
    ap.add_argument("--quick", action="store_true", help="best of 2")
    args = ap.parse_args(argv)
    repeats = 2 if args.quick else args.repeat
    for fs in FEATURE_SETS:
        cfg = StabilityConfig(features=fs, translation=(0.04, 0.10, 0.09), rotation_deg=(-15.0, 9.0, 12.0))
        best = {}
        for plant, query in (("camera", linearized_sigma), ("arm", arm_linearized_sigma)):
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                out = query(cfg)
                times.append(time.perf_counter() - t0)
            best[plant] = min(times)
            sig = ", ".join(f"{z.real:.4f}{z.imag:+.4f}i" for z in out.sigma)
            print(
                f"{fs:20s} {plant:7s} median {1e3 * statistics.median(times):6.1f} ms  best {1e3 * best[plant]:6.1f} ms  "
                f"{1 / best[plant]:6.1f} queries/s  sigma {sig}"
            )
        print(f"{fs:20s} arm / camera (best) = {best['arm'] / best['camera']:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
