"""``ptp-drake campaign``: thousands of closed-loop runs over calibration, noise and start-pose distributions."""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from ..campaign.executor import SCHEDULER_TIMEOUT_S, available_cores
from ..campaign.spec import MAX_CHUNK_SIZE, MAX_CHUNKS, MAX_ROWS
from ..choices import CAMPAIGN_ROUTES, LAWS, SENSING
from ..config.camera_file import CAMERA_HELP
from ..errors import ConfigError
from ..features import FEATURE_SETS
from ..outputs import check_output_dir, output_path_arg

#: Command-line options that map one-to-one onto CampaignSpec fields (dest -> field).
_FIELDS = {
    "features": "features",
    "law": "laws",
    "scenario": "scenario",
    "camera": "camera",
    "runs": "runs",
    "seed": "seed",
    "translation_std": "translation_std",
    "rotation_std": "rotation_std",
    "direction_std": "direction_std",
    "intrinsics_std": "intrinsics_std",
    "distortion_std": "distortion_std",
    "noise": "noise",
    "max_tilt": "max_tilt",
    "distance": "distance",
    "duration": "duration",
    "latency_frames": "latency_frames",
    "drop_rate": "drop_rate",
    "sensing": "sensing",
    "route": "route",
    "workers": "workers",
    "scheduler": "scheduler",
    "chunk_size": "chunk_size",
    "surface": "surface",
}


def add_campaign_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``campaign`` (run, resume or replay a robustness campaign).

    Args:
        subparsers: the ``add_subparsers`` object of ``ptp-drake``.
    Returns:
        The sub-parser.
    """
    p = subparsers.add_parser(
        "campaign",
        help="robustness campaign: N runs per feature set x law over drawn calibration errors, noise and start poses",
    )
    p.add_argument("--config", type=Path, help="YAML campaign file (CampaignSpec fields); options below override it")
    p.add_argument("--features", nargs="+", choices=list(FEATURE_SETS), metavar="F", help="feature sets")
    p.add_argument("--law", nargs="+", choices=list(LAWS), metavar="L", help="control laws (constant, current)")
    p.add_argument("--scenario", help="base scenario: a built-in name or a Scenario YAML file (default ideal)")
    p.add_argument("--camera", metavar="CAMERA.yaml", help=CAMERA_HELP)
    p.add_argument(
        "--runs",
        type=int,
        metavar="N",
        help=f"runs per feature set x law; runs x feature sets x laws <= {MAX_ROWS:,} (runs.csv is assembled in "
        "memory, about 2.5 kB a row)",
    )
    p.add_argument("--seed", type=int, metavar="K", help="campaign seed; run i draws from SeedSequence([K, i])")
    p.add_argument("--translation-std", type=float, metavar="M", help="cross translation deviation per axis (m)")
    p.add_argument("--rotation-std", type=float, metavar="DEG", help="cross roll/pitch/yaw deviation (deg)")
    p.add_argument("--direction-std", type=float, metavar="DEG", help="per-laser direction error deviation (deg)")
    p.add_argument(
        "--intrinsics-std", type=float, metavar="REL", help="deviation of K_u, K_v, U_0, V_0 (eq. 68, relative)"
    )
    p.add_argument(
        "--distortion-std",
        type=float,
        nargs="+",
        metavar="D",
        help="absolute deviations of the estimated lens's K1 K2 P1 P2 K3 (or K1 ... K6), drawn per run and added to "
        "the scenario's estimate; the estimates 3 deviations off must be invertible over the image",
    )
    p.add_argument("--noise", type=float, metavar="PX", help="pixel noise deviation (px; default the scenario's)")
    p.add_argument("--max-tilt", type=float, metavar="DEG", help="initial alpha_x, alpha_y uniform in +-DEG")
    p.add_argument("--distance", type=float, nargs=2, metavar=("A", "B"), help="initial distance uniform in [A, B] m")
    p.add_argument("--duration", type=float, metavar="S", help="simulated time per run (s)")
    p.add_argument("--surface", metavar="FILE.yaml", help="the part every run meets (docs/surfaces.md; default: the "
                   "scenario's)")  # fmt: skip
    p.add_argument(
        "--latency", dest="latency_frames", type=int, metavar="N", help="fault: image latency in frames (every run)"
    )
    p.add_argument("--drop-rate", type=float, metavar="P", help="fault: probability of a lost frame (every run)")
    p.add_argument(
        "--sensing", choices=list(SENSING), help="analytic spots (default) or rendered, formed and detected frames"
    )
    p.add_argument("--route", choices=list(CAMPAIGN_ROUTES), help="default: batched where supported, else drake")
    _add_execution_args(p)
    p.add_argument(
        "--out",
        type=output_path_arg,
        help="output directory (runs.csv, summary.json, figures); with --replay: each replayed run as simulate "
        "writes it (OUT/<features>_<law>/run.yaml, ...)",
    )
    p.add_argument("--replay", type=Path, metavar="DIR", help="replay one run of the campaign in DIR through Drake")
    p.add_argument("--run", type=int, metavar="K", help="with --replay (only): the run index")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=campaign_main)
    return p


def _add_execution_args(p) -> None:
    """Where the chunks run, their size, and --resume."""
    ex = p.add_mutually_exclusive_group()
    ex.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help=f"local Dask worker processes, 0 .. the cores this process may use (here {available_cores()}: each "
        "worker is single-threaded; default: that many; 0: in this process)",
    )
    ex.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help=f"an existing Dask scheduler, tcp://HOST:PORT or tls://HOST:PORT; refused unless it answers as a Dask "
        f"scheduler with a worker within {SCHEDULER_TIMEOUT_S:g} s",
    )
    p.add_argument(
        "--chunk-size",
        type=int,
        metavar="N",
        help=f"runs per task, 0 .. {MAX_CHUNK_SIZE:,} (default 500 batched, 10 drake; at most {MAX_CHUNKS:,} "
        "chunks); a resumed campaign keeps its own",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the campaign in --out: every chunk is verified (checksums, range, rows) and each one that "
        "does not verify is run again",
    )


def spec_from_args(args):
    """The CampaignSpec of ``--config`` (if any) with the given options applied (validated)."""
    from ..campaign.spec import CampaignSpec, load_campaign

    spec = load_campaign(args.config) if args.config is not None else CampaignSpec()
    for dest, field in _FIELDS.items():
        v = getattr(args, dest)
        if v is not None:
            setattr(spec, field, list(v) if isinstance(v, list) else v)
    if args.scheduler is not None:
        spec.workers = None
    if args.workers is not None:
        spec.scheduler = None
    return spec.validate()


#: Options of a campaign run that do not apply to ``--replay`` (dest -> flag).
_RUN_ONLY = {d: "--" + d.replace("_", "-") for d in _FIELDS} | {
    "config": "--config",
    "resume": "--resume",
    "no_figures": "--no-figures",
    "quiet": "--quiet",
    "latency_frames": "--latency",
    "law": "--law",
}


def replay_main(args) -> int:
    """``--replay DIR --run K``: the stored rows of run K and the same draws through the Drake diagram
    (``--out``: each replayed run written as simulate writes it); the options of a campaign run are refused."""
    from ..campaign.replay import replay

    given = [flag for d, flag in _RUN_ONLY.items() if getattr(args, d) is not None and getattr(args, d) is not False]
    if given:
        raise ConfigError(
            f"replay: {', '.join(given)} {'does' if len(given) == 1 else 'do'} not apply to --replay DIR --run K "
            "(the campaign in DIR fixes them)"
        )
    if args.run is None:
        raise ConfigError("run: --replay DIR needs --run K")
    if args.out is not None:
        check_output_dir(args.out, "--out")
    for line in replay(args.replay, args.run, args.out):
        print(line)
    return 0


def campaign_main(args) -> int:
    """Run, resume or replay a campaign; 0 on success (ConfigError: exit 2 in cli.main)."""
    if args.replay is not None:
        return replay_main(args)
    if args.run is not None:
        raise ConfigError("run: --run K applies to --replay DIR only (the run of a campaign to replay)")
    from ..campaign.run import CampaignInterrupted, run_campaign, stored_spec

    if args.out is None:
        raise ConfigError("out: give --out DIR")
    execution = ("workers", "scheduler", "chunk_size")
    if args.resume and args.config is None and all(getattr(args, d) is None for d in _FIELDS if d not in execution):
        spec = stored_spec(args.out)  # --resume --out DIR alone: the stored campaign
        for d in execution:
            if getattr(args, d) is not None:
                setattr(spec, d, getattr(args, d))
        if args.scheduler is not None:
            spec.workers = None
        spec.validate()
    else:
        spec = spec_from_args(args)
    created = not Path(args.out).exists()
    args.out = check_output_dir(args.out, "--out")  # before any run: not a file, /proc or read-only
    try:
        summary = run_campaign(spec, args.out, resume=args.resume, progress=not args.quiet, figures=not args.no_figures)
    except ConfigError:
        if created and not (args.out / "campaign.json").exists():
            shutil.rmtree(args.out, ignore_errors=True)  # refused before any run: leave nothing behind
        raise
    except CampaignInterrupted as exc:
        print(
            f"ptp-drake campaign: interrupted; {exc.verified} of {exc.total} chunks are verified in {args.out}, "
            "continue with --resume",
            file=sys.stderr,
        )
        return 130
    for g in summary["groups"]:
        lo, hi = g["success_rate_wilson95"]
        print(
            f"{g['features']} / {g['law']} ({g['route']}): {g['converged']}/{g['runs']} converged "
            f"({100 * g['success_rate']:.1f} %, 95 % [{100 * lo:.1f}, {100 * hi:.1f}]); "
            f"reasons {json.dumps(g['reasons'])}"
        )
    print(f"campaign: {summary['wall_time_s']:.1f} s wall -> {args.out}", file=sys.stderr)
    return 0
