"""``ptp-drake design``: the laser layout of the ring family that best survives the tolerances of a file."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..campaign.executor import SCHEDULER_TIMEOUT_S, available_cores, check_scheduler_address
from ..choices import DESIGN_OBJECTIVES, LAWS
from ..errors import ConfigError
from ..features import FEATURE_SETS
from ..outputs import check_output_dir, output_path_arg

#: Most evaluations of one search.
MAX_BUDGET = 100_000


def add_design_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``design`` (search a laser layout for a tolerance box).

    Args:
        subparsers: the ``add_subparsers`` object of ``ptp-drake``.
    Returns:
        The sub-parser.
    """
    p = subparsers.add_parser(
        "design", help="search the laser layout (ring family: lasers, radius, aspect, rotation, slant, central "
        "beam) that best survives a tolerance box; verified on the Drake route beside the paper's cross"
    )  # fmt: skip
    p.add_argument("--tolerances", type=Path, required=True, metavar="T.yaml", help="tolerances and bounds (YAML, "
                   "docs/layouts.md)")  # fmt: skip
    p.add_argument("--features", choices=list(FEATURE_SETS), metavar="F", help="feature set (default: the file's)")
    p.add_argument("--law", choices=list(LAWS), metavar="L", help="control law (default: the file's)")
    p.add_argument("--objective", choices=DESIGN_OBJECTIVES, default="success", help="success rate, worst stability "
                   "margin or 95th-percentile final depth error")  # fmt: skip
    p.add_argument("--surface", metavar="FILE.yaml", help="the part every run meets (default: the scenario's)")
    p.add_argument("--budget", type=int, default=200, metavar="N", help=f"evaluations, 1 .. {MAX_BUDGET:,}")
    ex = p.add_mutually_exclusive_group()
    ex.add_argument("--workers", type=int, default=0, metavar="K", help=f"local Dask worker processes, 0 .. "
                    f"{available_cores()} (0: in this process)")  # fmt: skip
    ex.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler tcp://HOST:PORT (refused "
                    f"unless it answers with a worker within {SCHEDULER_TIMEOUT_S:g} s)")  # fmt: skip
    p.add_argument("--no-verify", action="store_true", help="skip the Drake-route verification campaigns")
    p.add_argument("--out", type=output_path_arg, required=True, help="output directory (a rerun reuses its "
                   "evaluations.jsonl)")  # fmt: skip
    p.set_defaults(func=design_main)
    return p


def _checked(args):
    """The validated Tolerances of the arguments (ConfigError, one line, before any work)."""
    from ..design.tolerances import load_tolerances

    if not 1 <= args.budget <= MAX_BUDGET:
        raise ConfigError(f"budget: must be in [1, {MAX_BUDGET}] evaluations, got {args.budget}")
    cores = available_cores()
    if not 0 <= args.workers <= cores:
        raise ConfigError(f"workers: must be in [0, {cores}] (the cores this process may use), got {args.workers}")
    if args.scheduler is not None:
        check_scheduler_address(args.scheduler)
    tol = load_tolerances(args.tolerances)
    if args.features is not None:
        tol.features = args.features
    if args.law is not None:
        tol.law = args.law
    if args.surface is not None:
        tol.surface = args.surface
    return tol.validate()


def design_main(args) -> int:
    """Run the search, write the outputs and print the best layout beside the cross; 0 on success."""
    from ..design.run import run_design

    tol = _checked(args)
    out = check_output_dir(args.out, "--out")
    s = run_design(tol, args.objective, out, args.budget, args.workers, args.scheduler, not args.no_verify)
    b = s["best"]
    print(f"design: {s['evaluations']} layouts ({s['new_evaluations']} evaluated now, {s['search_wall_s']:.1f} s); "
          f"best {b['params']} objective {b['objective']:.6g} (success {100 * b['success_rate']:.1f} % on the batched "
          "route)")  # fmt: skip
    v = s["verification"]
    for name in ("best", "cross") if v else ():
        g = v[name]
        lo, hi = g["success_rate_wilson95"]
        print(f"drake route, {name}: {g['converged']}/{g['runs']} converged ({100 * g['success_rate']:.1f} %, "
              f"95 % [{100 * lo:.1f}, {100 * hi:.1f}])")  # fmt: skip
    if v:
        print(f"intervals: {v['intervals']} -> {out}")
    return 0
