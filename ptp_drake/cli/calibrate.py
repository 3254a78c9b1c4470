"""``ptp-drake calibrate``: estimate the laser lines from observations (OBS.csv) or from simulated views."""

import argparse
import json
import math
from pathlib import Path

from ..choices import PLANE_SOURCES, SENSING, SENSOR_PARAMETRISATIONS
from ..config.camera_file import CAMERA_HELP
from ..errors import ConfigError
from ..outputs import output_path_arg


def add_calibrate_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``calibrate``."""
    p = subparsers.add_parser(
        "calibrate",
        help="estimate the laser cross / lines in the camera frame from observations of planes",
        description="Either --observations OBS.csv --out SENSOR.yaml, or --simulate --views N --seed K --out DIR.",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--observations",
        type=Path,
        metavar="OBS.csv",
        help="CSV with header view,nx,ny,nz,d,laser,u,v (plane n.p + d = 0 in the camera frame, n unit, d in m; "
        "pixel of laser 1-4)",
    )
    src.add_argument("--simulate", action="store_true", help="observe the scenario's true sensor on N simulated views")
    p.add_argument(
        "--scenario",
        required=True,
        help="built-in scenario or a Scenario YAML: its (estimated) intrinsics, and the Z offset of its cross "
        "(the unobservable translation along the lasers); with --simulate also the true sensor",
    )
    p.add_argument("--camera", metavar="CAMERA.yaml", help=CAMERA_HELP)
    p.add_argument(
        "--model",
        choices=list(SENSOR_PARAMETRISATIONS),
        default="cross",
        help="cross: the paper's cross of four parallel lasers (pose and baseline); lines: four independent lines",
    )
    p.add_argument(
        "--out", required=True, type=output_path_arg, help="SENSOR.yaml (with --observations) or a directory"
    )
    p.add_argument("--json", action="store_true", help="print the estimate as one JSON object")
    p.add_argument(
        "--outlier-sigma",
        type=float,
        default=5.0,
        help="reject observations whose reprojection error exceeds this many robust standard deviations (>= 2)",
    )
    _add_simulate_args(p)
    p.set_defaults(func=calibrate_main)
    return p


def _add_simulate_args(p) -> None:
    """The ``--simulate`` options: views, noise, seed, depths, tilt, sensing and the plane source."""
    p.add_argument("--views", type=int, help="--simulate: number of views (>= 2)")
    p.add_argument(
        "--noise",
        type=float,
        help="--simulate: Gaussian pixel noise (px) on each spot (analytic, default 0.3) or added to the detected "
        "centroids (rendered, default 0: the image formation's noise only)",
    )
    p.add_argument("--seed", type=int, help="--simulate: seed of the view poses and the noise")
    p.add_argument(
        "--depths",
        type=float,
        nargs=2,
        default=[0.65, 1.2],
        metavar=("MIN", "MAX"),
        help="--simulate: distance range of the planes (m)",
    )
    p.add_argument("--max-tilt", type=float, default=15.0, help="--simulate: largest plane tilt (deg)")
    p.add_argument(
        "--sensing",
        choices=list(SENSING),
        default="analytic",
        help="--simulate: spots from the geometry (analytic) or detected in rendered images (rendered)",
    )
    p.add_argument(
        "--plane",
        choices=list(PLANE_SOURCES),
        default="kinematics",
        help="--simulate --sensing rendered: each view's plane from the camera pose (the robot's kinematics) or "
        "from a PnP of a rendered dot-grid target (OpenCV)",
    )


def _print_text(out: dict, where: Path) -> None:
    print(
        f"calibrated `{out['model']}` model: RMS reprojection error {out['rms_px']:.4g} px "
        f"(noise estimate {out['noise_px']:.3g} px per coordinate), {out['n_observations']} spots in "
        f"{out['n_views']} views, {len(out['rejected'])} rejected -> {where}"
    )
    if out["model"] == "cross":
        se = out["standard_errors"]
        t, r = out["translation"], out["rpy_deg"]
        print(
            f"  translation (m) = ({t[0]:.5f} +- {se['tx']:.1e}, {t[1]:.5f} +- {se['ty']:.1e}, {t[2]:.5f} fixed)"
            f"; rpy (deg) = ({r[0]:.4f} +- {se['roll']:.1e}, {r[1]:.4f} +- {se['pitch']:.1e}, "
            f"{r[2]:.4f} +- {se['yaw']:.1e}); L = {out['baseline']:.5f} +- {se['baseline']:.1e} m"
        )
    for line in out["lines"]:
        p, u = line["point"], line["direction"]
        print(
            f"  laser {line['laser']}: point ({p[0]:.5f}, {p[1]:.5f}, 0) m, direction ({u[0]:.6f}, {u[1]:.6f}, {u[2]:.6f})"
        )
    for rej in out["rejected"]:
        print(f"  rejected: view {rej['view']} laser {rej['laser']} ({rej['residual_px']:.3g} px)")
    for note in out.get("notes", []):
        print(f"  {note}")
    if "truth_errors" in out:
        te = out["truth_errors"]
        print(
            f"  against the true sensor: line position at Z* up to {max(te['position_mm_at_depth']):.3g} mm, "
            f"direction up to {max(te['direction_deg']):.3g} deg"
        )


def calibrate_main(args) -> int:
    """Run ``ptp-drake calibrate``; 0 on success, 2 on bad or degenerate input."""
    from ..config import load_scenario
    from ..config.camera_file import apply_camera_file
    from ..outputs import check_output_dir, check_output_file

    try:
        from ..calibration.fit import calibrate
    except ImportError as exc:  # scipy is the `calibration` extra
        raise ConfigError(f"calibrate needs scipy (pip install 'ptp_drake[calibration]'): {exc}") from None
    from ..calibration.observations import ViewPlan, read_observations
    from ..calibration.simulated import simulate_calibration
    from ..config.sensor import save_sensor_file

    sc = load_scenario(args.scenario).validate()
    if args.camera is not None:
        sc = apply_camera_file(sc, args.camera).validate()
    if not (math.isfinite(args.outlier_sigma) and args.outlier_sigma >= 2.0):
        raise ConfigError(f"outlier-sigma: must be >= 2, got {args.outlier_sigma}")
    if args.simulate:
        if args.views is None or args.seed is None:
            raise ConfigError("--simulate needs --views N (>= 2) and --seed K")
        plan = ViewPlan(args.views, tuple(args.depths), args.max_tilt).validate()
        check_output_dir(args.out, "--out")
        noise = args.noise if args.noise is not None else (0.3 if args.sensing == "analytic" else 0.0)
        sim = simulate_calibration(
            sc, plan, noise, args.seed, args.model, args.sensing, args.out, args.outlier_sigma, args.plane
        )
        out, where = sim.to_json(), args.out
    else:
        if args.plane != "kinematics":
            raise ConfigError("--plane: only with --simulate (OBS.csv carries its planes)")
        for name in ("views", "seed", "noise"):
            if getattr(args, name) is not None:
                raise ConfigError(f"--{name}: only with --simulate")
        if args.out.suffix not in (".yaml", ".yml"):
            raise ConfigError(f"out: the sensor file must end in .yaml, got {args.out}")
        check_output_file(args.out, "--out")
        obs = read_observations(args.observations)
        result = calibrate(
            obs,
            sc.estimated_intrinsics(),
            args.model,
            float(sc.cross.translation[2]),
            args.outlier_sigma,
            sc.image_bounds,
        )
        save_sensor_file(result.sensor_file(), args.out)
        out, where = result.to_json(), args.out
    if args.json:
        print(json.dumps(out, allow_nan=False))
    else:
        _print_text(out, where)
    return 0
