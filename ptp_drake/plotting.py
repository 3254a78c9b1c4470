"""Figures in the paper's layout (Figs. 6-28)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .simulate import SimulationResult  # noqa: E402


def plot_result(result: SimulationResult, out_dir: Path, title: str = "") -> list[Path]:
    """(a) e vs t, (b) velocities, (c) fixed-point coordinates, (d) 3-D trajectory; and the image."""
    out_dir.mkdir(parents=True, exist_ok=True)
    fp = result.fixed_point_C()
    fig = plt.figure(figsize=(11, 8))
    ax = fig.add_subplot(2, 2, 1)
    for i in range(result.e.shape[1]):
        ax.plot(result.t, result.e[:, i], label=f"e{i + 1}")
    ax.set(title="a) e = s - s*", xlabel="t (s)")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(2, 2, 2)
    for i, lab in enumerate(["Vx", "Vy", "Vz", "Wx", "Wy", "Wz"]):
        ax.plot(result.t, result.v[:, i], label=lab, ls="-" if i < 3 else "--")
    ax.set(title="b) camera velocities (m/s, rad/s)", xlabel="t (s)")
    ax.legend(fontsize=8, ncol=2)
    ax = fig.add_subplot(2, 2, 3)
    for i, lab in enumerate("XYZ"):
        ax.plot(result.t, fp[:, i], label=lab)
    ax.set(title="c) initial camera origin in the camera frame (m)", xlabel="t (s)")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(2, 2, 4, projection="3d")
    ax.plot(fp[:, 0], fp[:, 1], fp[:, 2])
    ax.scatter(*fp[0], marker="o", color="g", label="initial")
    ax.scatter(*fp[-1], marker="*", color="r", label="final")
    ax.set(title="d) fixed-point trajectory", xlabel="X", ylabel="Y", zlabel="Z")
    ax.legend(fontsize=8)
    fig.suptitle(title or f"{result.features} / {result.law} / {result.scenario.name}: {result.reason}")
    fig.tight_layout()
    paths = [out_dir / "servo.png"]
    fig.savefig(paths[0], dpi=90)
    plt.close(fig)
    paths.append(plot_image(result, out_dir / "image.png"))
    return paths


def plot_image(result: SimulationResult, path: Path) -> Path:
    """Initial spots (dots), desired spots (circles) and epipolar lines (Figs. 6, 9)."""
    intr = result.scenario.intrinsics
    p0 = result.pixels[0].reshape(4, 2)
    ps = result.x_star_pixels.reshape(4, 2)
    fig, ax = plt.subplots(figsize=(7, 5.5))
    span = max(intr.width, intr.height) * 3
    for i in range(4):
        d = p0[i] - ps[i]
        if np.linalg.norm(d) > 1e-9:
            d = d / np.linalg.norm(d)
            a, b = ps[i] - span * d, ps[i] + span * d
            ax.plot([a[0], b[0]], [a[1], b[1]], "b-", lw=0.8)
        ax.annotate(str(i + 1), p0[i], textcoords="offset points", xytext=(5, 5))
    ax.plot(p0[:, 0], p0[:, 1], "r.", ms=10, label="initial")
    ax.plot(ps[:, 0], ps[:, 1], "ko", mfc="none", ms=10, label="desired")
    lo = np.minimum(np.vstack([p0, ps]).min(axis=0) - 40, [0, 0])
    hi = np.maximum(np.vstack([p0, ps]).max(axis=0) + 40, [intr.width, intr.height])
    ax.add_patch(plt.Rectangle((0, 0), intr.width, intr.height, fill=False, ls="--", color="gray"))
    ax.set(xlim=(lo[0], hi[0]), ylim=(hi[1], lo[1]), xlabel="u (px)", ylabel="v (px)", aspect="equal",
           title="image: initial (red), desired (circles), epipolar lines (blue)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# ----------------------------------------------------------------------------
# Report figures (``ptp-drake reproduce``): added functions, the ones above are unchanged.
# ----------------------------------------------------------------------------

def _servo_panels(fig, t: np.ndarray, e: np.ndarray, v: np.ndarray, fp: np.ndarray,
                  overlay: dict | None = None) -> None:
    """Panels a-d of Figs. 7-28 on ``fig``; ``overlay`` = dict(t, e, v, fp, label) drawn dashed."""
    ax = fig.add_subplot(2, 2, 1)
    for i in range(e.shape[1]):
        line, = ax.plot(t, e[:, i], label=f"e{i + 1}")
        if overlay is not None:
            ax.plot(overlay["t"], overlay["e"][:, i], ls=":", color=line.get_color(), lw=2)
    ax.set(title="a) e = s - s*", xlabel="t (s)")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(2, 2, 2)
    for i, lab in enumerate(["Vx", "Vy", "Vz", "Wx", "Wy", "Wz"]):
        line, = ax.plot(t, v[:, i], label=lab, ls="-" if i < 3 else "--")
        if overlay is not None:
            ax.plot(overlay["t"], overlay["v"][:, i], ls=":", color=line.get_color(), lw=2)
    ax.set(title="b) camera velocities (m/s, rad/s)", xlabel="t (s)")
    ax.legend(fontsize=8, ncol=2)
    ax = fig.add_subplot(2, 2, 3)
    for i, lab in enumerate("XYZ"):
        line, = ax.plot(t, fp[:, i], label=lab)
        if overlay is not None:
            ax.plot(overlay["t"], overlay["fp"][:, i], ls=":", color=line.get_color(), lw=2)
    ax.set(title="c) initial camera origin in the camera frame (m)", xlabel="t (s)")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(2, 2, 4, projection="3d")
    ax.plot(fp[:, 0], fp[:, 1], fp[:, 2])
    if overlay is not None:
        ax.plot(overlay["fp"][:, 0], overlay["fp"][:, 1], overlay["fp"][:, 2], ls=":", lw=2,
                label=overlay.get("label", "overlay"))
    ax.scatter(*fp[0], marker="o", color="g", label="initial")
    ax.scatter(*fp[-1], marker="*", color="r", label="final")
    ax.set(title="d) fixed-point trajectory", xlabel="X", ylabel="Y", zlabel="Z")
    ax.legend(fontsize=8)


def plot_servo_figure(result: SimulationResult, path: Path, title: str = "", dpi: int = 80) -> Path:
    """Panels a-d of Figs. 7-28 (same layout as :func:`plot_result`) into one PNG.

    Args:
        result: a finished run.
        path: PNG file to write.
        title: figure title (default: features / law / scenario: reason).
        dpi: resolution.
    Returns:
        ``path``.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(11, 8))
    _servo_panels(fig, result.t, result.e, result.v, result.fixed_point_C())
    fig.suptitle(title or f"{result.features} / {result.law} / {result.scenario.name}: {result.reason}")
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_analytic_figure(t: np.ndarray, e: np.ndarray, v: np.ndarray, fp: np.ndarray, path: Path,
                         simulation: SimulationResult | None = None, title: str = "", dpi: int = 80) -> Path:
    """Fig. 26: analytic e(t), v(t), fixed point X(t) (solid) and a simulation (dotted) on the same axes.

    Args:
        t, e, v, fp: analytic time grid, e(t) (n, 3), twist (n, 6), fixed point (n, 3).
        path: PNG file to write.
        simulation: optional run drawn dotted.
        title: figure title.
        dpi: resolution.
    Returns:
        ``path``.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(11, 8))
    overlay = None
    if simulation is not None and len(simulation.t) > 1:
        overlay = dict(t=simulation.t, e=simulation.e, v=simulation.v, fp=simulation.fixed_point_C(),
                       label="simulation")
    _servo_panels(fig, t, e, v, fp, overlay)
    fig.suptitle(title or "analytic (solid) vs simulation (dotted)")
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_experiment_figure(result: SimulationResult, path: Path, title: str = "", dpi: int = 80) -> Path:
    """Figs. 30-36 layout: a) e = s - s*, b) ||e||, c) camera velocities.

    Args:
        result: a finished run (any plant).
        path: PNG file to write.
        title: figure title.
        dpi: resolution.
    Returns:
        ``path``.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axs = plt.subplots(1, 3, figsize=(13, 4))
    for i in range(result.e.shape[1]):
        axs[0].plot(result.t, result.e[:, i], label=f"e{i + 1}")
    axs[0].set(title="a) e = s - s*", xlabel="t (s)")
    axs[0].legend(fontsize=8)
    axs[1].plot(result.t, np.linalg.norm(result.e, axis=1))
    axs[1].set(title="b) ||e||", xlabel="t (s)")
    for i, lab in enumerate(["Vx", "Vy", "Vz", "Wx", "Wy", "Wz"]):
        axs[2].plot(result.t, result.v[:, i], label=lab, ls="-" if i < 3 else "--")
    axs[2].set(title="c) camera velocities (m/s, rad/s)", xlabel="t (s)")
    axs[2].legend(fontsize=8, ncol=2)
    fig.suptitle(title or f"{result.features} / {result.law} / {result.scenario.name} ({result.plant}): "
                 f"{result.reason}")
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_image_traces(result: SimulationResult, path: Path, title: str = "", dpi: int = 80) -> Path:
    """Figs. 29/34: a) initial image with the desired spots, b) final image with each spot's trace.

    Args:
        result: a finished run.
        path: PNG file to write.
        title: figure title.
        dpi: resolution.
    Returns:
        ``path``.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    intr = result.scenario.intrinsics
    px = result.pixels.reshape(len(result.pixels), 4, 2)
    ps = result.x_star_pixels.reshape(4, 2)
    fig, axs = plt.subplots(1, 2, figsize=(12, 5))
    allp = np.vstack([px.reshape(-1, 2), ps])
    lo = np.minimum(allp.min(axis=0) - 40, [0, 0])
    hi = np.maximum(allp.max(axis=0) + 40, [intr.width, intr.height])
    for k, ax in enumerate(axs):
        ax.add_patch(plt.Rectangle((0, 0), intr.width, intr.height, fill=False, ls="--", color="gray"))
        cur = px[0] if k == 0 else px[-1]
        if k == 1:
            for i in range(4):
                ax.plot(px[:, i, 0], px[:, i, 1], "b-", lw=0.8)
        ax.plot(cur[:, 0], cur[:, 1], "r.", ms=10, label="initial" if k == 0 else "final")
        ax.plot(ps[:, 0], ps[:, 1], "ko", mfc="none", ms=10, label="desired")
        for i in range(4):
            ax.annotate(str(i + 1), cur[i], textcoords="offset points", xytext=(5, 5))
        ax.set(xlim=(lo[0], hi[0]), ylim=(hi[1], lo[1]), xlabel="u (px)", ylabel="v (px)", aspect="equal",
               title="a) initial image" if k == 0 else "b) final image and spot traces")
        ax.legend(fontsize=8)
    fig.suptitle(title or f"{result.scenario.name}: image")
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_ratio_bars(rows: list[dict], path: Path, title: str = "", dpi: int = 80) -> Path:
    """Bar chart of ||e(T)||/||e(0)|| per run (log scale); runs that did not converge are hatched.

    Args:
        rows: dicts with ``label``, ``ratio`` (float or None) and ``reason``.
        path: PNG file to write.
        title: figure title.
        dpi: resolution.
    Returns:
        ``path``.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(max(6, 0.45 * len(rows) + 2), 4.5))
    vals = [r["ratio"] if r["ratio"] and np.isfinite(r["ratio"]) and r["ratio"] > 0 else np.nan for r in rows]
    bars = ax.bar(range(len(rows)), np.nan_to_num(vals, nan=1.0),
                  color=["tab:green" if r["reason"] == "converged" else "tab:red" for r in rows])
    for b, r in zip(bars, rows):
        if r["reason"] != "converged":
            b.set_hatch("//")
            ax.annotate(r["reason"], (b.get_x() + b.get_width() / 2, b.get_height()), rotation=90,
                        fontsize=7, ha="center", va="bottom")
    ax.set_yscale("log")
    ax.axhline(0.1, color="gray", ls="--", lw=0.8)
    ax.set_xticks(range(len(rows)), [r["label"] for r in rows], rotation=60, ha="right", fontsize=8)
    ax.set(ylabel="||e(T)|| / ||e(0)||", title=title or "final / initial error")
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_block_diagram(blocks: list[str], edges: list[tuple[str, str, str]], path: Path,
                       title: str = "", dpi: int = 100) -> Path:
    """A block diagram drawn with matplotlib (fallback when Graphviz ``dot`` is absent).

    Args:
        blocks: system names, left to right.
        edges: (source block, destination block, label) connections.
        path: PNG file to write.
        title: figure title.
        dpi: resolution.
    Returns:
        ``path``.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    n = len(blocks)
    xs = {b: 2.6 * i for i, b in enumerate(blocks)}
    fig, ax = plt.subplots(figsize=(2.1 * n + 1, 4.2))
    w, h = 1.9, 0.8
    for b, x in xs.items():
        ax.add_patch(plt.Rectangle((x - w / 2, -h / 2), w, h, fc="#e8f0fb", ec="k"))
        ax.text(x, 0, b, ha="center", va="center", fontsize=9)
    for k, (src, dst, lab) in enumerate(edges):
        x0, x1 = xs[src], xs[dst]
        forward = x1 > x0
        adjacent = abs(x1 - x0) < 2.7
        if forward and adjacent:
            ax.annotate("", (x1 - w / 2, 0), (x0 + w / 2, 0), arrowprops=dict(arrowstyle="->"))
            ax.text((x0 + x1) / 2, 0.08, lab, ha="center", va="bottom", fontsize=7)
            continue
        y = (h / 2) if forward else (-h / 2)
        lift = (0.45 + 0.25 * (k % 3)) * (1 if forward else -1)
        x0 += 0.3 * (1 if forward else -1)
        x1 -= 0.3 * (1 if forward else -1)
        ax.plot([x0, x0, x1], [y, y + lift, y + lift], "k-", lw=0.8)
        ax.annotate("", (x1, y), (x1, y + lift), arrowprops=dict(arrowstyle="->", lw=0.8, shrinkA=0, shrinkB=0))
        ax.text((x0 + x1) / 2, y + lift + (0.03 if forward else -0.03), lab, ha="center",
                va="bottom" if forward else "top", fontsize=7)
    ax.set(xlim=(-1.3, 2.6 * (n - 1) + 1.3), ylim=(-1.9, 1.9), aspect="equal")
    ax.axis("off")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
