"""Calibration of a large observation file: time and peak memory of reading OBS.csv and fitting it.

The rows are made here with numpy (the scenario's true cross seen on fronto-parallel-ish planes over 0.65-1.2 m,
0.3 px Gaussian noise), written as OBS.csv, read back by ``calibration.observations.read_observations`` and fitted
by ``calibration.fit.calibrate`` (both models unless ``--model``). Prints the wall time of each stage and the peak
resident memory of the process (resource.getrusage ru_maxrss), before and after the fit, and the load average
(the machine is shared: wall time grows with it, CPU time less):

    PYTHONPATH=. python benchmarks/calibrate_large.py [--rows 1000000] [--model cross|lines]
    PYTHONPATH=. python benchmarks/calibrate_large.py --quick   # 10^4 rows
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ptp_drake.calibration.fit import calibrate
from ptp_drake.calibration.observations import read_observations
from ptp_drake.config import load_scenario
from ptp_drake.sensor import Sensor, line_errors


def peak_mib() -> float:
    """Peak resident set size of this process (MiB; Linux reports ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def make_rows(n_rows: int, seed: int = 0) -> np.ndarray:
    """(n_rows, 8) OBS.csv rows: view, plane n (unit), d, laser, pixel, by numpy ray-plane intersection."""
    sc = load_scenario("misaligned-in-image")
    p, u = sc.cross.rays_C()
    intr = sc.intrinsics
    rng = np.random.default_rng(seed)
    n_views = -(-n_rows // 4)
    tilt, az = np.radians(rng.uniform(0, 15, n_views)), rng.uniform(0, 2 * np.pi, n_views)
    n = np.column_stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
    d = -rng.uniform(0.65, 1.2, n_views)
    view, laser = np.repeat(np.arange(n_views), 4), np.tile(np.arange(4), n_views)
    nn, dd = n[view], d[view]
    mu = -(np.sum(nn * p[laser], axis=1) + dd) / np.sum(nn * u[laser], axis=1)
    P = p[laser] + mu[:, None] * u[laser]
    uv = np.column_stack([intr.fku * P[:, 0] / P[:, 2] + intr.u0, intr.fkv * P[:, 1] / P[:, 2] + intr.v0])
    uv += 0.3 * rng.standard_normal(uv.shape)
    rows = np.column_stack([view, nn, dd, laser + 1, uv])[:n_rows]
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--model", choices=["cross", "lines"], action="append")
    ap.add_argument("--quick", action="store_true", help="10^4 rows")
    args = ap.parse_args(argv)
    n_rows = 10_000 if args.quick else args.rows
    sc = load_scenario("misaligned-in-image")
    truth = Sensor.from_scenario(sc, "true")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "OBS.csv"
        t0 = time.perf_counter()
        rows = make_rows(n_rows)
        fmt = ["%d", "%.17g", "%.17g", "%.17g", "%.17g", "%d", "%.17g", "%.17g"]
        np.savetxt(path, rows, fmt=fmt, delimiter=",", header="view,nx,ny,nz,d,laser,u,v", comments="")
        del rows
        print(f"{n_rows} rows written in {time.perf_counter() - t0:.2f} s ({path.stat().st_size / 2**20:.0f} MiB)")
        t0, c0 = time.perf_counter(), time.process_time()
        obs = read_observations(path)
        wall = time.perf_counter() - t0
        print(
            f"read in {wall:.2f} s wall ({time.process_time() - c0:.2f} s CPU), {n_rows / wall:.0f} rows/s; "
            f"peak RSS {peak_mib():.0f} MiB"
        )
    for model in args.model or ["cross", "lines"]:
        t0, c0 = time.perf_counter(), time.process_time()
        res = calibrate(obs, sc.intrinsics, model, float(sc.cross.translation[2]), depth=sc.depth)
        wall = time.perf_counter() - t0
        ep, ea = line_errors(res.sensor(), truth, sc.depth)
        print(
            f"{model}: fit of {len(obs)} rows in {wall:.2f} s wall ({time.process_time() - c0:.2f} s CPU), "
            f"{len(obs) / wall:.0f} rows/s; peak RSS {peak_mib():.0f} MiB; "
            f"lines within {ep.max() * 1e3:.4f} mm at Z* and {np.degrees(ea.max()):.5f} deg; "
            f"stated 1-sigma up to {max(u.position_m for u in res.line_uncertainty) * 1e3:.4f} mm"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
