"""Report section ``sensing``: a rendered frame with its detections (Figs. 6/9 from pixels) and rendered-loop runs.

The frames are rendered by Drake (RenderEngineVtk), formed (blur, noise, ...) and detected
(sensing/); the runs close the loop on those pixels (``--sensing rendered``) beside the same run with
analytic, noise-free pixels. Called from :func:`ptp_drake.report.reproduce` (one hook).
"""

from __future__ import annotations

import copy
import time

import cv2
import numpy as np

from ..poses import initial_camera_pose
from ..progress import Progress
from ..sensing.detect import detect
from ..sensing.frames import draw_detections
from ..sensing.identify import EpipolarModel
from ..sensing.render import FrameRenderer
from ..simulate import simulate
from .config import Figure, ReproduceConfig, Section
from .html import esc, html_table
from .runs import fmt, scenario_for

#: Rendered-loop runs (scenario, features, law) of the report (each costs about its duration in wall time:
#: rendering is ~27 ms of the 40 ms period; benchmarks/sensing_convergence.py runs the full study).
SENSING_RUNS = (("ideal", "corrected", "constant"),)


def sensing_units(cfg: ReproduceConfig) -> int:
    """How many progress ticks sensing_section makes."""
    return 3 + len(_runs(cfg))


def _runs(cfg: ReproduceConfig):
    return SENSING_RUNS


def _tick(bar: Progress | None, label: str) -> None:
    if bar is not None:
        bar.update(label=f"reproduce: {label}".ljust(48))


def _frame_figure(cfg: ReproduceConfig, name: str, stem: str, at_goal: bool) -> tuple[Figure, dict]:
    """Render, form and detect one frame of a scenario (initial or desired pose); draw it."""
    sc = scenario_for(name, cfg)
    renderer = FrameRenderer(sc)
    X_WC = initial_camera_pose(sc)
    if at_goal:
        from pydrake.math import RigidTransform, RotationMatrix

        X_WC = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.0, 0.0, sc.depth])
    image = renderer.render(X_WC)
    model = EpipolarModel.from_scenario(sc)
    det = detect(image, model, sc.sensing)
    from ..camera import project

    true = project(sc.intrinsics, renderer.spots_C(X_WC))
    err = np.linalg.norm(det.pixels - true, axis=1)
    where = f"desired pose (Z* = {sc.depth:.2f} m)" if at_goal else "initial pose"
    rgb = draw_detections(image, det, model, f"{name}, {where}")
    path = cfg.fig_dir / f"{stem}.png"
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    data = {
        "scenario": name,
        "pose": "desired" if at_goal else "initial",
        "status": det.identification.status,
        "detected_px": [[float(v) for v in p] if ok else None for p, ok in zip(det.pixels, det.valid)],
        "true_px": [[float(v) for v in p] for p in true],
        "error_px": [float(e) if np.isfinite(e) else None for e in err],
    }
    caption = (
        f"Figs. 6/9 from pixels ({name}, {where}): the frame rendered by Drake's VTK engine with the scenario's "
        "true intrinsics, formed (blur, ambient light, read and shot noise, 8 bits), the spots detected (top-hat "
        "threshold, connected components, intensity-weighted centroids) and identified by the epipolar "
        "segments of the sensor model (estimated intrinsics; coloured lines, depth 0.2-2.5 m). Detection error "
        "against camera.project: " + ", ".join(f"{e:.3f}" for e in err) + " px."
    )
    return Figure(f"fig/{path.name}", "Figs. 6/9 (pixels)", caption, "sensing"), data


def _run_pair(key, cfg: ReproduceConfig) -> tuple[dict, object, object]:
    name, features, law = key
    sc = scenario_for(name, cfg)
    a_sc = copy.deepcopy(sc)
    a_sc.pixel_noise_std = 0.0
    analytic = simulate(a_sc, features, law)
    rendered = simulate(copy.deepcopy(sc), features, law, sensing="rendered")
    n = min(len(analytic.e), len(rendered.e))
    de = np.abs(rendered.e[:n] - analytic.e[:n])
    rec = {
        "scenario": name,
        "features": features,
        "law": law,
        "reason_rendered": rendered.reason,
        "reason_analytic": analytic.reason,
        "ratio_rendered": float(np.linalg.norm(rendered.e[-1]) / np.linalg.norm(rendered.e[0])),
        "ratio_analytic": float(np.linalg.norm(analytic.e[-1]) / np.linalg.norm(analytic.e[0])),
        "max_abs_de": float(de.max()),
        "detection_rms_px": rendered.extra["detection_rms_px"],
        "detection_max_px": rendered.extra["detection_max_px"],
        "lost_frames": rendered.extra["lost_frames"],
    }
    return rec, rendered, analytic


def _plot_pairs(pairs, path, dpi: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(pairs), figsize=(6.0 * len(pairs), 3.6), squeeze=False)
    for ax, (rec, r, a) in zip(axes[0], pairs):
        for j in range(a.e.shape[1]):
            (line,) = ax.plot(a.t, a.e[:, j], lw=1.0, label=f"e{j + 1} analytic")
            ax.plot(r.t, r.e[:, j], "--", lw=1.2, color=line.get_color(), label=f"e{j + 1} rendered")
        ax.set_title(f"{rec['features']} / {rec['law']} / {rec['scenario']}: max |de| = {rec['max_abs_de']:.3g}")
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def _runs_table(recs: list[dict]) -> str:
    """The rendered-vs-analytic runs as an HTML table."""
    rows = [
        [
            esc(r["scenario"]),
            esc(r["features"]),
            r["law"],
            esc(f"{r['reason_rendered']} / {r['reason_analytic']}"),
            f"{fmt(r['ratio_rendered'])} / {fmt(r['ratio_analytic'])}",
            fmt(r["max_abs_de"], 3),
            f"{fmt(r['detection_rms_px'], 3)} / {fmt(r['detection_max_px'], 3)}",
            str(r["lost_frames"]),
        ]
        for r in recs
    ]
    table = html_table(
        [
            "scenario",
            "features",
            "law",
            "outcome rendered / analytic",
            "|e(T)|/|e(0)| rendered / analytic",
            "max |e_rendered - e_analytic|",
            "detection RMS / max (px)",
            "lost frames",
        ],
        rows,
    )
    return table


def sensing_section(cfg: ReproduceConfig, bar: Progress | None = None) -> Section:
    """Rendered frames with detections and the rendered-loop runs beside the analytic ones.

    Args:
        cfg: report settings.
        bar: progress bar (sensing_units ticks).
    Returns:
        The section (data: the frames' detections and the run records).
    """
    t0 = time.perf_counter()
    figs, frames = [], []
    for stem, name, goal in (("sensing_frame_initial", "ideal", False), ("sensing_frame_desired", "coarse", True)):
        fig, data = _frame_figure(cfg, name, stem, goal)
        figs.append(fig)
        frames.append(data)
        _tick(bar, f"sensing frame {name}")
    pairs, walls = [], {}
    for key in _runs(cfg):
        t1 = time.perf_counter()
        pairs.append(_run_pair(key, cfg))
        walls["/".join(key)] = time.perf_counter() - t1
        _tick(bar, f"rendered run {'/'.join(key)}")
    path = cfg.fig_dir / "sensing_runs.png"
    _plot_pairs(pairs, path, cfg.dpi)
    figs.append(
        Figure(
            f"fig/{path.name}",
            "extra",
            "e(t) of the loop closed on rendered, formed and detected frames (dashed) beside the same run with "
            "analytic noise-free pixels (solid); the difference comes from the detection error only.",
            "sensing",
        )
    )
    _tick(bar, "sensing figure")
    recs = [p[0] for p in pairs]
    table = _runs_table(recs)
    note = (
        f"Free camera, {cfg.run_duration:g} s per run, --sensing rendered (renderer, image formation, detector, "
        "epipolar identification in front of the feature extractor; a lost frame holds the last command, a spot "
        "lost longer than 0.2 s ends the run with spot_lost). Not in the paper, which reads the spots from its "
        "images without describing the detector. The full study (corrected, area-angles and plane under ideal, "
        "coarse and two misalignments, and on the arm), the detector and the conventions: docs/sensing.md."
    )
    return Section(
        "sensing",
        "Sensing from images: rendered frames and the loop on pixels",
        note=note,
        html=table,
        figures=figs,
        data={"frames": frames, "runs": recs},
        timings={"sensing": time.perf_counter() - t0, "sensing_runs": walls},
    )
