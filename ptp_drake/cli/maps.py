"""``ptp-drake maps``: stability maps (Figs. 12, 17-21) and the global analysis figures (Figs. 26, 42, 43)."""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

from ..choices import LAWS
from ..errors import ConfigError
from ..features import FEATURE_SETS
from ..outputs import atomic_write_json, check_output_dir, output_path_arg, remove_stale
from ..progress import Progress
from ..validation import show

#: Files ``maps`` writes (a rerun removes those of an earlier run first; maps_summary.json comes last).
MAPS_FILES = ("translation_*.csv", "translation_*.png", "rotation_*.csv", "rotation_*.png", "fig26_*", "fig4*_*")

#: Default desired depths Z* of the rotation sweeps (panel a of Figs. 18-21), plus the two curves.
DEFAULT_DEPTHS = tuple(np.round(np.union1d(np.linspace(0.30, 1.50, 17), [0.60, 1.10]), 6))
N_RAYS = 72


def add_maps_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``maps``."""
    p = subparsers.add_parser(
        "maps",
        help="stability maps over cross offsets and rotations (Figs. 12, 17-21) "
        "and the decoupled global-analysis figures (Figs. 26, 42, 43)",
    )
    p.add_argument("--out", required=True, type=output_path_arg, help="output directory")
    p.add_argument("--features", nargs="+", choices=list(FEATURE_SETS), default=list(FEATURE_SETS), help="feature sets")
    p.add_argument("--law", choices=list(LAWS), default="constant", help="control law")
    p.add_argument("--n", type=int, default=101, help="translation grid size n (n x n cells, 5..801)")
    p.add_argument(
        "--extent", type=float, default=3.0, help="half-width of the translation grid in units of L (0 < E <= 10)"
    )
    p.add_argument("--angles", type=int, default=179, help="rotation samples over [-89, 89] deg (5..1001)")
    p.add_argument(
        "--depths",
        type=float,
        nargs="+",
        default=list(DEFAULT_DEPTHS),
        help="desired depths Z* (m) of the rotation sweeps (0.2..5)",
    )
    p.add_argument("--no-global", action="store_true", help="skip Figs. 26, 42, 43 (decoupled global analysis)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=maps_main)
    return p


def _validate(args) -> None:
    if not 5 <= args.n <= 801:
        raise ConfigError(f"n: the translation grid size must be in [5, 801], got {show(args.n)}")
    if not (np.isfinite(args.extent) and 0 < args.extent <= 10):
        raise ConfigError(f"extent: must be in (0, 10] (units of L), got {show(args.extent)}")
    if not 5 <= args.angles <= 1001:
        raise ConfigError(f"angles: the number of rotation samples must be in [5, 1001], got {show(args.angles)}")
    bad = [z for z in args.depths if not (np.isfinite(z) and 0.2 <= z <= 5.0)]
    if bad or not args.depths:
        raise ConfigError(f"depths: every Z* must be in [0.2, 5] m, got {show(args.depths)}")


def _sigma_cols(sig: np.ndarray) -> list:
    """Re, Im of sigma_1..3; both empty in the CSV where there is no equilibrium (sigma not finite)."""
    sig = np.where(np.isfinite(sig.real), sig, complex(np.nan, np.nan))
    return [c for j in range(3) for c in (sig[..., j].real, sig[..., j].imag)]


def _write_csv(path: Path, header: list, cols: list) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in zip(*cols):
            w.writerow(
                [v if isinstance(v, (str, int, np.integer)) else (f"{v:.10g}" if np.isfinite(v) else "") for v in row]
            )


def _finite(x: float):
    return float(x) if np.isfinite(x) else None


#: The paper's geometry of the maps: L = 15 cm, Z* = 60 cm.
L_MAPS, Z_STAR_MAPS = 0.15, 0.60
_SIGMA_HEADER = [f"sigma{j}_{p}" for j in (1, 2, 3) for p in ("re", "im")]


def _translation_entry(fs: str, args, out: Path, rays: np.ndarray, bar) -> dict:
    """Figs. 12/17 for one feature set: CSV, PNG and the summary entry (region, radii against the paper's)."""
    from .. import maps as mp

    L = L_MAPS
    m = mp.translation_map(fs, args.n, args.extent * L, args.law, Z_STAR_MAPS, L, progress=bar.update)
    radius = mp.stable_radius(fs, rays, r_max=args.extent * L, law=args.law, depth=Z_STAR_MAPS, baseline=L)
    bar.update(N_RAYS)
    TX, TY = np.meshgrid(m.tx, m.ty)
    _write_csv(
        out / f"translation_{fs}.csv",
        ["tx", "ty", "status"] + _SIGMA_HEADER,
        [TX.ravel(), TY.ravel(), [mp.STATUS_NAMES[s] for s in m.status.ravel()]]
        + [c.ravel() for c in _sigma_cols(m.sigma)],
    )
    mp.plot_translation_map(m, out / f"translation_{fs}.png", radius, rays)
    pred_r = mp.predicted_radius(fs, rays, L)
    both_finite = np.all(np.isfinite(pred_r)) and np.all(np.isfinite(radius))
    return {
        "stable_fraction": float(np.mean(m.status == mp.STABLE)),
        "no_equilibrium_fraction": float(np.mean(m.status == mp.NO_EQUILIBRIUM)),
        "agreement_with_paper_region": m.agreement(),
        "first_unstable_radius_m": {
            "min": _finite(radius.min()),
            "max": _finite(radius.max()),
            "min_over_L": _finite(radius.min() / L),
            "max_over_L": _finite(radius.max() / L),
        },
        "paper_radius_m": {"min": _finite(pred_r.min()), "max": _finite(pred_r.max())},
        "max_abs_radius_error_m": _finite(np.max(np.abs(radius - pred_r))) if both_finite else None,
    }


def _rotation_entry(fs: str, axis: str, args, out: Path, angles: np.ndarray, depths: np.ndarray, bar) -> dict:
    """Figs. 18-21 for one feature set and axis: CSV, PNG and the stable intervals at the paper's depths."""
    from .. import maps as mp

    sw = mp.rotation_sweep(fs, axis, angles, depths, args.law, L_MAPS, progress=bar.update)
    A, Zg = np.meshgrid(sw.angles_deg, sw.depths)
    _write_csv(
        out / f"rotation_{axis}_{fs}.csv",
        ["depth", "angle_deg", "status"] + _SIGMA_HEADER,
        [Zg.ravel(), A.ravel(), [mp.STATUS_NAMES[s] for s in sw.status.ravel()]]
        + [c.ravel() for c in _sigma_cols(sw.sigma)],
    )
    mp.plot_rotation_sweep(sw, out / f"rotation_{axis}_{fs}.png")
    # The paper's two depths (Z* and 1.1 m) when they are on the grid, else every grid depth.
    report_depths = [z for z in depths if np.any(np.isclose(z, (0.60, 1.10)))] or list(depths)
    return {
        f"{z:.3f}": {
            "stable_interval_deg": [_finite(a) for a in sw.stable_interval(z)],
            "stable_fraction": float(np.mean(sw.status[int(np.argmin(np.abs(depths - z)))] == mp.STABLE)),
        }
        for z in report_depths
    }


def maps_main(args) -> int:
    """Compute, plot and write every map; exit 0."""
    _validate(args)
    out: Path = check_output_dir(args.out, "--out")
    remove_stale(out, MAPS_FILES + ("maps_summary.json",))
    angles = np.linspace(-89.0, 89.0, args.angles)
    depths = np.unique(np.asarray(args.depths, float))
    rays = np.linspace(0.0, 2 * np.pi, N_RAYS, endpoint=False)
    per_set = args.n**2 + 2 * len(angles) * len(depths) + N_RAYS
    summary = {
        "law": args.law,
        "L": L_MAPS,
        "Z_star": Z_STAR_MAPS,
        "grid_n": args.n,
        "extent_L": args.extent,
        "angles": len(angles),
        "depths": depths.tolist(),
        "features": {},
    }
    t0 = time.perf_counter()
    total = per_set * len(args.features) + (0 if args.no_global else N_RAYS)
    with Progress(total, "maps", enabled=not args.quiet) as bar:
        for fs in args.features:
            bar.update(0, label=f"maps {fs}")
            summary["features"][fs] = {
                "translation": _translation_entry(fs, args, out, rays, bar),
                "rotation": {ax: _rotation_entry(fs, ax, args, out, angles, depths, bar) for ax in ("x", "y")},
            }
        if not args.no_global:
            from ..global_analysis import plot_fig26, plot_fig42_43

            bar.update(0, label="maps global (Figs. 26, 42, 43)")
            summary["global"] = {"fig26": plot_fig26(out), "fig42_43": plot_fig42_43(out)}
            bar.update(N_RAYS)
    summary["wall_time_s"] = time.perf_counter() - t0
    atomic_write_json(out / "maps_summary.json", summary)
    print(f"maps: {len(args.features)} feature set(s), {args.law} law, wrote {out} in {summary['wall_time_s']:.1f} s")
    return 0
