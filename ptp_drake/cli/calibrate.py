"""``ptp-drake calibrate``: estimate the laser lines from observations (OBS.csv) or from simulated views."""

import argparse
import contextlib
import json
import math
import sys
from pathlib import Path

from ..calibration.observations import MAX_OBSERVATION_ROWS, MAX_RENDERED_VIEWS, MAX_VIEWS
from ..choices import PLANE_SOURCES, SENSING, SENSOR_PARAMETRISATIONS
from ..config.camera_file import CAMERA_HELP
from ..errors import ConfigError
from ..outputs import output_path_arg

#: Options of --simulate only, and their defaults.
SIMULATE_ONLY: dict[str, object] = {"views": None, "seed": None, "noise": None, "depths": [0.65, 1.2], "max_tilt": 15.0}
SIMULATE_ONLY.update({"sensing": "analytic", "plane": "kinematics"})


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
        "pixel of laser 1-4, or 1..N for the scenario's layout of N lasers); "
        f"at most {MAX_OBSERVATION_ROWS:,} rows; gzip-compressed files are read as such",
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
        help="cross: the paper's cross of four parallel lasers (pose and baseline), or the mount pose of the "
        "scenario's laser layout; lines: one independent line per laser",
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
    p.add_argument(
        "--max-line-se",
        type=float,
        default=0.5,
        metavar="MM",
        help="refuse (exit 2) a line whose 1-sigma position at the scenario's Z* exceeds this (mm, > 0)",
    )
    _add_simulate_args(p)
    p.set_defaults(func=calibrate_main)
    return p


def _add_simulate_args(p) -> None:
    """The ``--simulate`` options: views, noise, seed, depths, tilt, sensing and the plane source."""
    p.add_argument(
        "--views",
        type=int,
        help=f"--simulate: number of views, 2-{MAX_VIEWS} (analytic, 4 rows a view) or 2-{MAX_RENDERED_VIEWS} (rendered)",
    )
    p.add_argument(
        "--noise",
        type=float,
        help="--simulate: Gaussian pixel noise (px) on each spot (analytic, default 0.3) or added to the detected "
        "centroids (rendered, default 0: the image formation's noise only)",
    )
    p.add_argument("--seed", type=int, help="--simulate: seed of the view poses and the noise, 0 to 2^32 - 1")
    p.add_argument(
        "--depths",
        type=float,
        nargs=2,
        metavar=("MIN", "MAX"),
        help="--simulate: distance range of the planes (m; default 0.65 1.2)",
    )
    p.add_argument("--max-tilt", type=float, help="--simulate: largest plane tilt (deg, [0, 60); default 15)")
    p.add_argument(
        "--sensing",
        choices=list(SENSING),
        help="--simulate: spots from the geometry (analytic, the default) or detected in rendered images (rendered)",
    )
    p.add_argument(
        "--plane",
        choices=list(PLANE_SOURCES),
        help="--simulate --sensing rendered: each view's plane from the camera pose (the robot's kinematics, the "
        "default) or from a PnP of a rendered dot-grid target (OpenCV)",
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
        tz = f"{t[2]:.5f} +- {se['tz']:.1e}" if "tz" in se else f"{t[2]:.5f} fixed"
        L = f"; L = {out['baseline']:.5f} +- {se['baseline']:.1e} m" if "baseline" in se else " (the layout's lasers)"
        print(
            f"  translation (m) = ({t[0]:.5f} +- {se['tx']:.1e}, {t[1]:.5f} +- {se['ty']:.1e}, {tz})"
            f"; rpy (deg) = ({r[0]:.4f} +- {se['roll']:.1e}, {r[1]:.4f} +- {se['pitch']:.1e}, "
            f"{r[2]:.4f} +- {se['yaw']:.1e}){L}"
        )
    for line in out["lines"]:
        p, u = line["point"], line["direction"]
        print(
            f"  laser {line['laser']}: point ({p[0]:.5f}, {p[1]:.5f}, 0) m, direction ({u[0]:.6f}, {u[1]:.6f}, {u[2]:.6f})"
        )
    for u in out["line_uncertainty"]:
        print(
            f"  laser {u['laser']}: 1-sigma {u['position_m'] * 1e3:.3g} mm at Z* = {u['depth']:g} m, "
            f"{u['direction_deg']:.2g} deg in direction ({u['n_views']} views)"
        )
    for rel in out["relabelled"]:
        print(
            f"  relabelled: view {rel['view']} laser {rel['written']} -> {rel['assigned']} "
            f"({rel['residual_written_px']:.3g} px -> {rel['residual_assigned_px']:.3g} px)"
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
    """Run ``ptp-drake calibrate``; 0 on success (relabelled or rejected observations are listed on stdout and
    summed up on stderr), 2 on bad or degenerate input or an undetermined line (nothing written)."""
    from ..config import load_scenario
    from ..config.camera_file import apply_camera_file

    try:
        import scipy.optimize  # noqa: F401
    except ImportError as exc:  # scipy is the `calibration` extra
        raise ConfigError(f"calibrate needs scipy (pip install 'ptp_drake[calibration]'): {exc}") from None
    sc = load_scenario(args.scenario).validate()
    if args.camera is not None:
        sc = apply_camera_file(sc, args.camera).validate()
    _check_args(args)
    with _removed_if_refused(args.out):
        out, where = _run_simulate(args, sc) if args.simulate else _run_observations(args, sc)
    if args.json:
        print(json.dumps(out, allow_nan=False))
    else:
        _print_text(out, where)
    if out["relabelled"] or out["rejected"]:
        print(
            f"calibrate: {len(out['relabelled'])} observation(s) relabelled and {len(out['rejected'])} rejected "
            f"(listed in {where})",
            file=sys.stderr,
        )
    return 0


def _check_args(args) -> None:
    """Every option in its range and applicable to the source, before any work (ConfigError naming it)."""
    from ..calibration.observations import ViewPlan
    from ..validation import check_seed

    if not (math.isfinite(args.outlier_sigma) and args.outlier_sigma >= 2.0):
        raise ConfigError(f"--outlier-sigma: must be >= 2, got {args.outlier_sigma}")
    if not (math.isfinite(args.max_line_se) and args.max_line_se > 0):
        raise ConfigError(f"--max-line-se: must be > 0 mm, got {args.max_line_se}")
    if not args.simulate:
        for name in SIMULATE_ONLY:
            if getattr(args, name) is not None:
                raise ConfigError(f"--{name.replace('_', '-')}: only with --simulate (OBS.csv carries its views)")
        if args.out.suffix not in (".yaml", ".yml"):
            raise ConfigError(f"--out: the sensor file must end in .yaml, got {args.out}")
        return
    for name, default in SIMULATE_ONLY.items():
        if getattr(args, name) is None and default is not None:
            setattr(args, name, default)
    if args.views is None or args.seed is None:
        raise ConfigError(f"--simulate needs --views N (2-{MAX_VIEWS}) and --seed K (0 to 2^32 - 1)")
    check_seed(args.seed, "--seed")
    if args.sensing == "rendered" and args.views > MAX_RENDERED_VIEWS:
        raise ConfigError(f"--views: at most {MAX_RENDERED_VIEWS} rendered views, got {args.views}")
    ViewPlan(args.views, tuple(args.depths), args.max_tilt).validate()
    if args.noise is not None and not (math.isfinite(args.noise) and 0 <= args.noise <= 100):
        raise ConfigError(f"--noise: must be in [0, 100] px, got {args.noise}")
    if args.plane == "target" and args.sensing != "rendered":
        raise ConfigError("--plane target: a calibration target is found in rendered images; use --sensing rendered")
    if args.out.suffix in (".yaml", ".yml"):
        raise ConfigError(f"--out: with --simulate a directory, got {args.out}")


@contextlib.contextmanager
def _removed_if_refused(out: Path):
    """Remove the directories this command created on the way to ``out`` (and ``out`` itself, if it created it)
    when the command is refused, so a refusal leaves nothing on disk."""
    p = Path(out).expanduser().absolute()
    new = [q for q in [p, *p.parents] if not q.exists()]
    try:
        yield
    except BaseException:
        for q in new:
            with contextlib.suppress(OSError):
                q.rmdir()  # empty directories only
        raise


def _run_simulate(args, sc) -> tuple[dict, Path]:
    from ..calibration.observations import ViewPlan
    from ..calibration.simulated import simulate_calibration
    from ..outputs import check_output_dir

    plan = ViewPlan(args.views, tuple(args.depths), args.max_tilt).validate()
    check_output_dir(args.out, "--out")
    noise = args.noise if args.noise is not None else (0.3 if args.sensing == "analytic" else 0.0)
    sim = simulate_calibration(
        sc, plan, noise, args.seed, args.model, args.sensing, args.out, args.outlier_sigma, args.plane,
        args.max_line_se * 1e-3,
    )  # fmt: skip
    return sim.to_json(), args.out


def _run_observations(args, sc) -> tuple[dict, Path]:
    from ..calibration.fit import calibrate
    from ..calibration.observations import read_observations
    from ..config.sensor import save_sensor_file
    from ..outputs import check_output_file

    obs = read_observations(args.observations)
    check_output_file(args.out, "--out")
    result = calibrate(
        obs,
        sc.estimated_intrinsics(),
        args.model,
        float(sc.cross.translation[2]),
        args.outlier_sigma,
        sc.image_bounds,
        sc.depth,
        args.max_line_se * 1e-3,
        layout=sc.cross.layout,
        baseline=sc.cross.baseline,
    )
    save_sensor_file(result.sensor_file(), args.out)
    return result.to_json(), args.out
