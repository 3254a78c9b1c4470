"""Table 2 of the paper decided numerically (direct route, vectorized), beside the paper's verdicts."""

from __future__ import annotations

import numpy as np

from .errors import ConfigError
from .validation import check_number, is_integer

#: Accepted ranges of ``table2``: Z* and L (m) and the samples per rotation sweep.
DEPTH_RANGE, BASELINE_RANGE, POINTS_RANGE = (0.2, 5.0), (0.01, 1.0), (3, 1001)


def check_table2_args(depth, baseline, n) -> None:
    """ConfigError unless Z* in [0.2, 5] m, L in [0.01, 1] m and 3 <= n <= 1001 samples."""
    check_number(depth, "depth", *DEPTH_RANGE)
    check_number(baseline, "baseline", *BASELINE_RANGE)
    if not is_integer(n) or not POINTS_RANGE[0] <= n <= POINTS_RANGE[1]:
        raise ConfigError(f"points: samples per rotation sweep must be an integer in [3, 1001], got {n!r}")


#: Table 2 of the paper: (features, label, {column: verdict}).
PAPER_TABLE2 = (
    ("plane", "(gamma, beta, alpha)", {"local": "✓", "t": "?", "rx": "?", "ry": "?", "rz": "?", "K": "?"}),
    ("points", "(y1, x2, y3, x4)", {"local": "✓", "t": "tx²+ty²<2L²", "rx": "✓", "ry": "✓", "rz": "✓", "K": "✓"}),
    ("area-angles", "(a_n, α13n, α24n)", {"local": "✓", "t": "✓", "rx": "✓", "ry": "✓", "rz": "✓", "K": "✓"}),
    ("decoupled", "s", {"local": "✓", "t": "|tx,y|<L", "rx": "restricted", "ry": "✓", "rz": "✓", "K": "?"}),
    ("corrected", "s'", {"local": "✓", "t": "✓", "rx": "(✓)", "ry": "✓", "rz": "(✓)", "K": "✓"}),
)
COLUMNS = (
    ("local", "ideal local"),
    ("t", "(tx, ty, tz)"),
    ("rx", "Rot(X, ψ)"),
    ("ry", "Rot(Y, θ)"),
    ("rz", "Rot(Z, φ)"),
    ("K", "intrinsics"),
    ("combined", "combined errors"),
)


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
    return (
        f"first unstable sample at |a| = {bad.min():.1f}°; {100 * stable[valid].mean():.0f}% of samples stable{missing}"
    )


def table2(depth=0.60, baseline=0.15, n=179, seed=0) -> list:
    """Cells of Table 2 decided over ranges: |t_x,y| <= 1.5 L (t_z = +-5 cm); angles in [-89, 89] deg;
    K_u, K_v in [0.5, 2], U0, V0 in [-0.1, 0.1]; combined: |t| < 0.5 L, +-20 deg, K in (0.7, 1.4)."""
    from .stability import direct_sigma_batch

    check_table2_args(depth, baseline, n)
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
    Rc, Kc = (
        rng.uniform(-20, 20, (m, 3)),
        np.column_stack([rng.uniform(0.7, 1.4, (m, 2)), rng.uniform(-0.03, 0.03, (m, 2))]),
    )
    rows = []
    for name, label, paper in PAPER_TABLE2:

        def run(t, r, kk=None, name=name):
            out = direct_sigma_batch(name, t, r, kk, depth=depth, baseline=L)
            valid = np.all(np.isfinite(out["sigma"]), axis=1)
            return out["stable"], valid

        ours = {}
        st, va = run(np.zeros((1, 3)), np.zeros((1, 3)))
        ours["local"] = _verdict(st, va)
        st, va = run(T, np.zeros_like(T))
        v = _verdict(st, va)
        if v != "✓":
            for cond, text in (
                ((tx**2 + ty**2) < 2 * L * L, "tx²+ty²<2L²"),
                ((np.abs(tx) < L) & (np.abs(ty) < L), "|tx,y|<L"),
            ):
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
