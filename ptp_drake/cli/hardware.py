"""``ptp-drake servo``, ``cell``, ``replay`` and ``camera``: the two halves of the arm loop over LCM (docs/hardware.md)."""

from __future__ import annotations

import sys
from pathlib import Path

from ..choices import ARM_MODES, DESIRED, LAWS
from ..config.run import RunConfig
from ..errors import ConfigError
from ..features import FEATURE_SETS
from ..outputs import check_output_dir, check_output_file, output_path_arg, remove_stale

#: Exit code of a run stopped by Ctrl-C (as cli/main.py).
EXIT_INTERRUPTED = 130
#: LCM's receive buffer for udpm:// URLs without one: a 782x582 grey frame (455 kB) exceeds the default.
RECV_BUF_SIZE = 4194304


def lcm_url(url: str) -> str:
    """``url`` with ``recv_buf_size`` added to a udpm:// URL that has none (ConfigError unless udpm:// or memq://)."""
    if not isinstance(url, str) or not url.startswith(("udpm://", "memq://")):
        raise ConfigError(f"--lcm-url: expected udpm://GROUP:PORT?ttl=N or memq://, got {url!r}")
    if url.startswith("udpm://") and "recv_buf_size" not in url:
        url += ("&" if "?" in url else "?") + f"recv_buf_size={RECV_BUF_SIZE}"
    return url


def _add_common(p, out: bool = True) -> None:
    p.add_argument("--lcm-url", required=True, help="LCM URL: udpm://239.x.y.z:PORT?ttl=0 between processes, memq://")
    p.add_argument("--channel-suffix", default="", help="appended to each channel name (as Drake's LcmBuses)")
    p.add_argument("--config", metavar="RUN.yaml", help="a run file (run.yaml): the arm (model, limits) and the rest")
    p.add_argument("--scenario", help="built-in scenario or a Scenario YAML file (default: --config's, else ideal)")


def add_servo_parser(sub) -> None:
    """``ptp-drake servo``: detection, features, control law and differential IK on a real cell's messages."""
    p = sub.add_parser("servo", help="servo a real (or simulated) cell over LCM: statuses and images in, commands out")
    _add_common(p)
    p.add_argument("--features", choices=list(FEATURE_SETS), help="feature set (default: --config's, else corrected)")
    p.add_argument("--law", choices=list(LAWS), help="control law (default: --config's, else constant)")
    p.add_argument("--sensor", metavar="SENSOR.yaml|nominal|true", help="estimated sensor model (as simulate)")
    p.add_argument("--desired", choices=list(DESIRED), help="origin of s* (as simulate)")
    p.add_argument("--duration", type=float, help="cell time (s) of the run (default: the scenario's)")
    p.add_argument("--status-timeout", type=float, default=0.05, help="hold and end with status_lost after (s)")
    p.add_argument("--status-period", type=float, default=0.005, help="the cell's status period (s): a command "
                   "moves at most velocity limit x this from the measured position")  # fmt: skip
    p.add_argument("--image-timeout", type=float, help="hold and end with image_lost after (s; default: 3 periods)")
    p.add_argument("--wait", type=float, default=10.0, help="longest wait for the first status and frame (s)")
    p.add_argument("--record", type=output_path_arg, metavar="LOG", help="write every message to an LCM log file")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--out", required=True, type=output_path_arg, help="output directory")
    p.set_defaults(func=servo_main)


def add_cell_parser(sub) -> None:
    """``ptp-drake cell``: the simulated arm, panel, lasers and rendered camera answering the servo's commands."""
    p = sub.add_parser("cell", help="the simulated cell (arm, panel, lasers, rendered camera) over LCM, in real time")
    _add_common(p)
    p.add_argument("--arm-mode", choices=list(ARM_MODES), default="kinematic", help="joints follow the command "
                   "at the status period (kinematic) or a 1 ms MultibodyPlant tracks it (dynamic)")  # fmt: skip
    p.add_argument("--duration", type=float, default=float("inf"), help="cell time (s) to run (default: until Ctrl-C)")
    p.add_argument("--compression", choices=["none", "zlib", "png", "jpeg"], default="none", help="image compression")
    p.add_argument("--status-period", type=float, default=0.005, help="status period (s), 0.002-0.01 (500-100 Hz)")
    p.add_argument("--realtime-rate", type=float, default=1.0, help="cell time per wall time (Simulator target "
                   "real-time rate; below 1 on a machine too slow to render at the camera rate)")  # fmt: skip
    p.set_defaults(func=cell_main)


def add_replay_parser(sub) -> None:
    """``ptp-drake replay``: a recorded servo run (``servo --record``) through detection, features and control."""
    p = sub.add_parser("replay", help="recompute the commands of a recorded servo run (servo --record LOG) offline")
    p.add_argument("log", type=Path, metavar="LOG", help="the LCM log of ptp-drake servo --record")
    p.add_argument("--channel-suffix", default="", help="the recorded channels' suffix")
    p.add_argument("--config", metavar="RUN.yaml", help="the run (the run.yaml the recorded servo wrote)")
    p.add_argument("--scenario", help="built-in scenario or a Scenario YAML file (default: --config's, else ideal)")
    p.add_argument("--features", choices=list(FEATURE_SETS), help="feature set (default: --config's, else corrected)")
    p.add_argument("--law", choices=list(LAWS), help="control law (default: --config's, else constant)")
    p.add_argument("--sensor", metavar="SENSOR.yaml|nominal|true", help="estimated sensor model (as simulate)")
    p.add_argument("--desired", choices=list(DESIRED), help="origin of s* (as simulate)")
    p.add_argument("--status-period", type=float, default=0.005, help="as the recorded servo's --status-period")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--out", required=True, type=output_path_arg, help="output directory")
    p.set_defaults(func=replay_main)


def replay_main(args) -> int:
    """``ptp-drake replay``: writes the servo's outputs and commands.csv (utime, |recomputed - recorded| rad)."""
    from ..hardware.loop import ServoSettings, replay_log
    from ..outputs import atomic_write_text
    from ..simulate import SIMULATE_FILES, write_outputs

    if not Path(args.log).is_file():
        raise ConfigError(f"LOG: {args.log} does not exist")
    run = hardware_run(args, features=args.features, law=args.law, desired=args.desired)
    settings = ServoSettings(suffix=args.channel_suffix, status_period=args.status_period)
    out = check_output_dir(args.out, "--out")
    result, diffs = replay_log(run, Path(args.log), settings.validate(run.scenario.period))
    remove_stale(out, SIMULATE_FILES + ("commands.csv",))
    text = "utime,max_abs_difference_rad\n" + "".join(f"{int(u)},{d:.6g}\n" for u, d in diffs)
    atomic_write_text(out / "commands.csv", text)
    write_outputs(result, out, plots=not args.no_plots)
    worst = result.extra["max_command_difference_rad"]
    print(f"replay {args.log}: {len(diffs)} commands, largest difference {worst if worst is not None else 0:.3g} rad")
    return 0


def add_camera_parser(sub) -> None:
    """``ptp-drake camera``: a camera (cv2.VideoCapture) as the cell's PTP_CAMERA_IMAGES."""
    p = sub.add_parser("camera", help="publish the frames of a camera device or a video file on PTP_CAMERA_IMAGES")
    p.add_argument("--source", required=True, help="a camera device index (0, 1, ...) or a video file")
    p.add_argument("--lcm-url", required=True, help="LCM URL: udpm://239.x.y.z:PORT?ttl=0")
    p.add_argument("--channel-suffix", default="", help="appended to the channel name (as Drake's LcmBuses)")
    p.add_argument("--rate", type=float, default=25.0, help="frames per second published (Hz)")
    p.add_argument("--compression", choices=["none", "zlib", "png", "jpeg"], default="none", help="image compression")
    p.add_argument("--frames", type=int, default=0, help="stop after N frames (0: at the end of the source)")
    p.set_defaults(func=camera_main)


def camera_main(args) -> int:
    """``ptp-drake camera``: grey frames stamped with time.time() at capture, paced at --rate; exit 0 at the end."""
    import time

    import cv2
    from pydrake.lcm import DrakeLcm

    from ..hardware.messages import channel_names, image_message

    if not 0 < args.rate <= 1000:
        raise ConfigError(f"--rate: must be in (0, 1000] Hz, got {args.rate}")
    source = int(args.source) if str(args.source).isdigit() else args.source
    if not isinstance(source, int) and not Path(source).is_file():
        raise ConfigError(f"--source: {source} is neither a device index nor a video file")
    capture = cv2.VideoCapture(source)
    if not capture.isOpened():
        raise ConfigError(f"--source: OpenCV cannot open {source}")
    lcm, channel = DrakeLcm(lcm_url(args.lcm_url)), channel_names(args.channel_suffix)["images"]
    t0, k = time.time(), 0
    while args.frames <= 0 or k < args.frames:
        time.sleep(max(0.0, t0 + k / args.rate - time.time()))
        ok, frame = capture.read()
        if not ok:
            break
        grey = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        lcm.Publish(channel, image_message(int(time.time() * 1e6), grey, args.compression).encode())
        k += 1
    capture.release()
    print(f"camera {source}: {k} frames at {args.rate:g} Hz on {channel}")
    return 0


def hardware_run(args, **fields) -> RunConfig:
    """The run of a servo / cell: --config (or RunConfig's defaults), --scenario, the flags; on the rendered arm."""
    from ..config import load_scenario
    from ..config.run import apply_overrides, load_run

    run = load_run(args.config) if args.config is not None else RunConfig()
    if args.scenario is not None or args.config is None:
        run.scenario = load_scenario(args.scenario or "ideal")
    overrides = {k: v for k, v in fields.items() if v is not None}
    run = apply_overrides(run, {**overrides, "plant": "arm", "sensing": "rendered"})
    if getattr(args, "sensor", None) is not None:
        run = run.with_sensor(args.sensor)
    return run.validate()


def servo_main(args) -> int:
    """``ptp-drake servo``: exit 0 converged, 1 otherwise (status_lost, image_lost, spot_lost, ...), 130 Ctrl-C."""
    from ..hardware.loop import ServoSettings, run_servo_lcm
    from ..simulate import SIMULATE_FILES
    from .main import end_of_run, holds_complete_run, write_run

    run = hardware_run(args, features=args.features, law=args.law, desired=args.desired)
    settings = ServoSettings(
        lcm_url(args.lcm_url), args.channel_suffix, args.status_timeout, args.status_period, args.image_timeout,
        args.wait, args.duration,
    ).validate(run.scenario.period)  # fmt: skip
    if args.record is not None:
        settings.record = check_output_file(args.record, "--record")
    out = check_output_dir(args.out, "--out", create=False)
    result = run_servo_lcm(run, settings)
    s = result.summary()
    if result.reason == "interrupted" and holds_complete_run(out):
        print(f"ptp-drake servo: {s['message']}; a hold was published; {out} keeps its previous complete run",
              file=sys.stderr)  # fmt: skip
        return EXIT_INTERRUPTED
    write_run(result, out, SIMULATE_FILES, args.no_plots)
    print(
        f"servo {s['features']} / {s['law']} / {s['scenario']}: {s['reason']} after {s['sim_time_s']:.2f} s, "
        f"{s['statuses']} statuses, {s['frames']} frames -> {out}"
    )
    return end_of_run("servo", result, out, "; a hold was published")


def cell_main(args) -> int:
    """``ptp-drake cell``: exit 0 at --duration, 1 when the simulated scene fails, 130 on Ctrl-C."""
    from ..hardware.loop import run_cell_lcm

    run = hardware_run(args, arm_mode=args.arm_mode)
    if not args.duration > 0:
        raise ConfigError(f"--duration: must be > 0 s, got {args.duration}")
    if not 0.002 <= args.status_period <= 0.01:
        raise ConfigError(f"--status-period: must be in [0.002, 0.01] s (500-100 Hz), got {args.status_period}")
    if not 0 < args.realtime_rate <= 100:
        raise ConfigError(f"--realtime-rate: must be in (0, 100], got {args.realtime_rate}")
    print(f"cell {run.scenario.name} ({run.arm_mode}) on {args.lcm_url}", flush=True)
    reason, t = run_cell_lcm(
        run,
        lcm_url(args.lcm_url),
        suffix=args.channel_suffix,
        duration=args.duration,
        compression=args.compression,
        realtime_rate=args.realtime_rate,
        status_period=args.status_period,
    )
    print(f"cell ended: {reason} at t = {t:.3f} s", file=sys.stderr if reason != "time_limit" else sys.stdout)
    return {"time_limit": 0, "interrupted": EXIT_INTERRUPTED}.get(reason, 1)


__all__ = ["add_camera_parser", "add_cell_parser", "add_replay_parser", "add_servo_parser", "lcm_url"]
