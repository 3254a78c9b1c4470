"""The layout designer's search speed: a differential-evolution search of ``--budget`` evaluations on the batched
route (``ptp-drake design`` without the Drake verification), in this process or on a LocalCluster.

The tolerances are the paper's misalignment box (the ``large-misalignment`` scenario's errors as half-widths:
6 / 0.4 / 1 cm, 1 / 1 / 7 deg, 0.5 deg per laser, 3 % on the focal lengths, 1 % on the principal point), 0.5 px
noise, tilt +-20 deg, ``--runs`` runs per evaluation, features ``points``, constant law, four-laser rings
(radius, aspect, rotation, slant searched). Prints the wall time, the evaluations per second and the runs per
second (runs x evaluations / wall), this process's CPU time and the evaluations' own time (summed over the
workers: on a shared machine the wall time grows with the load, these less), and the best layout.

Run: ``PYTHONPATH=. python benchmarks/design_search.py [--budget 200] [--runs 200] [--workers 0] [--quick]``.
``--quick``: 6 evaluations of 10 runs (a few seconds).
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from ptp_drake.design.run import run_design
from ptp_drake.design.tolerances import DesignBounds, Tolerances

PAPER_BOX = dict(
    translation=[0.06, 0.004, 0.01], rpy_deg=[1.0, 1.0, 7.0], direction_deg=0.5, intrinsics=[0.03, 0.03, 0.01, 0.01]
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, default=200, help="evaluations of the search")
    ap.add_argument("--runs", type=int, default=200, help="runs per evaluation")
    ap.add_argument("--workers", type=int, default=0, help="LocalCluster workers (0: in this process)")
    ap.add_argument("--features", default="points")
    ap.add_argument("--quick", action="store_true", help="6 evaluations of 10 runs")
    args = ap.parse_args()
    budget, runs = (6, 10) if args.quick else (args.budget, args.runs)
    bounds = DesignBounds(n_lasers=[4, 4], central=[0, 0])
    tol = Tolerances(features=args.features, noise=0.5, max_tilt=20.0, runs=runs, seed=0, bounds=bounds, **PAPER_BOX)
    out = Path(tempfile.mkdtemp(prefix="design_search_"))
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        s = run_design(tol.validate(), "success", out, budget, args.workers, None, verify_drake=False)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        compute = sum(r["compute_s"] for r in json.loads((out / "ranking.json").read_text()))
    finally:
        shutil.rmtree(out, ignore_errors=True)
    n = s["new_evaluations"]
    print(f"design search: budget {budget}, {n} evaluations of {runs} runs, workers {args.workers}")
    print(f"wall time {wall:.2f} s (search {s['search_wall_s']:.2f} s): {n / wall:.3g} evaluations/s, "
          f"{n * runs / wall:.4g} runs/s")  # fmt: skip
    print(f"CPU time of this process {cpu:.2f} s; the evaluations' own wall time {compute:.2f} s "
          f"({n / compute:.3g} evaluations/s of evaluation time)")  # fmt: skip
    b = s["best"]
    print(f"best {b['params']}: success {100 * b['success_rate']:.1f} % of {b['runs']} runs (batched route)")


if __name__ == "__main__":
    main()
