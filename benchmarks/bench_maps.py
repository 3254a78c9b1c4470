"""Throughput of the vectorized direct route (``direct_sigma_batch``) per feature set, for stability maps.

Run: ``python benchmarks/bench_maps.py [N]`` (default N = 10000). Prints configurations per second,
best of 3, for N random sensors (|t_x,y| <= 3 L, rotations within +-30 deg about every axis).
Not a test: the numbers depend on the machine and its load.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from ptp_drake.features import FEATURE_SETS
from ptp_drake.stability import direct_sigma_batch


def main(N: int = 10000) -> None:
    rng = np.random.default_rng(1)
    L = 0.15
    t = np.column_stack([rng.uniform(-3 * L, 3 * L, (N, 2)), np.zeros(N)])
    r = rng.uniform(-30, 30, (N, 3))
    print(f"{'features':20s} {'configs/s':>10s} {'s per 10k':>10s} {'no equilibrium':>15s}")
    for fs in FEATURE_SETS:
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            out = direct_sigma_batch(fs, t, r)
            best = min(best, time.perf_counter() - t0)
        print(f"{fs:20s} {N / best:10.0f} {1e4 * best / N:10.2f} {len(out['errors']):15d}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 10000)
