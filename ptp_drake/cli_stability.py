"""``ptp-drake stability`` and ``ptp-drake table2`` (local stability at the goal, Section 4.3, Table 2)."""
from __future__ import annotations

import argparse
import json
import sys

from .control import LAWS
from .errors import ConfigError
from .features import FEATURE_SETS

PLANTS = ("camera",)


def add_stability_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``stability``: eigenvalues sigma of M(e*) for one configuration."""
    p = subparsers.add_parser("stability", help="local stability at the goal: sigma = eig M(e*) (eq. 61)")
    p.add_argument("--features", required=True, choices=list(FEATURE_SETS))
    p.add_argument("--law", choices=list(LAWS), default="constant")
    p.add_argument("--plant", choices=list(PLANTS), default="camera")
    p.add_argument("--depth", type=float, default=0.60, help="desired depth Z* (m)")
    p.add_argument("--baseline", type=float, default=0.15, help="laser baseline L (m)")
    p.add_argument("--gain", type=float, default=0.12, help="lambda (1/s)")
    p.add_argument("--translation", type=float, nargs=3, default=[0.0, 0.0, 0.0], metavar=("TX", "TY", "TZ"),
                   help="laser-cross translation in the camera frame (m)")
    p.add_argument("--rotation", type=float, nargs=3, default=[0.0, 0.0, 0.0], metavar=("ROLL", "PITCH", "YAW"),
                   help="laser-cross roll pitch yaw in the camera frame (deg); Rot(X, psi) is roll = psi")
    p.add_argument("--intrinsics-error", type=float, nargs=4, default=[1.0, 1.0, 0.0, 0.0],
                   metavar=("KU", "KV", "U0", "V0"), help="ratios of eq. 68")
    p.add_argument("--route", choices=("linearize", "direct"), default="linearize",
                   help="Drake Linearize of the continuous diagram (default) or M(e*) built directly")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=stability_main)
    return p


def stability_main(args) -> int:
    """Print sigma, stable and the A eigenvalues; 0 on success, 2 on invalid input or no equilibrium."""
    from .stability import StabilityConfig, direct_sigma, linearized_sigma
    cfg = StabilityConfig(features=args.features, law=args.law, depth=args.depth, baseline=args.baseline,
                          translation=args.translation, rotation_deg=args.rotation,
                          intrinsics_error=args.intrinsics_error, gain=getattr(args, "gain", 0.12))
    try:
        out = (linearized_sigma if args.route == "linearize" else direct_sigma)(cfg)
    except ConfigError as exc:
        print(f"ptp-drake stability: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(out))
        return 0
    sig = ", ".join(f"{re:.6g}{im:+.6g}i" if abs(im) > 1e-12 else f"{re:.6g}" for re, im in out["sigma"])
    verdict = "locally asymptotically stable" if out["stable"] else "NOT locally stable"
    print(f"{args.features} / {args.law}: sigma = {sig} -> {verdict} ({out['route']})")
    return 0


def add_table2_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``table2``: Table 2 of the paper decided numerically."""
    p = subparsers.add_parser("table2", help="Table 2 of the paper, each cell decided numerically")
    p.add_argument("--depth", type=float, default=0.60, help="desired depth Z* (m)")
    p.add_argument("--baseline", type=float, default=0.15, help="laser baseline L (m)")
    p.add_argument("--points", type=int, default=61, help="samples per sweep")
    p.add_argument("--json", action="store_true", help="print the cells as JSON instead of Markdown")
    p.set_defaults(func=table2_main)
    return p


def table2_main(args) -> int:
    """Print Table 2 as Markdown (ours beside the paper's verdict)."""
    from .table2 import table2, table2_markdown
    if args.points < 3:
        print("ptp-drake table2: error: --points must be >= 3", file=sys.stderr)
        return 2
    try:
        cells = table2(depth=args.depth, baseline=args.baseline, n=args.points)
    except ConfigError as exc:
        print(f"ptp-drake table2: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(cells, indent=1) if args.json else table2_markdown(cells))
    return 0
