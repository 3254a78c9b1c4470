"""The layout designer's figure: each evaluated layout's objective against its baseline and against its number of
lasers, the Pareto front (the best objective for a baseline or a number of lasers no larger) drawn as a step line."""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: What each objective plots (the search minimises the negated success and margin).
LABELS = {
    "success": ("success rate over the box", "success_rate"),
    "margin": ("worst local stability margin min Re(sigma)", "margin"),
    "accuracy": ("95th percentile of the final depth error (mm)", "accuracy_mm"),
}


def pareto_front(x: np.ndarray, y: np.ndarray, larger_is_better: bool) -> tuple[np.ndarray, np.ndarray]:
    """The points not dominated in (smaller x, better y), sorted by x: (x, y) of the front."""
    order = np.lexsort((-y if larger_is_better else y, x))
    fx, fy, best = [], [], None
    for i in order:
        better = best is None or (y[i] > best if larger_is_better else y[i] < best)
        if better:
            fx.append(x[i])
            fy.append(y[i])
            best = y[i]
    return np.array(fx), np.array(fy)


def plot_pareto(rows: list[dict], objective: str, path: Path, dpi: int = 80) -> Path:
    """pareto.png: the objective of every evaluated layout (refused ones left out) against the baseline (m, its
    largest semi-axis) and the number of lasers, the best marked, with each Pareto front."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    label, key = LABELS[objective]
    kept = [r for r in rows if not r["refused"] and r[key] is not None and np.isfinite(float(r[key]))]
    larger = objective != "accuracy"
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, xkey, xlabel in ((axes[0], "baseline", "baseline (m)"), (axes[1], "n_lasers", "number of lasers")):
        if kept:
            x = np.array([float(r[xkey]) for r in kept])
            y = np.array([float(r[key]) for r in kept])
            ax.scatter(x, y, s=12, alpha=0.5, label="evaluated layouts")
            fx, fy = pareto_front(x, y, larger)
            ax.step(fx, fy, where="post", color="C3", label="Pareto front")
            ax.scatter([x[0]], [y[0]], marker="*", s=120, color="C2", zorder=3, label="best")
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(label)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"ptp-drake design: {len(rows)} layouts, objective {objective}")
    fig.tight_layout()
    fig.savefig(path, dpi=dpi, metadata={"Software": None})
    plt.close(fig)
    return path
