"""Command line: ``ptp-drake simulate | stability | table2 | maps | reproduce | campaign | detect``."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses as dc
import importlib
import json
import os
import select
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..choices import ARM_MODES, DESIRED, FEEDFORWARDS, LAWS, ON_LIMIT, PLANTS, SENSING
from ..config import MAX_LATENCY_FRAMES, SCENARIO_NAMES
from ..config.camera_file import CAMERA_HELP
from ..config.run import MAX_RENDER_PIXELS, MAX_RENDER_SIDE, MAX_SAVED_FRAME_BYTES, MAX_SAVED_FRAMES, RunConfig
from ..config.scenario import MAX_SAMPLES
from ..errors import ConfigError
from ..features import FEATURE_SETS
from ..outputs import check_output_dir, check_output_file, inside, output_path_arg, staged_dir
from ..validation import seed_arg
from .interrupt import caused_by_interrupt

#: Exit code of a run stopped by Ctrl-C (128 + SIGINT), as shells report it.
EXIT_INTERRUPTED = 130
#: Exit code when stdout is a pipe whose reader has gone (``ptp-drake table2 | head -1``): 128 + SIGPIPE, what
#: a shell reports for ``cat`` or ``seq`` in the same place, so ``set -o pipefail`` treats ptp-drake like them.
EXIT_BROKEN_PIPE = 141

#: Modules of this package that register sub-commands (each defines ``add_<name>_parser``).
COMMAND_MODULES = ("stability", "maps", "reproduce", "calibrate", "campaign", "detect", "hardware", "design")


#: The flags of ``simulate`` and the RunConfig field each one sets (a dotted path). A flag left out leaves the
#: field as the run has it (RunConfig's default, or ``--config``'s file), so defaults live in RunConfig alone.
RUN_FLAGS = {
    "features": "features",
    "law": "law",
    "feedforward": "feedforward",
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
    "layout": "scenario.cross.layout",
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
    _add(p, "--feedforward", "constant law: estimate of the target motion de/dt it cancels (docs/tracking.md)",
         choices=list(FEEDFORWARDS))  # fmt: skip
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
        "a relative FILE is inside --out (it may not leave it: ../x.html is refused), an absolute one anywhere",
    )


def _add_sensing_args(p) -> None:
    """``--sensing`` and the rendered loop's options."""
    _add(p, "--sensing", "pixels from the geometry (analytic) or from frames rendered by Drake, formed and "
         "detected (rendered)", choices=list(SENSING))  # fmt: skip
    _add(p, "--spot-timeout", "rendered: end with spot_lost when a spot stays lost longer than S seconds",
         type=float, metavar="S")  # fmt: skip
    _add(p, "--save-frames", "rendered: write N frames (evenly spread, plus the last) with the detections to "
         f"OUT/frames/; at most the run's frames, {MAX_SAVED_FRAMES} and {MAX_SAVED_FRAME_BYTES >> 30} GiB of images "
         f"(the camera's width x height bytes each); the rendered camera takes at most {MAX_RENDER_SIDE} px a side "
         f"and {MAX_RENDER_PIXELS:,} px", type=int, metavar="N")  # fmt: skip


def _add_overrides(p) -> None:
    """Scenario fields that ``simulate`` can override."""
    _add(p, "--duration", f"simulated time (s); at most {MAX_SAMPLES:,} control periods (40 ms periods if "
         "continuous)", type=float)  # fmt: skip
    _add(p, "--period", "control period (s), at most --duration; 0 = continuous", type=float)
    _add(p, "--gain", "lambda (1/s)", type=float)
    _add(p, "--depth", "desired depth Z* (m)", type=float)
    _add(p, "--initial-distance", "initial distance to the plane D(0) (m)", type=float)
    _add(p, "--initial-tilt", "initial alpha_x, alpha_y (deg, Appendix A)", type=float, nargs=2, metavar=("AX", "AY"))
    _add(p, "--seed", "seed of the pixel noise and the lost frames (0 .. 2^32 - 1)", type=int)
    _add(p, "--latency", "image latency in control periods: the command comes from the image of N periods ago "
         f"(0 .. {MAX_LATENCY_FRAMES})", type=int, metavar="N")  # fmt: skip
    _add(p, "--drop-rate", "probability that a frame is lost (0 <= P < 1, seeded); the controller keeps its last "
         "command", type=float, metavar="P")  # fmt: skip
    p.add_argument("--surface", type=surface_arg, metavar="FILE.yaml", help="the part the lasers hit: a YAML "
                   "SurfaceConfig (kind plane|sphere|cylinder|mesh, radius, concave, axis, file, ...; docs/surfaces.md)"
                   " (default: the scenario's)")  # fmt: skip
    p.add_argument("--layout", type=layout_arg, metavar="FILE.yaml", help="the sensor's lasers: a YAML laser layout "
                   "(lasers: [{point, direction}, ...] in the sensor frame, N >= 3) or a sensor file's cross.layout; "
                   "the scenario's mount pose stays (docs/layouts.md) (default: the scenario's)")  # fmt: skip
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


def layout_arg(text: str):
    """``argparse`` type of ``--layout FILE.yaml``: the file's LaserLayout (config.run.load_layout); a bad file is a
    one-line usage error (exit 2)."""
    from ..config.run import load_layout

    try:
        return load_layout(text)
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
    p.add_argument(
        "--camera",
        metavar="CAMERA.yaml",
        help=CAMERA_HELP,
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
    if args.camera is not None:
        run = run.with_camera(args.camera)
    check_applicable("simulate", args, run)
    return run.validate()


@dc.dataclass(frozen=True)
class Applies:
    """An option that applies in some modes only: ``when(args, context)`` is True where it does.

    ``context`` is what the command resolved before checking (``simulate``: the RunConfig with ``--config``
    and every flag merged, so ``--plant arm`` from a run file counts), None for the other commands.
    """

    flag: str
    when: Callable[[Any, Any], bool]
    reason: str


def _arm(args, run) -> bool:
    return run.plant == "arm"


#: Per command, the options that apply in some modes only; one given outside them is refused with the reason
#: (exit 2, before any work). A command adds a row here: ``Applies("--flag", lambda args, ctx: ..., "why")``.
APPLICABLE: dict[str, tuple[Applies, ...]] = {
    "simulate": (
        Applies("--arm-mode", _arm, "applies to --plant arm only (the free camera has no joints)"),
        Applies("--limits", _arm, "applies to --plant arm only (the free camera has no joint limits)"),
        Applies(
            "--on-limit",
            lambda a, run: run.plant == "arm" and run.arm.limits,
            "applies to --plant arm with --limits only (what to do when a joint limit binds)",
        ),
        Applies("--meshcat-html", _arm, "the Meshcat view needs --plant arm"),
        Applies("--spot-timeout", lambda a, run: run.sensing == "rendered", "applies to --sensing rendered only"),
    ),
}


#: Each command's option defaults (filled by :func:`build_parser`): an option whose value differs was given.
_DEFAULTS: dict[str, dict[str, Any]] = {}


def given(command: str, args, flag: str) -> bool:
    """True if ``flag`` of ``command`` was given: its value is not the parser's default (``--no-limits``, whose
    default is None, counts; a value equal to the default is indistinguishable and harmless)."""
    dest = flag.lstrip("-").replace("-", "_")
    value = getattr(args, dest, None)
    if command not in _DEFAULTS:  # args not from build_parser's parser
        return value is not None and value is not False
    return value != _DEFAULTS[command].get(dest)


def check_applicable(command: str, args, context=None) -> None:
    """ConfigError for the first option of ``APPLICABLE[command]`` given where it does not apply."""
    for rule in APPLICABLE.get(command, ()):
        if given(command, args, rule.flag) and not rule.when(args, context):
            raise ConfigError(f"{rule.flag}: {rule.reason}")


def _meshcat_target(args, out: Path) -> Path | None:
    """``--meshcat-html``'s final path: a relative FILE inside ``--out`` (never outside), checked, nothing created."""
    if args.meshcat_html is None:
        return None
    target = inside(out, args.meshcat_html, "--meshcat-html")
    if target.is_dir():
        raise ConfigError(f"--meshcat-html: {args.meshcat_html} is a directory; give a file name")
    if out not in target.parents:
        check_output_file(target, "--meshcat-html")
    return target


def holds_complete_run(out: Path) -> bool:
    """True if ``out`` holds a complete simulate run (its summary.json says ``"complete": true``)."""
    try:
        return json.loads((out / "summary.json").read_text()).get("complete") is True
    except (OSError, ValueError, AttributeError):
        return False


def simulate_main(args) -> int:
    """Run ``ptp-drake simulate``; exit 0 if converged, 1 otherwise, 130 if interrupted.

    Nothing is created before the run: its files are built in a stage and moved into ``--out`` when all are
    written (outputs.staged_dir), so a failure or Ctrl-C while writing leaves the previous run; an interrupted
    run replaces no complete one (it is written, ``"complete": false``, only into a new or incomplete ``--out``).
    """
    from ..simulate import SIMULATE_FILES, simulate

    run = run_from_args(args)
    out = check_output_dir(args.out, "--out", create=False)
    html = _meshcat_target(args, out)
    with tempfile.TemporaryDirectory(prefix="ptp-drake-meshcat-") as rec_dir:
        result = simulate(run, meshcat_html=Path(rec_dir) / "recording.html" if html else None)
        s = result.summary()
        if result.reason == "interrupted" and holds_complete_run(out):
            print(f"ptp-drake simulate: {s['message']}; {out} keeps its previous complete run", file=sys.stderr)
            return EXIT_INTERRUPTED
        try:
            write_run(result, out, SIMULATE_FILES, args.no_plots, html, Path(rec_dir) / "recording.html")
        except KeyboardInterrupt:
            print(f"ptp-drake simulate: interrupted while writing; {out} is as it was", file=sys.stderr)
            return EXIT_INTERRUPTED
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
    return end_of_run("simulate", result, out)


def end_of_run(command: str, result, out: Path, note: str = "") -> int:
    """The exit code of a run (0 converged, 1 ended otherwise, 130 interrupted) after its one stderr line
    (simulate, servo)."""
    s = result.summary()
    if result.reason == "interrupted":
        print(f"ptp-drake {command}: {s['message']}{note}; {out} holds the incomplete run", file=sys.stderr)
        return EXIT_INTERRUPTED
    if not result.converged:
        print(f"ptp-drake {command}: run ended: {s['reason']}: {s['message']}", file=sys.stderr)
    return 0 if result.converged else 1


def write_run(
    result, out: Path, files, no_plots: bool, html: Path | None = None, recording: Path | None = None
) -> None:
    """A run's files into a stage swapped into ``out`` (summary.json last), the Meshcat recording beside them
    (simulate, servo): a failure or Ctrl-C while writing leaves ``out`` as it was."""
    from ..simulate import write_outputs

    owned = tuple(files)
    if html is not None:
        result.extra["meshcat_html"] = str(html)
        if out in html.parents:
            owned += (str(html.relative_to(out)),)
    with staged_dir(out, markers=("summary.json",), owned=owned) as stage:
        write_outputs(result, stage, plots=not no_plots)
        if html is not None and recording is not None and out in html.parents and recording.is_file():
            (stage / html.relative_to(out)).parent.mkdir(parents=True, exist_ok=True)
            shutil.move(recording, stage / html.relative_to(out))
    if html is not None and recording is not None and out not in html.parents and recording.is_file():
        tmp = html.with_name(f".{html.name}.tmp")
        shutil.move(recording, tmp)
        os.replace(tmp, html)


class UsageError(Exception):
    """An argparse error (unknown option, bad value, missing argument): printed as one line by :func:`main`."""


class _Parser(argparse.ArgumentParser):
    """The parsers of ``ptp-drake``: an error raises UsageError (one line, no usage block) instead of exiting."""

    def error(self, message: str):
        raise UsageError(message)


class _SubcommandParser(_Parser):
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
    parser = _Parser(prog="ptp-drake", description=__doc__, formatter_class=DefaultsHelpFormatter)
    # every sub-command's --help shows the defaults
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_SubcommandParser)
    _add_simulate(sub)
    for mod_name in COMMAND_MODULES:
        mod = importlib.import_module(f"{__package__}.{mod_name}")
        for name in dir(mod):
            if name.startswith("add_") and name.endswith("_parser"):
                getattr(mod, name)(sub)
    for name, p in sub.choices.items():
        _shared_types(p)
        _DEFAULTS[name] = {a.dest: a.default for a in p._actions}
    return parser


def _shared_types(p: argparse.ArgumentParser) -> None:
    """Every command's ``--seed`` takes validation.seed_arg (0 .. 2^32 - 1, one line otherwise) and says so."""
    for action in p._actions:
        if action.dest == "seed":
            action.type = seed_arg
            if action.help and "2^32" not in action.help:
                action.help += " (0 .. 2^32 - 1)"


def one_line(text: str) -> str:
    """``text`` on one line: its lines joined with "; " (a YAML or Drake message may span several)."""
    return "; ".join(ln.strip() for ln in str(text).splitlines() if ln.strip())


def _command_of(argv: list[str] | None) -> str | None:
    """The sub-command named in ``argv`` (for the prefix of an argparse error), None if there is none."""
    names = {"simulate", *_COMMANDS}
    return next((a for a in (sys.argv[1:] if argv is None else argv) if a in names), None)


#: Sub-command names, filled by :func:`main` from the parser.
_COMMANDS: set[str] = set()


def main(argv: list[str] | None = None) -> int:
    """Parse and run one command: exit 0 (success), 1 (a run that did not converge), 2 (bad input, one
    ``ptp-drake <command>: error: ...`` line on stderr), 130 (Ctrl-C: one line, outputs marked incomplete),
    141 (stdout closed by its reader, ``| head``: nothing more is printed)."""
    try:
        rc = _main(argv)
        sys.stdout.flush()  # inside the try: a closed pipe shows here, not at interpreter exit
        return rc
    except BrokenPipeError:
        if not stdout_closed():
            raise
        _silence_stdout()
        return EXIT_BROKEN_PIPE


def stdout_closed() -> bool:
    """True if stdout is a pipe or socket whose reader has gone (poll reports an error on it)."""
    try:
        fd = sys.stdout.fileno()
        poller = select.poll()
        poller.register(fd, select.POLLOUT)
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poller.poll(0))
    except (AttributeError, OSError, ValueError):
        return False


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so the interpreter's final flush does not raise again."""
    with contextlib.suppress(AttributeError, OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def _main(argv: list[str] | None) -> int:
    parser = None
    try:
        parser = build_parser()  # imports every command (and Drake)
        _COMMANDS.update(next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices)
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print("ptp-drake: interrupted before any work", file=sys.stderr)
        return EXIT_INTERRUPTED
    except UsageError as exc:
        command = _command_of(argv)
        print(f"ptp-drake{' ' + command if command else ''}: error: {one_line(str(exc))}", file=sys.stderr)
        raise SystemExit(2) from None  # as argparse exits, after one line instead of the usage block
    try:
        if args.command == "simulate":
            return simulate_main(args)
        check_applicable(args.command, args)
        return args.func(args)
    except ConfigError as exc:
        print(f"ptp-drake {args.command}: error: {one_line(str(exc))}", file=sys.stderr)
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
