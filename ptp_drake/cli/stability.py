"""``ptp-drake stability`` and ``ptp-drake table2`` (local stability at the goal, Section 4.3, Table 2)."""

from __future__ import annotations

import argparse
import json

from ..choices import LAWS, PLANTS, STABILITY_ROUTES
from ..errors import ConfigError
from ..faults.stability import MAX_ANALYSED_LATENCY
from ..features import FEATURE_SETS
from ..stability.config import MAX_BASELINE, MAX_CROSS_OFFSET_L, MAX_DEPTH, MIN_BASELINE
from ..table2 import BASELINE_RANGE, DEPTH_RANGE, POINTS_RANGE, table2, table2_markdown


def add_stability_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``stability``: eigenvalues sigma of M(e*) for one configuration."""
    p = subparsers.add_parser("stability", help="local stability at the goal: sigma = eig M(e*) (eq. 61)")
    p.add_argument("--features", required=True, choices=list(FEATURE_SETS), help="feature set")
    p.add_argument("--law", choices=list(LAWS), default="constant", help="control law")
    p.add_argument("--plant", choices=list(PLANTS), default="camera", help="free camera or the kinematic arm")
    p.add_argument("--depth", type=float, default=0.60, help=f"desired depth Z* (m), in (0, {MAX_DEPTH:g}]")
    p.add_argument(
        "--baseline", type=float, default=0.15, help=f"laser baseline L (m), in [{MIN_BASELINE:g}, {MAX_BASELINE:g}]"
    )
    p.add_argument("--gain", type=float, default=0.12, help="lambda (1/s), > 0")
    p.add_argument(
        "--translation",
        type=float,
        nargs=3,
        default=[0.0, 0.0, 0.0],
        metavar=("TX", "TY", "TZ"),
        help=f"laser-cross translation in the camera frame (m): |TX|, |TY| <= {MAX_CROSS_OFFSET_L:g} L, TZ < Z*",
    )
    p.add_argument(
        "--rotation",
        type=float,
        nargs=3,
        default=[0.0, 0.0, 0.0],
        metavar=("ROLL", "PITCH", "YAW"),
        help="laser-cross roll pitch yaw in the camera frame (deg); Rot(X, psi) is roll = psi",
    )
    p.add_argument(
        "--intrinsics-error",
        type=float,
        nargs=4,
        default=[1.0, 1.0, 0.0, 0.0],
        metavar=("KU", "KV", "U0", "V0"),
        help="ratios of eq. 68, KU, KV in [0.1, 10], |U0|, |V0| <= 1",
    )
    _add_lens_args(p)
    _add_route_args(p)
    from .main import layout_arg, surface_arg

    p.add_argument("--surface", type=surface_arg, metavar="FILE.yaml", help="a still curved part (sphere, cylinder, "
                   "mesh; docs/surfaces.md): Linearize at its equilibrium, continuous loop (default: the plane)")  # fmt: skip
    p.add_argument("--layout", type=layout_arg, metavar="FILE.yaml", help="the sensor's lasers (a laser layout or a "
                   "sensor file's cross.layout, docs/layouts.md), mounted at --translation and --rotation "
                   "(default: the paper's cross of --baseline)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=stability_main)
    return p


def _add_lens_args(p) -> None:
    """The camera's lens and the error of its estimate (a calibration error, docs/camera.md)."""
    p.add_argument(
        "--distortion",
        type=float,
        nargs="+",
        default=[],
        metavar="D",
        help="the camera's lens, OpenCV's coefficients K1 K2 P1 P2 K3 (plumb_bob) or K1 K2 P1 P2 K3 K4 K5 K6 "
        "(rational_polynomial); default: the pinhole. Must be invertible over the 782x582 image (k1 alone: "
        "k1 >= -4 / (27 r^2) = -0.654, r the corner's normalized radius)",
    )
    p.add_argument(
        "--distortion-error",
        type=float,
        nargs="+",
        default=[],
        metavar="D",
        help="error of the estimated lens, added to --distortion coefficient by coefficient (5 or 8 numbers, the "
        "shorter padded with zeros); the estimate must be invertible over the image too; not with --sensor",
    )


def _add_route_args(p) -> None:
    """The analysis route, the sampled loop (period, latency) and the estimated sensor model."""
    p.add_argument(
        "--route",
        choices=list(STABILITY_ROUTES),
        default="linearize",
        help="Drake Linearize of the continuous diagram (default) or M(e*) built directly",
    )
    p.add_argument(
        "--period",
        type=float,
        default=0.0,
        help="control period T (s): 0 = continuous loop (default); T > 0 linearizes the sampled "
        "loop (discrete camera): z = 1 - lambda T sigma, stable iff |z| < 1, max stable gain",
    )
    p.add_argument(
        "--latency",
        type=int,
        default=0,
        metavar="N",
        help="with --period T > 0: N frames of image latency (the command from the image of N periods ago); "
        "z are the roots of z^N (z - 1) + lambda T sigma, max_stable_gain accounts for the delay "
        f"(0 .. {MAX_ANALYSED_LATENCY}: the linearization carries 12 + 6N derivatives, N = 10 takes about 2 s; "
        "simulate takes up to 50)",
    )
    p.add_argument(
        "--sensor",
        metavar="SENSOR.yaml|nominal|true",
        help="estimated sensor model of the feature side (ptp-drake calibrate writes one); the world keeps the "
        "cross given by --translation/--rotation; its intrinsics replace --intrinsics-error",
    )


def _format_complex(values, digits: int) -> str:
    """'a, b+ci, ...' with ``digits`` significant digits; imaginary parts below 1e-12 dropped."""
    return ", ".join(
        f"{z.real:.{digits}g}{z.imag:+.{3 if digits > 6 else digits}g}i"
        if abs(z.imag) > 1e-12
        else f"{z.real:.{digits}g}"
        for z in values
    )


def stability_main(args) -> int:
    """Print sigma, stable and the A eigenvalues (with --period T > 0 also z, max_stable_gain);
    0 on success, 2 on invalid input or no equilibrium."""
    from ..stability import StabilityConfig, direct_sigma, linearized_sigma

    cfg = StabilityConfig(
        features=args.features,
        law=args.law,
        depth=args.depth,
        baseline=args.baseline,
        translation=args.translation,
        rotation_deg=args.rotation,
        intrinsics_error=args.intrinsics_error,
        distortion=args.distortion,
        distortion_error=args.distortion_error,
        gain=args.gain,
        period=args.period,
        surface=args.surface,
        layout=args.layout,
    )
    period = cfg.validate().checked_period()
    if cfg.is_curved() and (args.plant == "arm" or args.route == "direct" or args.latency):
        raise ConfigError("surface: a curved part is analysed by --route linearize, --plant camera, no --latency")
    cfg = cfg.with_sensor(args.sensor)
    if args.plant == "arm" and period > 0:
        raise ConfigError("period: the sampled-loop analysis (--period > 0) is available for --plant camera only")
    if args.plant == "arm" and args.route == "direct":
        raise ConfigError(
            "route: the direct M(e*) route does not depend on the plant; use --route "
            "linearize with --plant arm, or --plant camera with --route direct"
        )
    if args.latency != 0:
        from ..faults.stability import direct_sampled_latency, linearized_sampled_latency

        out = (linearized_sampled_latency if args.route == "linearize" else direct_sampled_latency)(cfg, args.latency)
    elif args.plant == "arm":
        from ..arm.stability import arm_linearized_sigma

        out = arm_linearized_sigma(cfg)
    else:
        out = (linearized_sigma if args.route == "linearize" else direct_sigma)(cfg)
    if args.json:
        print(json.dumps(out.to_json()))
        return 0
    sig = _format_complex(out.sigma, 6)
    verdict = "locally asymptotically stable" if out.stable else "NOT locally stable"
    if out.z is not None:
        z = _format_complex(out.z, 9)
        lat = f", latency {args.latency} frames" if args.latency else ""
        print(
            f"{args.features} / {args.law}: sigma = {sig}; T = {out.period:g} s{lat}, lambda = {cfg.gain:g}: "
            f"z = {z} -> {verdict} (max stable gain {out.max_stable_gain:.6g} 1/s) ({out.route})"
        )
        return 0
    print(f"{args.features} / {args.law}: sigma = {sig} -> {verdict} ({out.route})")
    return 0


def add_table2_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``table2``: Table 2 of the paper decided numerically."""
    p = subparsers.add_parser("table2", help="Table 2 of the paper, each cell decided numerically")
    p.add_argument(
        "--depth", type=float, default=0.60, help="desired depth Z* (m), in [{:g}, {:g}]".format(*DEPTH_RANGE)
    )
    p.add_argument(
        "--baseline", type=float, default=0.15, help="laser baseline L (m), in [{:g}, {:g}]".format(*BASELINE_RANGE)
    )
    p.add_argument(
        "--points",
        type=int,
        default=179,
        help="samples per rotation sweep over [-89, 89] deg, {} .. {}".format(*POINTS_RANGE),
    )
    p.add_argument("--json", action="store_true", help="print the cells as JSON instead of Markdown")
    p.set_defaults(func=table2_main)
    return p


def table2_main(args) -> int:
    """Print Table 2 as Markdown (ours beside the paper's verdict); ConfigError (exit 2) out of range."""
    cells = table2(depth=args.depth, baseline=args.baseline, n=args.points)
    print(json.dumps(cells, indent=1) if args.json else table2_markdown(cells))
    return 0
