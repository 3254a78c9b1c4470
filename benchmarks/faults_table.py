"""The fault tables of docs/reliability.md: the largest stable gain against the latency, and the success rate against the
drop rate, for every feature set (misaligned sensor, T = 40 ms). Prints Markdown; not a timed test.

    PYTHONPATH=. python benchmarks/faults_table.py [--seeds 10] [--latency 2] [--rates 0 0.2 0.4 0.6 0.8]
        [--gains 0.12 4 8] [--law constant] [--quick]

Prints the gain table (N = 0..3 frames of latency), one success table per gain (converged runs out of
``--seeds`` at each drop rate P), then the wall time and simulations per second. ``--quick``: corrected and
points only, N = 0 and 1, 2 seeds, P = 0 and 0.4, lambda = 4 (a few seconds).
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


def gain_table(period: float, latencies, feature_sets) -> str:
    """| features | N = 0 | ... |: the largest stable lambda (1/s) of the linearized sampled loop (both laws
    linearize to the same loop at the goal: checked, one row per feature set)."""
    head = "| features | " + " | ".join(f"N = {n}" for n in latencies) + " |"
    lines = [head, "|" + "---|" * (len(latencies) + 1)]
    for name in feature_sets:
        rows = []
        for law in ("constant", "current"):
            cfg = StabilityConfig(features=name, law=law, period=period, **MISALIGNED)
            rows.append([linearized_sampled_latency(cfg, n).max_stable_gain for n in latencies])
        assert max(abs(a - b) / a for a, b in zip(*rows)) < 1e-6, (name, rows)
        lines.append(f"| {name} | " + " | ".join(f"{g:.2f}" for g in rows[0]) + " |")
    return "\n".join(lines)


def success_table(rates, seeds: int, latency: int, law: str, gain: float, feature_sets) -> str:
    """| features | P = ... |: converged runs out of ``seeds`` (misaligned, 30 s, at ``gain``)."""
    head = "| features | " + " | ".join(f"P = {p:g}" for p in rates) + " |"
    lines = [head, "|" + "---|" * (len(rates) + 1)]
    for name in feature_sets:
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


def main(argv: list[str] | None = None) -> int:
    """Print both tables, the wall time and the simulations per second."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--latency", type=int, default=2)
    ap.add_argument("--law", default="constant")
    ap.add_argument("--rates", type=float, nargs="+", default=[0.0, 0.2, 0.4, 0.6, 0.8])
    ap.add_argument("--gains", type=float, nargs="+", default=[0.12, 4.0, 8.0])
    ap.add_argument("--quick", action="store_true", help="corrected and points, N = 0 1, 2 seeds, P = 0 0.4, lambda 4")
    args = ap.parse_args(argv)
    feature_sets, latencies = list(FEATURE_SETS), [0, 1, 2, 3]
    if args.quick:
        feature_sets, latencies, args.seeds, args.rates, args.gains = (
            ["corrected", "points"],
            [0, 1],
            2,
            [0.0, 0.4],
            [4.0],
        )
    t0 = time.perf_counter()
    print("Largest stable gain (1/s), misaligned sensor, T = 40 ms, N frames of latency:\n")
    print(gain_table(0.04, latencies, feature_sets))
    for gain in args.gains:
        print(
            f"\nConverged runs, misaligned, {args.law} law, lambda = {gain:g}, latency {args.latency}, drop rate P:\n"
        )
        print(success_table(args.rates, args.seeds, args.latency, args.law, gain, feature_sets))
    wall = time.perf_counter() - t0
    n = len(feature_sets) * len(args.rates) * args.seeds * len(args.gains)
    print(f"\n({wall:.1f} s wall; {n} simulations, {n / wall:.1f} simulations/s including the gain table)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
