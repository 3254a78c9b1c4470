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
