"""Command line: ``ptp-drake simulate | stability | table2 | maps | reproduce | campaign | detect``."""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from ..choices import ARM_MODES, DESIRED, LAWS, ON_LIMIT, PLANTS, SENSING
from ..config import SCENARIO_NAMES
from ..errors import ConfigError
from ..features import FEATURE_SETS
from ..outputs import check_output_dir, check_output_file, output_path_arg, remove_stale
from . import caused_by_interrupt

#: Exit code of a run stopped by Ctrl-C (128 + SIGINT), as shells report it.
EXIT_INTERRUPTED = 130

#: Modules of this package that register sub-commands (each defines ``add_<name>_parser``).
COMMAND_MODULES = ("stability", "maps", "reproduce", "calibrate", "campaign", "detect")


def _add_fault_args(p) -> None:
    """``--latency N`` and ``--drop-rate P`` (Scenario.faults, faults/config.py)."""
    p.add_argument(
        "--latency",
        type=int,
        metavar="N",
        help="image latency in control periods: the command comes from the image of N periods ago (0 .. 50)",
    )
    p.add_argument(
        "--drop-rate",
        type=float,
        metavar="P",
        help="probability that a frame is lost (0 <= P < 1, seeded); the controller keeps its last command",
    )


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
    _add_arm_args(p)
    _add_sensing_args(p)
    _add_overrides(p)
    _add_fault_args(p)
    _add_model_args(p)
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--out", required=True, type=output_path_arg, help="output directory")


def _add_arm_args(p) -> None:
    """The arm's options of ``simulate``: mode, limits, limit policy, Meshcat recording."""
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
        type=output_path_arg,
        metavar="FILE",
        help="arm: save a Meshcat recording (arm, camera, laser rays and spots, panel) as HTML; "
        "a relative FILE is inside --out",
    )


def _add_sensing_args(p) -> None:
    """``--sensing`` and the rendered loop's options."""
    p.add_argument(
        "--sensing",
        choices=list(SENSING),
        default="analytic",
        help="pixels from the geometry (analytic) or from frames rendered by Drake, formed and detected (rendered)",
    )
    p.add_argument(
        "--spot-timeout",
        type=float,
        metavar="S",
        help="rendered: end with spot_lost when a spot stays lost longer than S seconds (default: the scenario's, 0.2)",
    )
    p.add_argument(
        "--save-frames",
        type=int,
        default=0,
        metavar="N",
        help="rendered: write N frames (evenly spread, plus the last) with the detections to OUT/frames/",
    )


def _add_overrides(p) -> None:
    """Scenario fields that ``simulate`` can override."""
    p.add_argument("--duration", type=float, help="simulated time (s)")
    p.add_argument("--period", type=float, help="control period (s); 0 = continuous")
    p.add_argument("--gain", type=float, help="lambda (1/s)")
    p.add_argument("--depth", type=float, help="desired depth Z* (m)")
    p.add_argument("--initial-distance", type=float, help="initial distance to the plane D(0) (m)")
    p.add_argument(
        "--initial-tilt", type=float, nargs=2, metavar=("AX", "AY"), help="initial alpha_x, alpha_y (deg, Appendix A)"
    )
    p.add_argument("--seed", type=int, help="seed of the pixel noise and the lost frames (0 .. 2^32 - 1)")


def _add_model_args(p) -> None:
    """The estimated sensor model and the origin of s*."""
    p.add_argument(
        "--sensor",
        metavar="SENSOR.yaml|nominal|true",
        help="estimated sensor model used by the features, the plane estimate and s* (ptp-drake calibrate "
        "writes one; nominal: the ideal cross, true: the scenario's); the world keeps the scenario's sensor",
    )
    p.add_argument(
        "--desired",
        choices=list(DESIRED),
        default="image",
        help="s* from the image at the desired pose (the paper) or from the sensor model alone "
        "(without --sensor: the nominal model)",
    )


def _scenario_from_args(args):
    from ..config import load_scenario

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
    if args.latency is not None:
        sc.faults.latency_frames = args.latency
    if args.drop_rate is not None:
        sc.faults.drop_rate = args.drop_rate
    if getattr(args, "spot_timeout", None) is not None:
        sc.sensing.spot_timeout = args.spot_timeout
    if sc.period == 0:
        sc.pixel_noise_std = 0.0  # noise is sampled at the control period
    return sc.validate()


def simulate_main(args) -> int:
    """Run ``ptp-drake simulate``; exit 0 if converged, 1 otherwise, 130 if interrupted (outputs then incomplete)."""
    from ..sensor import resolve_sensor
    from ..simulate import SIMULATE_FILES, simulate, write_outputs

    sc = _scenario_from_args(args)
    if args.spot_timeout is not None and args.sensing != "rendered":
        raise ConfigError("--spot-timeout: applies to --sensing rendered only")
    if args.save_frames < 0 or (args.save_frames and args.sensing != "rendered"):
        raise ConfigError(
            f"--save-frames: a count >= 0 of rendered frames (needs --sensing rendered), got {args.save_frames}"
        )
    model = resolve_sensor(args.sensor, sc)
    if args.meshcat_html is not None and args.plant != "arm":
        raise ConfigError("--meshcat-html: the Meshcat view needs --plant arm")
    meshcat = None
    if args.meshcat_html is not None:  # a relative FILE is inside --out; checked first, nothing created if bad
        meshcat = check_output_file(Path(args.out) / args.meshcat_html, "--meshcat-html")
    out = check_output_dir(args.out, "--out")
    kwargs = {}
    if args.plant == "arm":
        from ..arm.model import ArmConfig

        kwargs = dict(
            arm_mode=args.arm_mode,
            arm_config=ArmConfig(limits=args.limits, on_limit=args.on_limit),
            meshcat_html=meshcat,
        )
    result = simulate(
        sc, args.features, args.law, args.plant, model=model, desired=args.desired, sensing=args.sensing,
        save_frames=args.save_frames, **kwargs,
    )  # fmt: skip
    remove_stale(out, SIMULATE_FILES)  # the folder holds only this run's files; summary.json comes last
    write_outputs(result, out, plots=not args.no_plots)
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
    if result.reason == "interrupted":
        print(f"ptp-drake simulate: {s['message']}; {out} holds the incomplete run", file=sys.stderr)
        return EXIT_INTERRUPTED
    if not result.converged:
        print(f"ptp-drake simulate: run ended: {s['reason']}: {s['message']}", file=sys.stderr)
    return 0 if result.converged else 1


class _SubcommandParser(argparse.ArgumentParser):
    """A sub-command's parser: its ``--help`` shows the defaults (:class:`DefaultsHelpFormatter`)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        super().__init__(*args, **kwargs)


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
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_SubcommandParser)
    _add_simulate(sub)
    for mod_name in COMMAND_MODULES:
        mod = importlib.import_module(f"{__package__}.{mod_name}")
        for name in dir(mod):
            if name.startswith("add_") and name.endswith("_parser"):
                getattr(mod, name)(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parse and run one command: exit 0 (success), 1 (a run that did not converge), 2 (bad input, one
    ``ptp-drake <command>: error: ...`` line on stderr), 130 (Ctrl-C: one line, outputs marked incomplete)."""
    try:
        args = build_parser().parse_args(argv)  # imports every command (and Drake)
    except KeyboardInterrupt:
        print("ptp-drake: interrupted before any work", file=sys.stderr)
        return EXIT_INTERRUPTED
    try:
        if args.command == "simulate":
            return simulate_main(args)
        return args.func(args)
    except ConfigError as exc:
        print(f"ptp-drake {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ptp-drake {args.command}: interrupted; outputs of this run are incomplete", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ImportError as exc:  # Ctrl-C while a Drake extension module initialises surfaces as ImportError
        if not caused_by_interrupt(exc):
            raise
        print(f"ptp-drake {args.command}: interrupted before any work", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
