"""``ptp-drake stability`` and ``ptp-drake table2`` (local stability at the goal, Section 4.3, Table 2)."""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from .control import LAWS
from .errors import ConfigError
from .features import FEATURE_SETS

PLANTS = ("camera", "arm")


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
    p.add_argument("--period", type=float, default=0.0,
                   help="control period T (s): 0 = continuous loop (default); T > 0 linearizes the sampled "
                        "loop (discrete camera): z = 1 - lambda T sigma, stable iff |z| < 1, max stable gain")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=stability_main)
    return p


def stability_main(args) -> int:
    """Print sigma, stable and the A eigenvalues (with --period T > 0 also z, max_stable_gain);
    0 on success, 2 on invalid input or no equilibrium."""
    from .stability import StabilityConfig, direct_sigma, linearized_sigma
    cfg = StabilityConfig(features=args.features, law=args.law, depth=args.depth, baseline=args.baseline,
                          translation=args.translation, rotation_deg=args.rotation,
                          intrinsics_error=args.intrinsics_error, gain=args.gain, period=args.period)
    try:
        period = cfg.checked_period()
        if args.plant == "arm" and period > 0:
            raise ConfigError("period: the sampled-loop analysis (--period > 0) is available for --plant camera only")
        if args.plant == "arm" and args.route == "direct":
            raise ConfigError("route: the direct M(e*) route does not depend on the plant; use --route "
                              "linearize with --plant arm, or --plant camera with --route direct")
        if args.plant == "arm":
            from .arm_stability import arm_linearized_sigma
            out = arm_linearized_sigma(cfg)
        else:
            out = (linearized_sigma if args.route == "linearize" else direct_sigma)(cfg)
    except ConfigError as exc:
        print(f"ptp-drake stability: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(out))
        return 0
    sig = ", ".join(f"{re:.6g}{im:+.6g}i" if abs(im) > 1e-12 else f"{re:.6g}" for re, im in out["sigma"])
    verdict = "locally asymptotically stable" if out["stable"] else "NOT locally stable"
    if "z" in out:
        z = ", ".join(f"{re:.9g}{im:+.3g}i" if abs(im) > 1e-12 else f"{re:.9g}" for re, im in out["z"])
        print(f"{args.features} / {args.law}: sigma = {sig}; T = {out['period']:g} s, lambda = {cfg.gain:g}: "
              f"z = {z} -> {verdict} (max stable gain {out['max_stable_gain']:.6g} 1/s) ({out['route']})")
        return 0
    print(f"{args.features} / {args.law}: sigma = {sig} -> {verdict} ({out['route']})")
    return 0


def add_table2_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``table2``: Table 2 of the paper decided numerically."""
    p = subparsers.add_parser("table2", help="Table 2 of the paper, each cell decided numerically")
    p.add_argument("--depth", type=float, default=0.60, help="desired depth Z* (m)")
    p.add_argument("--baseline", type=float, default=0.15, help="laser baseline L (m)")
    p.add_argument("--points", type=int, default=179, help="samples per rotation sweep over [-89, 89] deg")
    p.add_argument("--json", action="store_true", help="print the cells as JSON instead of Markdown")
    p.set_defaults(func=table2_main)
    return p


def table2_main(args) -> int:
    """Print Table 2 as Markdown (ours beside the paper's verdict)."""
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


# ----------------------------------------------------------------------------
# Table 2 decided numerically (direct route, vectorized).
# ----------------------------------------------------------------------------

#: Table 2 of the paper: (features, label, {column: verdict}).
PAPER_TABLE2 = (
    ("plane", "(gamma, beta, alpha)", {"local": "✓", "t": "?", "rx": "?", "ry": "?", "rz": "?", "K": "?"}),
    ("points", "(y1, x2, y3, x4)", {"local": "✓", "t": "tx²+ty²<2L²", "rx": "✓", "ry": "✓", "rz": "✓", "K": "✓"}),
    ("area-angles", "(a_n, α13n, α24n)", {"local": "✓", "t": "✓", "rx": "✓", "ry": "✓", "rz": "✓", "K": "✓"}),
    ("decoupled", "s", {"local": "✓", "t": "|tx,y|<L", "rx": "restricted", "ry": "✓", "rz": "✓", "K": "?"}),
    ("corrected", "s'", {"local": "✓", "t": "✓", "rx": "(✓)", "ry": "✓", "rz": "(✓)", "K": "✓"}),
)
COLUMNS = (("local", "ideal local"), ("t", "(tx, ty, tz)"), ("rx", "Rot(X, ψ)"), ("ry", "Rot(Y, θ)"),
           ("rz", "Rot(Z, φ)"), ("K", "intrinsics"), ("combined", "combined errors"))


def _verdict(stable, valid, n_valid=None):
    frac = stable[valid].mean() if valid.any() else float("nan")
    return "✓" if valid.any() and frac == 1.0 else f"{100 * frac:.0f}% stable"


def _angle_verdict(angles, stable, valid):
    """Verdict of a rotation sweep: ✓, or the smallest unstable angle; samples without an equilibrium counted."""
    missing = ""
    if (~valid).any():
        missing = f"; no equilibrium at {(~valid).sum()} samples from |a| = {np.abs(angles[~valid]).min():.1f}°"
    if valid.any() and stable[valid].all():
        return "✓" + missing
    bad = np.abs(angles[valid & ~stable])
    return (f"first unstable sample at |a| = {bad.min():.1f}°; {100 * stable[valid].mean():.0f}% of samples "
            f"stable{missing}")


def table2(depth=0.60, baseline=0.15, n=179, seed=0) -> list:
    """Cells of Table 2 decided over ranges: |t_x,y| <= 1.5 L (t_z = +-5 cm); angles in [-89, 89] deg;
    K_u, K_v in [0.5, 2], U0, V0 in [-0.1, 0.1]; combined: |t| < 0.5 L, +-20 deg, K in (0.7, 1.4)."""
    from .stability import direct_sigma_batch
    L = baseline
    g = np.linspace(-1.5 * L, 1.5 * L, 21)
    tx, ty, tz = (a.ravel() for a in np.meshgrid(g, g, [-0.05, 0.05], indexing="ij"))
    T = np.column_stack([tx, ty, tz])
    ang = np.linspace(-89.0, 89.0, n)
    k = np.linspace(0.5, 2.0, 5)
    u = np.linspace(-0.1, 0.1, 3)
    K = np.array(np.meshgrid(k, k, u, u, indexing="ij")).reshape(4, -1).T
    rng = np.random.default_rng(seed)
    m = 200
    rad, phi = 0.5 * L * np.sqrt(rng.uniform(size=m)), rng.uniform(0, 2 * np.pi, m)
    Tc = np.column_stack([rad * np.cos(phi), rad * np.sin(phi), rng.uniform(-0.05, 0.05, m)])
    Rc, Kc = rng.uniform(-20, 20, (m, 3)), np.column_stack([rng.uniform(0.7, 1.4, (m, 2)),
                                                            rng.uniform(-0.03, 0.03, (m, 2))])
    rows = []
    for name, label, paper in PAPER_TABLE2:
        def run(t, r, kk=None):
            out = direct_sigma_batch(name, t, r, kk, depth=depth, baseline=L)
            valid = np.all(np.isfinite(out["sigma"]), axis=1)
            return out["stable"], valid
        ours = {}
        st, va = run(np.zeros((1, 3)), np.zeros((1, 3)))
        ours["local"] = _verdict(st, va)
        st, va = run(T, np.zeros_like(T))
        v = _verdict(st, va)
        if v != "✓":
            for cond, text in (((tx ** 2 + ty ** 2) < 2 * L * L, "tx²+ty²<2L²"),
                               ((np.abs(tx) < L) & (np.abs(ty) < L), "|tx,y|<L")):
                if np.array_equal(st[va], cond[va]):
                    v = text
        ours["t"] = v
        for key, ax in (("rx", 0), ("ry", 1), ("rz", 2)):
            R = np.zeros((n, 3))
            R[:, ax] = ang
            st, va = run(np.zeros((n, 3)), R)
            ours[key] = _angle_verdict(ang, st, va)
        st, va = run(np.zeros((len(K), 3)), np.zeros((len(K), 3)), K)
        ours["K"] = _verdict(st, va)
        st, va = run(Tc, Rc, Kc)
        ours["combined"] = _verdict(st, va) + (f" ({(~va).sum()} no equilibrium)" if (~va).any() else "")
        rows.append({"features": name, "label": label, "paper": paper, "ours": ours})
    return rows


def table2_markdown(rows) -> str:
    """Markdown table: each cell 'ours (paper: ...)'."""
    head = "| features | " + " | ".join(c for _, c in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 1)]
    for row in rows:
        cells = [f"{row['ours'][k]} (paper: {row['paper'].get(k, '—')})".replace("|", "\\|") for k, _ in COLUMNS]
        lines.append(f"| {row['label']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
