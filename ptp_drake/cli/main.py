"""Command line: ``ptp-drake simulate | stability | table2 | maps | reproduce | campaign | detect``."""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from ..choices import ARM_MODES, DESIRED, LAWS, ON_LIMIT, PLANTS, SENSING
from ..config import SCENARIO_NAMES
from ..config.run import RunConfig
from ..errors import ConfigError
from ..features import FEATURE_SETS
from ..outputs import check_output_dir, check_output_file, output_path_arg, remove_stale
from .interrupt import caused_by_interrupt

#: Exit code of a run stopped by Ctrl-C (128 + SIGINT), as shells report it.
EXIT_INTERRUPTED = 130

#: Modules of this package that register sub-commands (each defines ``add_<name>_parser``).
COMMAND_MODULES = ("stability", "maps", "reproduce", "calibrate", "campaign", "detect")


#: The flags of ``simulate`` and the RunConfig field each one sets (a dotted path). A flag left out leaves the
#: field as the run has it (RunConfig's default, or ``--config``'s file), so defaults live in RunConfig alone.
RUN_FLAGS = {
    "features": "features",
    "law": "law",
    "plant": "plant",
    "arm_mode": "arm_mode",
    "limits": "arm.limits",
    "on_limit": "arm.on_limit",
    "sensing": "sensing",
    "desired": "desired",
    "save_frames": "save_frames",
    "duration": "scenario.duration",
    "period": "scenario.period",
    "gain": "scenario.gain",
    "depth": "scenario.depth",
    "initial_distance": "scenario.initial_distance",
    "initial_tilt": "scenario.initial_tilt_deg",
    "seed": "scenario.seed",
    "latency": "scenario.faults.latency_frames",
    "drop_rate": "scenario.faults.drop_rate",
    "spot_timeout": "scenario.sensing.spot_timeout",
    "surface": "scenario.surface",
    "surface_radius": "surface_radius",
}

_DEFAULT_RUN = RunConfig()


def _default(field: str) -> str:
    """`` (default: X)`` for a help text, X the RunConfig default of the dotted ``field``."""
    v: object = _DEFAULT_RUN
    for part in field.split("."):
        v = getattr(v, part)
    if isinstance(v, bool):
        return " (default: on)" if v else " (default: off)"
    if isinstance(v, list):
        v = " ".join(f"{x:g}" for x in v)
    return f" (default: {v})"


def _add(p, flag: str, help: str, **kw) -> None:
    """A flag of RUN_FLAGS: default None (left out: the run's value), the RunConfig default in its help."""
    p.add_argument(flag, default=None, help=help + _default(RUN_FLAGS[flag[2:].replace("-", "_")]), **kw)


def _add_simulate(sub) -> None:
    p = sub.add_parser("simulate", help="simulate one servo run and write its CSV, JSON, run.yaml and figures")
    p.add_argument(
        "--config",
        metavar="RUN.yaml",
        help="a run file (the run.yaml a simulate writes beside summary.json); the options below override it",
    )
    p.add_argument(
        "--scenario",
        help="built-in scenario (" + ", ".join(SCENARIO_NAMES) + ") or a YAML file of a Scenario "
        "(default: --config's, else ideal)",
    )
    _add(p, "--features", "feature set", choices=list(FEATURE_SETS))
    _add(p, "--law", "control law (eqs. 26-33)", choices=list(LAWS))
    _add(p, "--plant", "free-flying camera or the 6-DOF arm (models/ptp_arm.urdf)", choices=list(PLANTS))
    _add_arm_args(p)
    _add_sensing_args(p)
    _add_overrides(p)
    _add_model_args(p)
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--out", required=True, type=output_path_arg, help="output directory")


def _add_arm_args(p) -> None:
    """The arm's options of ``simulate``: mode, limits, limit policy, Meshcat recording."""
    _add(p, "--arm-mode", "arm: exact joint-velocity integration or a 1 ms MultibodyPlant with torque control",
         choices=list(ARM_MODES))  # fmt: skip
    _add(p, "--limits", "arm: limit-aware differential IK (see --on-limit)", action=argparse.BooleanOptionalAction)
    _add(
        p, "--on-limit", "arm, with --limits: end the run with joint_limit when a limit binds (stop), or apply "
        "Drake's limit-respecting joint velocities and go on (saturate)", choices=list(ON_LIMIT),
    )  # fmt: skip
    p.add_argument(
        "--meshcat-html",
        type=output_path_arg,
        metavar="FILE",
        help="arm: save a Meshcat recording (arm, camera, laser rays and spots, panel) as HTML; "
        "a relative FILE is inside --out",
    )


def _add_sensing_args(p) -> None:
    """``--sensing`` and the rendered loop's options."""
    _add(p, "--sensing", "pixels from the geometry (analytic) or from frames rendered by Drake, formed and "
         "detected (rendered)", choices=list(SENSING))  # fmt: skip
    _add(p, "--spot-timeout", "rendered: end with spot_lost when a spot stays lost longer than S seconds",
         type=float, metavar="S")  # fmt: skip
    _add(p, "--save-frames", "rendered: write N frames (evenly spread, plus the last) with the detections to "
         "OUT/frames/", type=int, metavar="N")  # fmt: skip


def _add_overrides(p) -> None:
    """Scenario fields that ``simulate`` can override."""
    _add(p, "--duration", "simulated time (s)", type=float)
    _add(p, "--period", "control period (s); 0 = continuous", type=float)
    _add(p, "--gain", "lambda (1/s)", type=float)
    _add(p, "--depth", "desired depth Z* (m)", type=float)
    _add(p, "--initial-distance", "initial distance to the plane D(0) (m)", type=float)
    _add(p, "--initial-tilt", "initial alpha_x, alpha_y (deg, Appendix A)", type=float, nargs=2, metavar=("AX", "AY"))
    _add(p, "--seed", "seed of the pixel noise and the lost frames (0 .. 2^32 - 1)", type=int)
    _add(p, "--latency", "image latency in control periods: the command comes from the image of N periods ago "
         "(0 .. 50)", type=int, metavar="N")  # fmt: skip
    _add(p, "--drop-rate", "probability that a frame is lost (0 <= P < 1, seeded); the controller keeps its last "
         "command", type=float, metavar="P")  # fmt: skip
    p.add_argument("--surface", type=surface_arg, metavar="FILE.yaml", help="the part the lasers hit: a YAML "
                   "SurfaceConfig (kind plane|sphere|cylinder|mesh, radius, concave, axis, file, ...; docs/surfaces.md)"
                   " (default: the scenario's)")  # fmt: skip
    _add(p, "--surface-radius", "prior knowledge of a spherical part's radius R (m; negative: concave): the desired "
         "image is taken at Z* + (|R| - sqrt(R^2 - L^2)) (convex), so the surface on the axis ends at Z*",
         type=float, metavar="R")  # fmt: skip


def surface_arg(text: str):
    """``argparse`` type of ``--surface FILE.yaml``: the file's SurfaceConfig (config.surface.load_surface); a bad
    file is a one-line usage error (exit 2)."""
    from ..config.surface import load_surface

    try:
        return load_surface(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _add_model_args(p) -> None:
    """The estimated sensor model and the origin of s*."""
    p.add_argument(
        "--sensor",
        metavar="SENSOR.yaml|nominal|true",
        help="estimated sensor model used by the features, the plane estimate and s* (ptp-drake calibrate "
        "writes one; nominal: the ideal cross, true: the scenario's); the world keeps the scenario's sensor "
        "(default: the paper's ideal model)",
    )
    _add(p, "--desired", "s* from the image at the desired pose (the paper) or from the sensor model alone "
         "(without --sensor: the nominal model)", choices=list(DESIRED))  # fmt: skip


def run_from_args(args) -> RunConfig:
    """The validated RunConfig of ``simulate``'s arguments: ``--config`` (or RunConfig's defaults), ``--scenario``,
    then every flag given, merged in one place (config.run.apply_overrides)."""
    from ..config import load_scenario
    from ..config.run import apply_overrides, load_run

    run = load_run(args.config) if args.config is not None else RunConfig()
    if args.scenario is not None or args.config is None:
        run.scenario = load_scenario(args.scenario or "ideal")
    overrides: dict = {}
    for flag, field in RUN_FLAGS.items():
        value = getattr(args, flag)
        if value is None:
            continue
        *path, last = field.split(".")
        node = overrides
        for part in path:
            node = node.setdefault(part, {})
        node[last] = list(value) if isinstance(value, (list, tuple)) else value
    run = apply_overrides(run, overrides)
    if args.sensor is not None:
        run = run.with_sensor(args.sensor)
    if args.spot_timeout is not None and run.sensing != "rendered":
        raise ConfigError("--spot-timeout: applies to --sensing rendered only")
    if args.meshcat_html is not None and run.plant != "arm":
        raise ConfigError("--meshcat-html: the Meshcat view needs --plant arm")
    return run.validate()


def simulate_main(args) -> int:
    """Run ``ptp-drake simulate``; exit 0 if converged, 1 otherwise, 130 if interrupted (outputs then incomplete)."""
    from ..simulate import SIMULATE_FILES, simulate, write_outputs

    run = run_from_args(args)
    meshcat = None
    if args.meshcat_html is not None:  # a relative FILE is inside --out; checked first, nothing created if bad
        meshcat = check_output_file(Path(args.out) / args.meshcat_html, "--meshcat-html")
    out = check_output_dir(args.out, "--out")
    result = simulate(run, meshcat_html=meshcat)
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
