"""Command line: ``ptp-drake simulate | stability | table2 | maps | reproduce | campaign``."""

from __future__ import annotations

import argparse
import functools
import importlib
import os
import sys
from pathlib import Path

from ..choices import ARM_MODES, LAWS, ON_LIMIT, PLANTS
from ..errors import ConfigError
from ..features import FEATURE_SETS
from ..scenarios import SCENARIO_NAMES

#: Modules of this package that register sub-commands (each defines ``add_<name>_parser``).
COMMAND_MODULES = ("stability", "maps", "reproduce", "campaign")


def _add_simulate(sub) -> None:
    p = sub.add_parser("simulate", help="simulate one servo run and write its CSV, JSON and figures")
    p.add_argument("--features", choices=list(FEATURE_SETS), default="corrected", help="feature set")
    p.add_argument("--law", choices=list(LAWS), default="constant", help="control law (eqs. 26-33)")
    p.add_argument(
        "--scenario",
        default="ideal",
        help="built-in scenario (" + ", ".join(SCENARIO_NAMES) + ") or a YAML file of a Scenario",
    )
    p.add_argument(
        "--plant",
        choices=list(PLANTS),
        default="camera",
        help="free-flying camera or the 6-DOF arm (models/ptp_arm.urdf)",
    )
    p.add_argument(
        "--arm-mode",
        choices=list(ARM_MODES),
        default="kinematic",
        help="arm: exact joint-velocity integration or a 1 ms MultibodyPlant with torque control",
    )
    p.add_argument(
        "--limits",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="arm: limit-aware differential IK (see --on-limit)",
    )
    p.add_argument(
        "--on-limit",
        choices=list(ON_LIMIT),
        default="stop",
        help="arm, with --limits: end the run with joint_limit when a limit binds (stop), or apply "
        "Drake's limit-respecting joint velocities and go on (saturate)",
    )
    p.add_argument(
        "--meshcat-html",
        type=Path,
        metavar="FILE",
        help="arm: save a Meshcat recording (arm, camera, laser rays and spots, panel) as HTML",
    )
    p.add_argument("--duration", type=float, help="simulated time (s)")
    p.add_argument("--period", type=float, help="control period (s); 0 = continuous")
    p.add_argument("--gain", type=float, help="lambda (1/s)")
    p.add_argument("--depth", type=float, help="desired depth Z* (m)")
    p.add_argument("--initial-distance", type=float, help="initial distance to the plane D(0) (m)")
    p.add_argument(
        "--initial-tilt", type=float, nargs=2, metavar=("AX", "AY"), help="initial alpha_x, alpha_y (deg, Appendix A)"
    )
    p.add_argument("--seed", type=int, help="seed of the pixel noise")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--out", required=True, type=Path, help="output directory")


def _scenario_from_args(args):
    from ..scenarios import load_scenario

    sc = load_scenario(args.scenario)
    for attr, key in (
        ("duration", "duration"),
        ("period", "period"),
        ("gain", "gain"),
        ("depth", "depth"),
        ("initial_distance", "initial_distance"),
        ("seed", "seed"),
    ):
        v = getattr(args, attr)
        if v is not None:
            setattr(sc, key, v)
    if args.initial_tilt is not None:
        sc.initial_tilt_deg = list(args.initial_tilt)
    if sc.period == 0:
        sc.pixel_noise_std = 0.0  # noise is sampled at the control period
    return sc.validate()


def _check_writable_file(path: Path, what: str) -> None:
    """ConfigError unless ``path`` can be written: its parent directory exists (or can be created) and is writable."""
    parent = path.expanduser().resolve().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{what}: cannot create the directory {parent} of {path}: {exc.strerror}") from None
    if path.is_dir():
        raise ConfigError(f"{what}: {path} is a directory, not a file")
    if not os.access(parent, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise ConfigError(f"{what}: {path} is not writable")


def simulate_main(args) -> int:
    """Run ``ptp-drake simulate``; exit 0 if converged, 1 otherwise."""
    from ..simulate import simulate, write_outputs

    sc = _scenario_from_args(args)
    if args.meshcat_html is not None:
        _check_writable_file(args.meshcat_html, "meshcat-html")
    if args.plant == "arm":
        from ..arm.model import ArmConfig

        result = simulate(
            sc,
            args.features,
            args.law,
            "arm",
            arm_mode=args.arm_mode,
            arm_config=ArmConfig(limits=args.limits, on_limit=args.on_limit),
            meshcat_html=args.meshcat_html,
        )
    else:
        if args.meshcat_html is not None:
            raise ConfigError("--meshcat-html: the Meshcat view needs --plant arm")
        result = simulate(sc, args.features, args.law, args.plant)
    write_outputs(result, args.out)
    if not args.no_plots and len(result.t) > 1:
        from ..plotting import plot_result

        plot_result(result, args.out)
    s = result.summary()
    norms = (
        f"||e|| {s['initial_error_norm']:.4g} -> {s['final_error_norm']:.4g} "
        if s["initial_error_norm"] is not None
        else ""
    )
    print(
        f"{s['features']} / {s['law']} / {s['scenario']}: {s['reason']} ({norms}in {s['sim_time_s']:.2f} s, "
        f"wall {s['wall_time_s']:.2f} s) -> {args.out}"
    )
    if not result.converged:
        print(f"run ended: {s['reason']}: {s['message']}", file=sys.stderr)
    return 0 if result.converged else 1


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``--help`` shows each option's default; options whose default is None (taken from the scenario) say nothing."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        d = action.default
        if d is None or d is False or d is argparse.SUPPRESS or not action.option_strings or not action.help:
            return action.help
        if isinstance(d, (list, tuple)):  # as typed on the command line: 0.3 0.375 ...
            shown = " ".join(f"{float(v):g}" if isinstance(v, float) else str(v) for v in d)
            return f"{action.help} (default: {shown})"
        return super()._get_help_string(action)


def build_parser() -> argparse.ArgumentParser:
    """The ``ptp-drake`` parser with every sub-command of ``COMMAND_MODULES``."""
    parser = argparse.ArgumentParser(prog="ptp-drake", description=__doc__, formatter_class=DefaultsHelpFormatter)
    # every sub-command's --help shows the defaults
    sub = parser.add_subparsers(
        dest="command",
        required=True,
        parser_class=functools.partial(argparse.ArgumentParser, formatter_class=DefaultsHelpFormatter),
    )
    _add_simulate(sub)
    for mod_name in COMMAND_MODULES:
        mod = importlib.import_module(f"{__package__}.{mod_name}")
        for name in dir(mod):
            if name.startswith("add_") and name.endswith("_parser"):
                getattr(mod, name)(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``ptp-drake``; the exit code (0 success, 1 not converged, 2 bad input)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "simulate":
            return simulate_main(args)
        return args.func(args)
    except ConfigError as exc:
        print(f"ptp-drake: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
