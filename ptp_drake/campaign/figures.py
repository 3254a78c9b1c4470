"""Campaign figures: success rate against each drawn parameter, domain of attraction over (tilt, distance)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .spec import CampaignSpec
from .stats import wilson_interval

#: Axis labels of the drawn parameters (runs.csv columns).
LABELS = {
    "tx": "cross t_x (m)",
    "ty": "cross t_y (m)",
    "tz": "cross t_z (m)",
    "roll": "cross roll (deg)",
    "pitch": "cross pitch (deg)",
    "yaw": "cross yaw (deg)",
    "ku": "K_u",
    "kv": "K_v",
    "u0": "U_0",
    "v0": "V_0",
    "tilt_x": "initial alpha_x (deg)",
    "tilt_y": "initial alpha_y (deg)",
    "distance": "initial distance (m)",
}


def _groups(rows: list[dict], spec: CampaignSpec):
    for f in spec.features:
        for law in spec.laws:
            g = [r for r in rows if r["features"] == f and r["law"] == law]
            if g:
                yield f"{f} / {law}", g


def binned_success(values: np.ndarray, ok: np.ndarray, bins: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(bin centres, success rate, count) over quantile bins of ``values`` (empty bins dropped)."""
    edges = np.unique(np.quantile(values, np.linspace(0, 1, bins + 1)))
    if len(edges) < 2:
        return np.array([values.mean()]), np.array([ok.mean()]), np.array([len(ok)])
    idx = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, len(edges) - 2)
    c, rate, n = [], [], []
    for b in range(len(edges) - 1):
        m = idx == b
        if m.any():
            c.append(values[m].mean())
            rate.append(ok[m].mean())
            n.append(m.sum())
    return np.array(c), np.array(rate), np.array(n)


def _plot_parameters(plt, rows: list[dict], spec: CampaignSpec, path: Path, dpi: int) -> bool:
    """success_vs_parameters.png: one panel per drawn parameter that varies; False if none varies."""
    varied = [p for p in LABELS if np.ptp([float(r[p]) for r in rows]) > 0]
    if not varied:
        return False
    ncol = min(4, len(varied))
    nrow = int(np.ceil(len(varied) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.6 * nrow), squeeze=False, layout="constrained")
    for ax, p in zip(axes.flat, varied):
        for label, g in _groups(rows, spec):
            v = np.array([float(r[p]) for r in g])
            ok = np.array([r["reason"] == "converged" for r in g])
            c, rate, n = binned_success(v, ok)
            ci = np.array([wilson_interval(int(round(a * m)), int(m)) for a, m in zip(rate, n)])
            yerr = np.maximum(0.0, [rate - ci[:, 0], ci[:, 1] - rate])
            ax.errorbar(c, rate, yerr=yerr, marker="o", ms=3, capsize=2, label=label)
        ax.set_xlabel(LABELS[p])
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(varied) :]:
        ax.axis("off")
    axes[0, 0].set_ylabel("success rate")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Success rate against each drawn parameter (quantile bins, Wilson 95 %)")
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return True


def _plot_domain(plt, rows: list[dict], spec: CampaignSpec, path: Path, dpi: int) -> None:
    """domain_of_attraction.png: converged and failed runs over (tilt, distance), one panel per group."""
    groups = list(_groups(rows, spec))
    ncol = min(3, len(groups))
    nrow = int(np.ceil(len(groups) / ncol))
    # constrained layout keeps the axis labels inside the canvas (tests/test_figures_canvas.py)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.8 * ncol, 3.2 * nrow), squeeze=False, layout="constrained")
    for ax, (label, g) in zip(axes.flat, groups):
        tilt = np.array([float(r["tilt"]) for r in g])
        dist = np.array([float(r["distance"]) for r in g])
        ok = np.array([r["reason"] == "converged" for r in g])
        ax.scatter(tilt[ok], dist[ok], s=4, c="tab:green", label="converged")
        ax.scatter(tilt[~ok], dist[~ok], s=6, c="tab:red", marker="x", label="other")
        ax.set_title(f"{label}: {ok.mean():.0%} converged", fontsize=9)
        ax.set_xlabel("initial tilt (deg, optical axis to normal)")
        ax.set_ylabel("initial distance (m)")
    for ax in axes.flat[len(groups) :]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle("Domain of attraction over (tilt, distance)")
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def plot_campaign(rows: list[dict], spec: CampaignSpec, out: Path, dpi: int = 80) -> list[Path]:
    """success_vs_parameters.png and domain_of_attraction.png in ``out``; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    files: list[Path] = []
    if not rows:
        return files
    if _plot_parameters(plt, rows, spec, out / "success_vs_parameters.png", dpi):
        files.append(out / "success_vs_parameters.png")
    _plot_domain(plt, rows, spec, out / "domain_of_attraction.png", dpi)
    files.append(out / "domain_of_attraction.png")
    return files
