"""Table 2 of the paper decided numerically (direct route, vectorized), beside the paper's verdicts.

Every registered feature set gets a row; the paper's verdicts come from ``FeatureSet.paper_table2``
(``—`` for sets the paper's table does not have).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from .errors import ConfigError
from .features import FEATURE_SETS, FeatureSet
from .stability import direct_sigma_batch
from .validation import check_number, is_integer, show

#: Accepted ranges of ``table2``: Z* and L (m) and the samples per rotation sweep.
DEPTH_RANGE, BASELINE_RANGE, POINTS_RANGE = (0.2, 5.0), (0.01, 1.0), (3, 1001)


def check_table2_args(depth, baseline, n) -> None:
    """ConfigError unless Z* in [0.2, 5] m, L in [0.01, 1] m and 3 <= n <= 1001 samples."""
    check_number(depth, "depth", *DEPTH_RANGE)
    check_number(baseline, "baseline", *BASELINE_RANGE)
    if not is_integer(n) or not POINTS_RANGE[0] <= n <= POINTS_RANGE[1]:
        raise ConfigError(f"points: samples per rotation sweep must be an integer in [3, 1001], got {show(n)}")


#: Our cell of the paper's "Global" column: global asymptotic stability is a statement over every initial
#: pose, which the local eigenvalue test of this table cannot decide (the report's Figs. 26 and 42-43 and
#: docs/maps_and_global.md hold the global analysis of s).
NOT_DECIDED = "not decided here"
#: The rotation sweeps of Table 2 cover [-ROTATION_RANGE_DEG, ROTATION_RANGE_DEG] degrees.
ROTATION_RANGE_DEG = 89.0

#: Columns: (key, header); every column but ``global`` is decided numerically.
COLUMNS = (
    ("global", "ideal global"),
    ("local", "ideal local"),
    ("t", "(tx, ty, tz)"),
    ("rx", "Rot(X, ψ)"),
    ("ry", "Rot(Y, θ)"),
    ("rz", "Rot(Z, φ)"),
    ("K", "intrinsics"),
    ("combined", "combined errors"),
)

#: Closed-form translation regions recognised in a verdict (eqs. 63 and 161).
_REGIONS = (
    (lambda tx, ty, L: tx**2 + ty**2 < 2 * L * L, "tx²+ty²<2L²"),
    (lambda tx, ty, L: (np.abs(tx) < L) & (np.abs(ty) < L), "|tx,y|<L"),
)


@dc.dataclass
class Table2Samples:
    """The sensor configurations each column is decided over."""

    translations: np.ndarray  #: (M, 3): |t_x,y| <= 1.5 L on a 21 x 21 grid, t_z = +-5 cm
    angles: np.ndarray  #: (n,) deg in [-ROTATION_RANGE_DEG, ROTATION_RANGE_DEG]
    intrinsics: np.ndarray  #: (P, 4): K_u, K_v in [0.5, 2], U0, V0 in [-0.1, 0.1]
    combined: tuple  #: (t, rpy, K): |t| < 0.5 L, +-20 deg, K in (0.7, 1.4), 200 random draws


def table2_samples(baseline: float, n: int, seed: int) -> Table2Samples:
    """The grids of :func:`table2` (the combined column drawn with ``seed``)."""
    L = baseline
    g = np.linspace(-1.5 * L, 1.5 * L, 21)
    T = np.column_stack([a.ravel() for a in np.meshgrid(g, g, [-0.05, 0.05], indexing="ij")])
    k, u = np.linspace(0.5, 2.0, 5), np.linspace(-0.1, 0.1, 3)
    K = np.array(np.meshgrid(k, k, u, u, indexing="ij")).reshape(4, -1).T
    rng = np.random.default_rng(seed)
    m = 200
    rad, phi = 0.5 * L * np.sqrt(rng.uniform(size=m)), rng.uniform(0, 2 * np.pi, m)
    Tc = np.column_stack([rad * np.cos(phi), rad * np.sin(phi), rng.uniform(-0.05, 0.05, m)])
    Rc = rng.uniform(-20, 20, (m, 3))
    Kc = np.column_stack([rng.uniform(0.7, 1.4, (m, 2)), rng.uniform(-0.03, 0.03, (m, 2))])
    return Table2Samples(T, np.linspace(-ROTATION_RANGE_DEG, ROTATION_RANGE_DEG, n), K, (Tc, Rc, Kc))


def _verdict(stable, valid) -> str:
    """✓ when every sample with an equilibrium is stable, else the stable percentage."""
    frac = stable[valid].mean() if valid.any() else float("nan")
    return "✓" if valid.any() and frac == 1.0 else f"{100 * frac:.0f}% stable"


def _angle_verdict(angles, stable, valid) -> str:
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


def table2_row(fs: FeatureSet, samples: Table2Samples, depth: float, baseline: float) -> dict:
    """Our verdict in every column for one feature set: {"features", "label", "paper", "ours"}."""

    def run(t, r, kk=None):
        out = direct_sigma_batch(fs, t, r, kk, depth=depth, baseline=baseline)
        return out.stable, out.valid

    ours = {"global": NOT_DECIDED, "local": _verdict(*run(np.zeros((1, 3)), np.zeros((1, 3))))}
    T = samples.translations
    st, va = run(T, np.zeros_like(T))
    ours["t"] = _verdict(st, va)
    if ours["t"] != "✓":
        for region, text in _REGIONS:
            if np.array_equal(st[va], region(T[:, 0], T[:, 1], baseline)[va]):
                ours["t"] = text
    n = len(samples.angles)
    for key, axis in (("rx", 0), ("ry", 1), ("rz", 2)):
        R = np.zeros((n, 3))
        R[:, axis] = samples.angles
        ours[key] = _angle_verdict(samples.angles, *run(np.zeros((n, 3)), R))
    K = samples.intrinsics
    ours["K"] = _verdict(*run(np.zeros((len(K), 3)), np.zeros((len(K), 3)), K))
    st, va = run(*samples.combined)
    ours["combined"] = _verdict(st, va) + (f" ({(~va).sum()} no equilibrium)" if (~va).any() else "")
    return {"features": fs.name, "label": fs.symbol, "paper": dict(fs.paper_table2 or {}), "ours": ours}


def table2(depth=0.60, baseline=0.15, n=179, seed=0) -> list:
    """Table 2 decided over ranges (:func:`table2_samples`) for every registered feature set."""
    check_table2_args(depth, baseline, n)
    samples = table2_samples(baseline, n, seed)
    return [table2_row(cls(), samples, depth, baseline) for cls in FEATURE_SETS.values()]


def table2_markdown(rows) -> str:
    """Markdown table: each cell 'ours (paper: ...)'."""
    head = "| features | " + " | ".join(c for _, c in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 1)]
    for row in rows:
        cells = [f"{row['ours'][k]} (paper: {row['paper'].get(k, '—')})".replace("|", "\\|") for k, _ in COLUMNS]
        lines.append(f"| {row['label']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


#: The lens of :func:`lens_sensitivity` (OpenCV's plumb_bob: k1, k2, p1, p2, k3; about 40 px at the image corners).
LENS = (-0.25, 0.08, 0.001, -0.0005, 0.0)


def lens_errors(lens=LENS) -> np.ndarray:
    """(135, 5) errors of the estimated lens: k1 and k2 off by up to 100 % of the lens's (5 and 3 values), p1 and p2
    by -0.002, 0, 0.002 each, k3 exact: a distortion error as Table 2's columns sample the other errors."""
    k1, k2 = abs(lens[0]), abs(lens[1])
    t = np.linspace(-0.002, 0.002, 3)
    E = np.array(np.meshgrid(np.linspace(-k1, k1, 5), np.linspace(-k2, k2, 3), t, t, [0.0], indexing="ij"))
    return E.reshape(5, -1).T


def lens_sensitivity(depth=0.60, baseline=0.15, lens=LENS) -> list[dict]:
    """Table 2's verdict for a distortion error, every feature set: ``lens`` the camera's, its estimate off by
    :func:`lens_errors` (the cross aligned); {"features", "label", "lens": verdict, "min_re_sigma"}."""
    check_table2_args(depth, baseline, 3)
    E = lens_errors(lens)
    zeros = np.zeros((len(E), 3))
    rows = []
    for cls in FEATURE_SETS.values():
        fs = cls()
        out = direct_sigma_batch(fs, zeros, zeros, depth=depth, baseline=baseline, distortion=lens, distortion_errors=E)
        re = out.sigma.real[out.valid]
        rows.append({"features": fs.name, "label": fs.symbol, "lens": _verdict(out.stable, out.valid),
                     "min_re_sigma": float(re.min()) if re.size else float("nan")})  # fmt: skip
    return rows
