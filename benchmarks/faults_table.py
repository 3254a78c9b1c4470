"""The README's fault tables: the largest stable gain against the latency, and the success rate against the
drop rate, for every feature set (misaligned sensor, T = 40 ms). Prints Markdown; not a timed test.

    python benchmarks/faults_table.py [--seeds 10] [--latency 2] [--rates 0 0.2 0.4 0.6 0.8]
"""

from __future__ import annotations

import argparse
import time

from ptp_drake.config import load_scenario
from ptp_drake.faults.stability import linearized_sampled_latency
from ptp_drake.features import FEATURE_SETS
from ptp_drake.simulate import simulate
from ptp_drake.stability import StabilityConfig

MISALIGNED = dict(translation=(0.04, 0.10, 0.09), rotation_deg=(-15.0, 9.0, 12.0))


def gain_table(period: float, latencies) -> str:
    """| features | N = 0 | ... |: the largest stable lambda (1/s) of the linearized sampled loop (both laws
    linearize to the same loop at the goal: checked, one row per feature set)."""
    head = "| features | " + " | ".join(f"N = {n}" for n in latencies) + " |"
    lines = [head, "|" + "---|" * (len(latencies) + 1)]
    for name in FEATURE_SETS:
        rows = []
        for law in ("constant", "current"):
            cfg = StabilityConfig(features=name, law=law, period=period, **MISALIGNED)
            rows.append([linearized_sampled_latency(cfg, n).max_stable_gain for n in latencies])
        assert max(abs(a - b) / a for a, b in zip(*rows)) < 1e-6, (name, rows)
        lines.append(f"| {name} | " + " | ".join(f"{g:.2f}" for g in rows[0]) + " |")
    return "\n".join(lines)


def success_table(rates, seeds: int, latency: int, law: str, gain: float) -> str:
    """| features | P = ... |: converged runs out of ``seeds`` (misaligned, 30 s, at ``gain``)."""
    head = "| features | " + " | ".join(f"P = {p:g}" for p in rates) + " |"
    lines = [head, "|" + "---|" * (len(rates) + 1)]
    for name in FEATURE_SETS:
        cells = []
        for p in rates:
            ok = 0
            for seed in range(seeds):
                sc = load_scenario("misaligned")
                sc.seed, sc.gain, sc.faults.latency_frames, sc.faults.drop_rate = seed, gain, latency, p
                ok += simulate(sc, name, law).converged
            cells.append(f"{ok}/{seeds}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    """Print both tables and the wall time."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--latency", type=int, default=2)
    ap.add_argument("--law", default="constant")
    ap.add_argument("--rates", type=float, nargs="+", default=[0.0, 0.2, 0.4, 0.6, 0.8])
    ap.add_argument("--gains", type=float, nargs="+", default=[0.12, 4.0, 8.0])
    args = ap.parse_args()
    t0 = time.perf_counter()
    print("Largest stable gain (1/s), misaligned sensor, T = 40 ms, N frames of latency:\n")
    print(gain_table(0.04, [0, 1, 2, 3]))
    for gain in args.gains:
        print(
            f"\nConverged runs, misaligned, {args.law} law, lambda = {gain:g}, latency {args.latency}, drop rate P:\n"
        )
        print(success_table(args.rates, args.seeds, args.latency, args.law, gain))
    print(f"\n({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
