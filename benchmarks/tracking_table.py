"""The tables of docs/tracking.md: the steady lag of a moving plane against its closed form, with and without the
feedforward, for every feature set; and the largest stable gain of each law under latency. Prints Markdown.

    PYTHONPATH=. python benchmarks/tracking_table.py [--duration 60] [--feedforward none kalman integral]
        [--latencies 0 2 5] [--quick]

Lag table: the paper's gain lambda = 0.12, T = 40 ms, ideal sensor, each run started parallel 2 cm farther than Z*
and simulated for ``--duration`` s (tracking.lag_table): the closed form (exact steady depth, or omega / lambda
for the rotation), the measured lag at the end and their ratio. Gain table: misaligned sensor, the largest stable
lambda (1/s) of the polynomial route (tracking.max_stable_gain_mode) from sigma of Drake's linearization.
``--quick``: corrected and points, 1 mm/s and the rotation, 10 s at lambda = 0.5, N = 0 and 2 (a few seconds).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ptp_drake.config import load_scenario
from ptp_drake.config.run import RunConfig
from ptp_drake.features import feature_names
from ptp_drake.tracking import TABLE_MOTIONS, lag_table, linearized_tracking, max_stable_gain_mode

T = 0.04


def format_lag_table(rows) -> str:
    """| motion | features | closed form | <feedforward>: measured (measured / closed) ... |, one row per motion and set."""
    ffs = list(dict.fromkeys(r[2] for r in rows))
    lines = [
        "| motion | features | closed form | " + " | ".join(f"`{ff}`" for ff in ffs) + " |",
        "|" + "---|" * (3 + len(ffs)),
    ]
    cells: dict = {}
    for label, fs, ff, closed, got, ratio, _reason in rows:
        cells.setdefault((label, fs, closed), {})[ff] = f"{got:.3g} ({abs(ratio):.3g}x)"
    for (label, fs, closed), by_ff in cells.items():
        unit = "deg" if "deg" in label else "mm"
        lines.append(f"| {label} | {fs} | {closed:.4g} {unit} | " + " | ".join(by_ff[ff] for ff in ffs) + " |")
    return "\n".join(lines)


def sigma_misaligned(features: str) -> np.ndarray:
    """sigma of M at the goal (misaligned, noise-free) from Drake's linearization of the sampled loop."""
    sc = load_scenario("misaligned")
    sc.pixel_noise_std, sc.gain = 0.0, 0.5
    ev = linearized_tracking(RunConfig(scenario=sc, features=features))
    return (1.0 - ev[np.abs(ev - 1.0) > 1e-7]) / (sc.gain * T)


def gain_table(feature_sets, feedforwards, latencies) -> str:
    """| features | feedforward | N = ... |: the largest stable lambda (1/s), misaligned sensor, T = 40 ms."""
    lines = [
        "| features | feedforward | " + " | ".join(f"N = {n}" for n in latencies) + " |",
        "|" + "---|" * (len(latencies) + 2),
    ]
    for fs in feature_sets:
        sigma = sigma_misaligned(fs)
        for ff in feedforwards:
            g = [max_stable_gain_mode(sigma, T, n, ff) for n in latencies]
            lines.append(f"| {fs} | {ff} | " + " | ".join(f"{v:.3g}" if v > 1e-6 else "unstable" for v in g) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print both tables (and the end reasons of the lag runs), then the wall time and the runs per second."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="simulated time of each lag run (s)")
    ap.add_argument("--feedforward", nargs="+", default=["none", "kalman", "integral"])
    ap.add_argument("--latencies", type=int, nargs="+", default=[0, 2, 5])
    ap.add_argument("--quick", action="store_true", help="a small table in a few seconds")
    args = ap.parse_args(argv)
    features = feature_names()
    motions, duration, latencies = TABLE_MOTIONS, args.duration, args.latencies
    if args.quick:
        features, motions, duration, latencies = ["corrected", "points"], TABLE_MOTIONS[::3], 10.0, [0, 2]
    t0 = time.perf_counter()
    gain = 0.5 if args.quick else None  # the paper's gain needs a minute to settle; lambda = 0.5 in 10 s
    rows = lag_table(features, tuple(args.feedforward), duration, motions, gain=gain)
    wall = time.perf_counter() - t0
    print(format_lag_table(rows))
    print()
    reasons: dict = {}
    for label, _, ff, *_rest, reason in rows:
        reasons.setdefault((label, ff), set()).add(reason)
    print("end reasons: " + "; ".join(f"{k[0]} {k[1]}: {', '.join(sorted(v))}" for k, v in reasons.items()))
    print()
    t1 = time.perf_counter()
    print(gain_table(features, args.feedforward, latencies))
    print()
    print(
        f"lag runs: {len(rows)} in {wall:.1f} s ({len(rows) / wall:.3g} runs/s); gain table {time.perf_counter() - t1:.1f} s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
