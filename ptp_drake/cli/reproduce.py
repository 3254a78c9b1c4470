"""``ptp-drake reproduce``: the paper's simulation study regenerated into one HTML report."""

from __future__ import annotations

import argparse

from ..outputs import output_path_arg


def add_reproduce_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``reproduce --out DIR [--quick] [--seed N] [--quiet]``.

    Args:
        subparsers: the ``add_subparsers`` object of ``ptp-drake``.
    Returns:
        The sub-parser.
    """
    p = subparsers.add_parser(
        "reproduce", help="regenerate the paper's simulation study (Figs. 6-36, Table 2, maps) into DIR/index.html"
    )
    p.add_argument(
        "--out",
        required=True,
        type=output_path_arg,
        help="report directory (index.html, fig/, results.json), built aside and moved into place when complete",
    )
    p.add_argument("--quick", action="store_true", help="short runs and a coarse Table 2 (for tests)")
    p.add_argument("--seed", type=int, default=0, help="seed of the pixel noise")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=reproduce_main)
    return p


def reproduce_main(args) -> int:
    """Run the report; 0 on success (ConfigError propagates to ``cli.main``: exit 2)."""
    from ..report import ReproduceConfig, reproduce

    cfg = ReproduceConfig(out=args.out, quick=args.quick, seed=args.seed, quiet=args.quiet)
    res = reproduce(cfg)
    n = len(res["runs"])
    conv = sum(r["converged"] for r in res["runs"])
    print(f"reproduce: {n} runs ({conv} converged), {len(res['figures'])} figures -> {args.out / 'index.html'}")
    return 0
