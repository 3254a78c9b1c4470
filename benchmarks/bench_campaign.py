"""Campaign throughput: the batched route (10,000 runs of 30 s at 40 ms, corrected, constant) on one and two
workers, the Drake route's runs per second beside it, and one run on each route.

The campaign draws the paper's calibration-error magnitudes around the ``misaligned`` sensor (Section 5.1.2):
translation 3 cm, rotation 8 deg, laser directions 0.3 deg, intrinsics 3 %, tilt +-35 deg, distance
0.8-1.3 m, 0.5 px noise. Times include drawing, the Dask tasks and writing the chunk files, runs.csv and
summary.json (no figures); the LocalCluster start-up is included in the wall time of the worker runs.

Run: ``PYTHONPATH=. python benchmarks/bench_campaign.py [--runs 10000] [--drake-runs 40] [--repeat 10]
[--workers 0 1 2] [--skip-workers] [--quick]``. Prints the one-run line (CPU ms per route, the Drake / batched and
Drake / plain-loop ratios, the two routes' final error ratios and their largest difference), then per worker count
(0 = in this process) and route: wall time, runs per second, the converged share and the task compute time.
``--quick``: 40 batched and 2 Drake runs, best of 1, in this process and on a one-worker LocalCluster (the
smallest size that still takes every route; about 10 s, most of it the cluster's start; ``--quick --workers 0``
about 3 s).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from ptp_drake.camera import check_in_image, normalize, project
from ptp_drake.campaign.batched import control_steps, simulate_batch
from ptp_drake.campaign.drake_route import simulate_row
from ptp_drake.campaign.run import run_campaign
from ptp_drake.campaign.spec import CampaignSpec, draw_runs
from ptp_drake.control import ServoLaw
from ptp_drake.diagrams import make_sensor_model
from ptp_drake.geometry import intersect_plane, plane_in_camera
from ptp_drake.poses import D_W, N_W, initial_camera_pose
from ptp_drake.se3 import se3_exp_body

PAPER = dict(
    scenario="misaligned",
    translation_std=0.03,
    rotation_std=8.0,
    direction_std=0.3,
    intrinsics_std=0.03,
    max_tilt=35.0,
    distance=[0.8, 1.3],
    noise=0.5,
    seed=1,
)


def timed_campaign(route: str, runs: int, workers: int) -> tuple[float, float, dict]:
    """(wall s, CPU s of this process, summary group) of one campaign in a temporary directory."""
    spec = CampaignSpec(features=["corrected"], laws=["constant"], runs=runs, route=route, workers=workers, **PAPER)
    out = Path(tempfile.mkdtemp(prefix="bench_campaign_"))
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        summary = run_campaign(spec, out, progress=False, figures=False)
        return time.perf_counter() - t0, time.process_time() - c0, summary["groups"][0]
    finally:
        shutil.rmtree(out, ignore_errors=True)


def plain_loop(sc, features: str) -> np.ndarray:
    """The same run as a plain Python loop over the scalar functions the LeafSystems call (no framework)."""
    sensor = make_sensor_model(sc, features)
    law = ServoLaw(sensor.features, sensor.ctx, "constant", sc.gain)
    X = initial_camera_pose(sc)
    R, p = X.rotation().matrix(), X.translation()
    est = sc.estimated_intrinsics()
    es = []
    for _ in range(control_steps(sc)):
        n, D = plane_in_camera(R, p, N_W, D_W)
        px = project(sc.intrinsics, intersect_plane(n, D, sensor.p_CO, sensor.u_C)).reshape(8)
        check_in_image(sc.intrinsics, px)
        x = normalize(est, px)
        s = sensor.features.value(x, sensor.ctx)
        e = s - sensor.s_star
        es.append(e)
        v = law.twist(x, s, e)
        R, p = se3_exp_body(R, p, v[:3], v[3:], sc.period)
    return np.array(es)


def one_run(repeat: int) -> None:
    """The default run (ideal, corrected, constant, 30 s at 40 ms) on both routes, best of ``repeat``."""
    spec = CampaignSpec(features=["corrected"], scenario="ideal", runs=1).validate()
    base = spec.base_scenario()
    draws = draw_runs(spec, [0], base)
    tb, td, tp = float("inf"), float("inf"), float("inf")
    clock = time.process_time  # CPU time of this process: the machine is shared, wall times swing with its load
    for _ in range(repeat):
        t0 = clock()
        e = plain_loop(draws.scenario(base, 0), "corrected")
        tp = min(tp, clock() - t0)
        t0 = clock()
        b = simulate_batch(base, "corrected", "constant", draws)
        tb = min(tb, clock() - t0)
        t0 = clock()
        d = simulate_row(base, "corrected", "constant", draws, 0)
        td = min(td, clock() - t0)
    print(
        f"one run (ideal, corrected, constant, 30 s; best CPU time of {repeat}): batched route {1e3 * tb:.1f} ms, Drake route "
        f"{1e3 * td:.1f} ms (building included), plain numpy loop {1e3 * tp:.1f} ms: Drake / batched = "
        f"{td / tb:.2f}x, Drake / plain loop = {td / tp:.2f}x (reasons {b.reason[0]} / {d.reason}, ratios {b.final_error_ratio[0]:.9f} / "
        f"{(d.e[-1] @ d.e[-1]) ** 0.5 / (d.e[0] @ d.e[0]) ** 0.5:.9f}; max |e_plain - e_drake| "
        f"{np.abs(e - d.e).max():.1e})"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10000, help="batched-route runs per campaign (default 10000)")
    ap.add_argument("--drake-runs", type=int, default=40, help="Drake-route runs per campaign (default 40)")
    ap.add_argument("--repeat", type=int, default=10, help="best of this many for the one-run line (default 10)")
    ap.add_argument("--workers", type=int, nargs="+", help="worker counts, 0 = in-process (default 0 1 2; quick 0 1)")
    ap.add_argument("--skip-workers", action="store_true", help="in-process only (no LocalCluster)")
    ap.add_argument("--quick", action="store_true", help="40 + 2 runs, best of 1, workers 0 and 1")
    args = ap.parse_args(argv)
    if args.quick:
        args.runs, args.drake_runs, args.repeat = 40, 2, 1
    workers = args.workers or ([0, 1] if args.quick else [0, 1, 2])
    one_run(args.repeat)
    for w in [0] if args.skip_workers else workers:
        where = "in-process" if w == 0 else f"LocalCluster, {w} worker{'s' if w > 1 else ''}"
        for route, n in (("batched", args.runs), ("drake", args.drake_runs)):
            wall, cpu, g = timed_campaign(route, n, w)
            cpu_text = f", {cpu:.1f} s CPU" if w == 0 else ""
            print(
                f"{route} route, {n} runs, {where}: {wall:.1f} s wall{cpu_text}, {n / wall:.1f} runs/s "
                f"({100 * g['success_rate']:.1f} % converged; task compute {g['compute_time_s']:.1f} s)"
            )
    return 0


if __name__ == "__main__":
    t0 = time.perf_counter()
    code = main()
    print(f"total {time.perf_counter() - t0:.1f} s")
    raise SystemExit(code)
