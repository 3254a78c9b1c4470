"""Throughput of the vectorized direct route (``direct_sigma_batch``) per feature set, for stability maps.

Run: ``PYTHONPATH=. python benchmarks/bench_maps.py [--n 10000] [--repeat 3] [--quick]``. Prints, per feature
set, configurations per second (best of ``--repeat``) for N random sensors (|t_x,y| <= 3 L, rotations within
+-30 deg about every axis), seconds per 10,000 and the number without an equilibrium, then the ratio of each
feature set's throughput to the first one's (same run). ``--quick``: N = 200, best of 2 (a few seconds).
Not a test: the numbers depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ptp_drake.features import FEATURE_SETS
from ptp_drake.stability import direct_sigma_batch


def configurations(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(t (n, 3) m, rotations (n, 3) deg) of n random sensors, seed 1."""
    rng = np.random.default_rng(1)
    L = 0.15
    t = np.column_stack([rng.uniform(-3 * L, 3 * L, (n, 2)), np.zeros(n)])
    return t, rng.uniform(-30, 30, (n, 3))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10000, help="configurations per feature set (default 10000)")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many (default 3)")
    ap.add_argument("--quick", action="store_true", help="N = 200, best of 2")
    args = ap.parse_args(argv)
    n, repeat = (200, 2) if args.quick else (args.n, args.repeat)
    t, r = configurations(n)
    print(f"{n} configurations, best of {repeat}")
    rates = {}
    for fs in FEATURE_SETS:
        best = np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            out = direct_sigma_batch(fs, t, r)
            best = min(best, time.perf_counter() - t0)
        rates[fs] = n / best
        print(
            f"{fs:20s} {rates[fs]:10.0f} configs/s  {1e4 * best / n:8.3f} s per 10k  "
            f"{len(out.errors):6d} without equilibrium  {int(out.stable.sum()):6d} stable"
        )
    first = next(iter(FEATURE_SETS))
    for fs, rate in rates.items():
        print(f"{fs:20s} throughput / {first} = {rate / rates[first]:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
