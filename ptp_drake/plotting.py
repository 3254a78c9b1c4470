"""Figures in the paper's layout: Figs. 6-28 (free camera), 29-36 (Section 9), the loop diagram fallback.

Stability maps and the Fig. 26/42-43 figures are drawn by :mod:`ptp_drake.maps` and
:mod:`ptp_drake.global_analysis`. A run is drawn from the fields of :class:`ServoRun` (those of
``simulate.SimulationResult``); this module imports no module that runs the loop, so ``simulate`` can draw
its own figures (docs/architecture.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from .config import Scenario  # noqa: E402


class ServoRun(Protocol):
    """What the run figures read of a finished run (``simulate.SimulationResult`` has these fields)."""

    features: str
    law: str
    plant: str
    reason: str
    scenario: Scenario
    #: Times (S,), errors e (S, k), twists v (S, 6), pixels (S, 2N) of the S samples of N spots; s* in pixels (2N,).
    t: np.ndarray
    e: np.ndarray
    v: np.ndarray
    pixels: np.ndarray
    x_star_pixels: np.ndarray
    #: Joint angles (arm runs), one row per sample.
    q: np.ndarray | None

    def fixed_point_C(self) -> np.ndarray:
        """The initial camera origin in the current camera frame, one row per sample (Figs. 7c/7d)."""
        ...


def _save(fig, path: Path, dpi: int) -> Path:
    """Lay out, write (creating the folder) and close a figure."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_result(result: ServoRun, out_dir: Path, title: str = "") -> list[Path]:
    """(a) e vs t, (b) velocities, (c) fixed-point coordinates, (d) 3-D trajectory; and the image.

    Args:
        result: a finished run.
        out_dir: directory for ``servo.png`` and ``image.png``.
        title: figure title (default: features / law / scenario: reason).
    Returns:
        The two paths.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    return [plot_servo_figure(result, out_dir / "servo.png", title, dpi=90), plot_image(result, out_dir / "image.png")]


def plot_image(result: ServoRun, path: Path) -> Path:
    """Initial spots (dots), desired spots (circles) and epipolar lines (Figs. 6, 9)."""
    intr = result.scenario.intrinsics
    p0 = result.pixels[0].reshape(-1, 2)
    ps = result.x_star_pixels.reshape(-1, 2)
    fig, ax = plt.subplots(figsize=(7, 5.5))
    span = max(intr.width, intr.height) * 3
    for i in range(len(ps)):
        d = p0[i] - ps[i]
        if np.linalg.norm(d) > 1e-9:
            d = d / np.linalg.norm(d)
            a, b = ps[i] - span * d, ps[i] + span * d
            ax.plot([a[0], b[0]], [a[1], b[1]], "b-", lw=0.8)
        ax.annotate(str(i + 1), p0[i], textcoords="offset points", xytext=(5, 5))
    ax.plot(p0[:, 0], p0[:, 1], "r.", ms=10, label="initial")
    ax.plot(ps[:, 0], ps[:, 1], "ko", mfc="none", ms=10, label="desired")
    _image_frame(ax, intr, np.vstack([p0, ps]), "image: initial (red), desired (circles), epipolar lines (blue)")
    return _save(fig, path, 90)


def style_3d_axes(ax, names: tuple[str, str, str] = ("X", "Y", "Z"), unit: str = "m", n_ticks: int = 4) -> None:
    """A 3-D panel that reads: at most ``n_ticks`` ticks per axis (no overlap), small tick labels, units."""
    for axis, name in zip((ax.xaxis, ax.yaxis, ax.zaxis), names):
        axis.set_major_locator(MaxNLocator(n_ticks))
        axis.set_label_text(f"{name} ({unit})" if unit else name, fontsize=8)
        axis.labelpad = 2
    ax.tick_params(labelsize=7, pad=0)


def _servo_panels(fig, result: ServoRun, rows: int = 2, cols: int = 2) -> None:
    """Panels a-d of Figs. 7-28 on ``fig``: e, camera twist, camera trajectory (c: coordinates, d: 3-D).

    The trajectory is drawn as the paper does (Figs. 7c-d): the initial camera origin seen from
    the moving camera frame, so it ends at (0, 0, -Z*) when the camera reaches the goal.
    """
    fp = result.fixed_point_C()
    _error_axes(fig.add_subplot(rows, cols, 1), result)
    _velocity_axes(fig.add_subplot(rows, cols, 2), result, "b) camera velocities (m/s, rad/s)")
    ax = fig.add_subplot(rows, cols, 3)
    for i, lab in enumerate("XYZ"):
        ax.plot(result.t, fp[:, i], label=lab)
    ax.set(title="c) camera trajectory: start point in the camera frame", xlabel="t (s)", ylabel="m")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(rows, cols, 4, projection="3d")
    ax.plot(fp[:, 0], fp[:, 1], fp[:, 2])
    ax.scatter(*fp[0], marker="o", color="g", label="initial")
    ax.scatter(*fp[-1], marker="*", color="r", label="final")
    ax.set_title("d) camera trajectory (3-D)")
    style_3d_axes(ax)
    ax.legend(fontsize=8)


def _joint_axes(ax, result: ServoRun) -> None:
    """Joint angles q1..q6 (rad) vs t of an arm run."""
    q = np.asarray(result.q)
    for i in range(q.shape[1]):
        ax.plot(result.t[: len(q)], q[:, i], label=f"q{i + 1}")
    ax.set(title="e) joint angles", xlabel="t (s)", ylabel="rad")
    ax.legend(fontsize=8, ncol=2)


def _error_axes(ax, result: ServoRun) -> None:
    """Panel a) of Figs. 7-36: e = s - s* vs t."""
    for i in range(result.e.shape[1]):
        ax.plot(result.t, result.e[:, i], label=f"e{i + 1}")
    ax.set(title="a) e = s - s*", xlabel="t (s)")
    ax.legend(fontsize=8)


def _velocity_axes(ax, result: ServoRun, title: str) -> None:
    """The camera twist (V solid, Ω dashed) vs t (panel b of Figs. 7-28, c of Figs. 30-36)."""
    for i, lab in enumerate(["Vx", "Vy", "Vz", "Wx", "Wy", "Wz"]):
        ax.plot(result.t, result.v[:, i], label=lab, ls="-" if i < 3 else "--")
    ax.set(title=title, xlabel="t (s)")
    ax.legend(fontsize=8, ncol=2)


def _image_frame(ax, intr, points: np.ndarray, title: str) -> None:
    """Image axes: the sensor rectangle (dashed), limits covering ``points`` (px) and it, v downwards."""
    lo = np.minimum(points.min(axis=0) - 40, [0, 0])
    hi = np.maximum(points.max(axis=0) + 40, [intr.width, intr.height])
    ax.add_patch(plt.Rectangle((0, 0), intr.width, intr.height, fill=False, ls="--", color="gray"))
    ax.set(xlim=(lo[0], hi[0]), ylim=(hi[1], lo[1]), xlabel="u (px)", ylabel="v (px)", aspect="equal", title=title)
    ax.legend(fontsize=8)


def plot_servo_figure(result: ServoRun, path: Path, title: str = "", dpi: int = 80) -> Path:
    """Panels a-d of Figs. 7-28 (same layout as :func:`plot_result`) into one PNG; arm runs add e) q(t).

    Args:
        result: a finished run.
        path: PNG file to write.
        title: figure title (default: features / law / scenario: reason).
        dpi: resolution.
    Returns:
        ``path``.
    """
    if result.q is not None and len(result.q):  # the arm: a sixth panel with the joint angles
        fig = plt.figure(figsize=(15, 8))
        _servo_panels(fig, result, 2, 3)
        _joint_axes(fig.add_subplot(2, 3, 5), result)
    else:
        fig = plt.figure(figsize=(11, 8))
        _servo_panels(fig, result)
    fig.suptitle(title or f"{result.features} / {result.law} / {result.scenario.name}: {result.reason}")
    return _save(fig, path, dpi)


def plot_experiment_figure(result: ServoRun, path: Path, title: str = "", dpi: int = 80) -> Path:
    """Figs. 30-36 layout: a) e = s - s*, b) ||e||, c) camera velocities.

    Args:
        result: a finished run (any plant).
        path: PNG file to write.
        title: figure title.
        dpi: resolution.
    Returns:
        ``path``.
    """
    fig, axs = plt.subplots(1, 3, figsize=(13, 4))
    _error_axes(axs[0], result)
    axs[1].plot(result.t, np.linalg.norm(result.e, axis=1))
    axs[1].set(title="b) ||e||", xlabel="t (s)")
    _velocity_axes(axs[2], result, "c) camera velocities (m/s, rad/s)")
    fig.suptitle(
        title or f"{result.features} / {result.law} / {result.scenario.name} ({result.plant}): {result.reason}"
    )
    return _save(fig, path, dpi)


def plot_image_traces(result: ServoRun, path: Path, title: str = "", dpi: int = 80) -> Path:
    """Figs. 29/34: a) initial image with the desired spots, b) final image with each spot's trace.

    Args:
        result: a finished run.
        path: PNG file to write.
        title: figure title.
        dpi: resolution.
    Returns:
        ``path``.
    """
    intr = result.scenario.intrinsics
    ps = result.x_star_pixels.reshape(-1, 2)
    px = result.pixels.reshape(len(result.pixels), len(ps), 2)
    fig, axs = plt.subplots(1, 2, figsize=(12, 5.5), layout="constrained")
    allp = np.vstack([px.reshape(-1, 2), ps])
    for k, ax in enumerate(axs):
        cur = px[0] if k == 0 else px[-1]
        if k == 1:
            for i in range(len(ps)):
                ax.plot(px[:, i, 0], px[:, i, 1], "b-", lw=0.8)
        ax.plot(cur[:, 0], cur[:, 1], "r.", ms=10, label="initial" if k == 0 else "final")
        ax.plot(ps[:, 0], ps[:, 1], "ko", mfc="none", ms=10, label="desired")
        for i in range(len(ps)):
            ax.annotate(str(i + 1), cur[i], textcoords="offset points", xytext=(5, 5))
        _image_frame(ax, intr, allp, "a) initial image" if k == 0 else "b) final image and spot traces")
    fig.suptitle(title or f"{result.scenario.name}: image")
    return _save(fig, path, dpi)


def plot_block_diagram(
    blocks: list[str], edges: list[tuple[str, str, str]], path: Path, title: str = "", dpi: int = 100
) -> Path:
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
        ax.text(
            (x0 + x1) / 2,
            y + lift + (0.03 if forward else -0.03),
            lab,
            ha="center",
            va="bottom" if forward else "top",
            fontsize=7,
        )
    ax.set(xlim=(-1.3, 2.6 * (n - 1) + 1.3), ylim=(-1.9, 1.9), aspect="equal")
    ax.axis("off")
    if title:
        ax.set_title(title)
    return _save(fig, path, dpi)
