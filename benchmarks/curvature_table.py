"""The curvature table: local stability and the settled pose on spheres and cylinders, per feature set and law.

Run: ``PYTHONPATH=. python benchmarks/curvature_table.py [--quick] [--json FILE]``. For each feature set, law,
surface family (sphere, cylinder along y or x, convex or concave) and radius (0.3 .. 5 m): Linearize's verdict at
the curved equilibrium (S stable, U unstable, - no equilibrium) with the equilibrium's depth error (axis distance -
Z*, mm) and, above 0.005 deg, its normal error; ``!`` where a run from near the goal (``--duration``, 60 s) disagrees. Prints the
Markdown table (docs/surfaces.md), the number of rows, the disagreements and the rows per second.
``--quick``: the corrected features, constant law, spheres, R = 0.5 and 2 m (a few seconds).
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import json
import sys
import time

from ptp_drake.features import feature_names
from ptp_drake.stability.curvature import FAMILIES, RADII, curvature_markdown, curvature_table


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="corrected/constant, spheres, R = 0.5 and 2 m")
    ap.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    ap.add_argument("--features", nargs="+", default=list(feature_names()), help="the feature sets (default: all)")
    ap.add_argument("--laws", nargs="+", default=["constant", "current"], help="the laws (default: both)")
    ap.add_argument("--families", nargs="+", default=list(FAMILIES), choices=list(FAMILIES), help="surface families")
    ap.add_argument("--radii", nargs="+", type=float, default=list(RADII), help="the radii (m)")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated time of each run (s)")
    args = ap.parse_args(argv)
    features, laws, families, radii = args.features, args.laws, args.families, args.radii
    if args.quick:
        features, laws, families, radii = ["corrected"], ["constant"], ["sphere", "sphere, concave"], (0.5, 2.0)
    t0 = time.perf_counter()

    def progress(r):
        print(f"  {r.features} / {r.law} / {r.family} / R = {r.radius:g}: {r.linearized_stable} {r.simulated_stable}",
              file=sys.stderr, flush=True)  # fmt: skip

    rows = curvature_table(features, laws, families, radii, on_row=progress, duration=args.duration)
    wall = time.perf_counter() - t0
    print(curvature_markdown(rows))
    bad = [r for r in rows if not r.agree]
    print(f"\n{len(rows)} rows, {len(bad)} where Linearize and the run disagree; {len(rows) / wall:.2f} rows/s")
    for r in bad:
        print(f"  disagree: {r.features} / {r.law} / {r.family} / R = {r.radius:g} m: linearize {r.linearized_stable},"
              f" run {r.simulated_stable} ({r.reason}) {r.note}")  # fmt: skip
    if args.json:
        with open(args.json, "w") as f:
            json.dump([{**dc.asdict(r), "sigma": None if r.sigma is None else [str(z) for z in r.sigma]} for r in rows],
                      f, indent=1)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
