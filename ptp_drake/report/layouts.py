"""Report section ``layouts``: which feature sets take which laser layouts, how they converge on a plane, and the
curvature a five-laser layout with a central beam observes on a sphere.

(i) For every registered feature set, its ``layouts`` capability and ``check_layout``'s verdict on the 3-laser
ring, the paper's cross and the curvature layout. (ii) Noise-free runs from the default first pose (30 deg,
1.05 m; analytic route, the true sensor as the model) of the 3-laser ring and the curvature layout with `plane`,
`points` and `depths`: the final depth and normal errors. (iii) `depths` on spheres with 0.1 px of pixel noise,
started near the goal, without ``surface_radius``: the radius ``simulate`` reports (``observed_surface``, the mean
image of the last OBSERVED_WINDOW_S seconds) against R, beside the first-order prediction of its spread.
"""

from __future__ import annotations

import dataclasses as dc
import time
from typing import Any

import numpy as np

from ..config import Intrinsics, LaserCross, load_scenario, ring_layout
from ..config.surface import SurfaceConfig
from ..errors import ConfigError
from ..features import feature_names, make_feature_set
from ..features.depths import depth_model, kappa_std
from ..geometry import intersect_plane
from ..progress import Progress
from ..sensor import Sensor
from ..servo import run_of
from ..simulate import OBSERVED_WINDOW_S, simulate
from .config import Figure, ReproduceConfig, Section
from .html import esc, html_table

RING_RADIUS = 0.12
#: The curvature layout: a ring of 4 lasers (radius 0.12 m, on the diagonals) and a central beam, mounted 7 cm off
#: the camera centre along X_C, lasers parallel to the optical axis (docs/layouts.md).
CURVATURE_TRANSLATION = (0.07, 0.0, 0.0)
LOOP_FEATURES = ("plane", "points", "depths")
#: Sphere runs: 0.1 px of noise, lambda = 0.6, started 2 cm beyond Z* and (-3, 2) deg off, 20 s (the last
#: OBSERVED_WINDOW_S averaged). Quick: R = 2 m (the widest spread), 3 seeds, 10 s noise-free runs of the loop table.
PIXEL_NOISE = 0.1
SPHERE_START: dict[str, Any] = dict(initial_tilt_deg=[-3.0, 2.0], dz=0.02, duration=20.0)
QUICK: dict[str, Any] = dict(radii=(2.0,), seeds=3, loop_duration=10.0)
FULL: dict[str, Any] = dict(radii=(0.5, 1.0, 2.0), seeds=10, loop_duration=30.0)


def curvature_cross() -> LaserCross:
    """The five-laser layout that sees curvature (CURVATURE_TRANSLATION, unrotated)."""
    layout = ring_layout(4, RING_RADIUS, rotation_deg=45.0, central=True)
    return LaserCross(translation=list(CURVATURE_TRANSLATION), layout=layout)


def ring3_cross() -> LaserCross:
    """A 3-laser ring of radius 0.12 m mounted at (0.03, 0.02, 0.01) m, (2, -3, 5) deg (docs/layouts.md)."""
    return LaserCross(translation=[0.03, 0.02, 0.01], rpy_deg=[2.0, -3.0, 5.0], layout=ring_layout(3, RING_RADIUS))


def layout_cases() -> dict[str, LaserCross]:
    """The sensors of the section by label."""
    return {"3-laser ring": ring3_cross(), "paper's cross": LaserCross(), "5-laser, central beam": curvature_cross()}


def capability_rows() -> list[dict]:
    """Per registered feature set: ``layouts`` and, per sensor, None (accepted) or check_layout's message."""
    rows = []
    for name in feature_names():
        fs = make_feature_set(name)
        verdicts: dict[str, str | None] = {}
        for label, cross in layout_cases().items():
            try:
                fs.check_layout(cross)
                verdicts[label] = None
            except ConfigError as exc:
                verdicts[label] = str(exc)
        rows.append({"features": name, "layouts": fs.layouts, "refusals": verdicts})
    return rows


def scenario_of(cross: LaserCross, duration: float, **fields):
    """The ``ideal`` scenario with ``cross``'s layout and mount, lambda = 0.6, ``fields`` replaced."""
    sc = load_scenario("ideal")
    sc.cross.layout, sc.cross.translation, sc.cross.rpy_deg = cross.layout, cross.translation, cross.rpy_deg
    return dc.replace(sc, gain=0.6, duration=duration, **fields)


def loop_rows(duration: float) -> list[dict]:
    """Noise-free runs from the default first pose of the 3-laser ring and the curvature layout, LOOP_FEATURES."""
    rows = []
    for label in ("3-laser ring", "5-laser, central beam"):
        for f in LOOP_FEATURES:
            s = simulate(run_of(scenario_of(layout_cases()[label], duration), f, sensor="true")).summary()
            rows.append({"layout": label, "features": f, "duration_s": duration, "reason": s["reason"],
                         "final_depth_error_mm": s["final_depth_error_mm"],
                         "final_normal_error_deg": s["final_parallelism_error_deg"]})  # fmt: skip
    return rows


def sphere_run(R: float, seed: int) -> dict:
    """`depths` on a convex sphere of radius R, PIXEL_NOISE, from SPHERE_START: what summary.json reports."""
    st = SPHERE_START
    sc = scenario_of(curvature_cross(), st["duration"], pixel_noise_std=PIXEL_NOISE, seed=seed,
                     surface=SurfaceConfig(kind="sphere", radius=R), initial_tilt_deg=list(st["initial_tilt_deg"]))  # fmt: skip
    sc.initial_distance = sc.depth + st["dz"]
    s = simulate(run_of(sc, "depths", sensor="true")).summary()
    obs = s["observed_surface"]
    out = {"radius_m": R, "seed": seed, "reason": s["reason"], "settled": obs["settled"], "frames": obs["frames"],
           "drift_sigmas": obs["drift_sigmas"],
           "final_depth_error_mm": s["final_depth_error_mm"]}  # fmt: skip
    if obs["settled"]:
        out.update(sphere_radius_m=obs["sphere_radius"], paraboloid_radius_m=obs["radius"],
                   axis_depth_error_mm=1e3 * (obs["axis_depth"] - sc.depth))  # fmt: skip
    return out


def predicted_radius_std(cross: LaserCross, R: float, frames: int, Z: float = 0.6) -> float:
    """First-order std of the observed radius (m) over ``frames`` frames of PIXEL_NOISE, perpendicular at Z:
    features.depths.kappa_std times R^2."""
    intr = Intrinsics()
    sensor = Sensor.from_cross(cross, intr, "prediction")
    model = depth_model(sensor.p_CO, sensor.u_C)
    Zi = intersect_plane(np.array([0.0, 0.0, 1.0]), -Z, sensor.p_CO, sensor.u_C)[model.used, 2]
    return kappa_std(model, Zi, PIXEL_NOISE, intr.fku, frames) * R * R


def sphere_summary(runs: list[dict], R: float) -> dict:
    """Mean, std and worst relative error (%) of the settled runs at R, the prediction, the worst axis-depth
    errors (None where no run settled)."""
    at = [r for r in runs if r["radius_m"] == R]
    rs = [r for r in at if r["settled"]]
    out: dict = {"radius_m": R, "runs": len(at), "settled": len(rs),
                 "worst_final_depth_error_mm": max(abs(r["final_depth_error_mm"]) for r in at)}  # fmt: skip
    if not rs:
        return out
    rel = 100.0 * np.array([r["sphere_radius_m"] / R - 1.0 for r in rs])
    frames = rs[0]["frames"]
    out.update(
        frames=frames,
        predicted_std_pct=100.0 * predicted_radius_std(curvature_cross(), R, frames) / R,
        mean_error_pct=float(np.mean(rel)),
        std_error_pct=float(np.std(rel)),
        worst_error_pct=float(np.max(np.abs(rel))),
        paraboloid_radius_m=float(np.mean([r["paraboloid_radius_m"] for r in rs])),
        worst_axis_depth_error_mm=max(abs(r["axis_depth_error_mm"]) for r in rs),
    )
    return out


def _fmt(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def _capability_html(rows: list[dict]) -> str:
    labels = list(layout_cases())
    cells = [
        [esc(r["features"]), r["layouts"]]
        + ["yes" if r["refusals"][k] is None else f'<span title="{esc(r["refusals"][k])}">no</span>' for k in labels]
        for r in rows
    ]
    return html_table(["features", "layouts"] + [esc(k) for k in labels], cells, "layouts")


def _loop_html(rows: list[dict]) -> str:
    cells = [[esc(r["layout"]), esc(r["features"]), f"{r['duration_s']:g}", esc(r["reason"]),
              f"{r['final_depth_error_mm']:.2e}", f"{r['final_normal_error_deg']:.2e}"] for r in rows]  # fmt: skip
    return html_table(["layout", "features", "run (s)", "end", "depth error (mm)", "normal error (deg)"], cells, "loop")


def _sphere_html(summary: list[dict]) -> str:
    cells = [[f"{s['radius_m']:g}", f"{s['settled']} / {s['runs']}", str(s.get("frames", "-")),
              _fmt(s.get("predicted_std_pct"), ".2f"), _fmt(s.get("std_error_pct"), ".2f"),
              _fmt(s.get("mean_error_pct"), "+.2f"), _fmt(s.get("worst_error_pct"), ".2f"),
              _fmt(s.get("paraboloid_radius_m"), ".4f"), _fmt(s.get("worst_axis_depth_error_mm"), ".3f"),
              f"{s['worst_final_depth_error_mm']:.3f}"] for s in summary]  # fmt: skip
    head = ["R (m)", "settled / runs", "frames", "predicted std (%)", "std (%)", "mean error (%)", "worst (%)",
            "paraboloid radius (m)", "axis depth, worst (mm)", "final depth error, worst (mm)"]  # fmt: skip
    return html_table(head, cells, "sphere")


def _plot_spheres(runs: list[dict], summary: list[dict], path, dpi: int) -> None:
    """a) observed radius / R - 1 per run against R, +-5 % and +-2 predicted std; b) the final axis point - Z*."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    ok = [r for r in runs if r["settled"]]
    a.plot([r["radius_m"] for r in ok], [100.0 * (r["sphere_radius_m"] / r["radius_m"] - 1.0) for r in ok], "x",
           label="exact sphere, per run")  # fmt: skip
    a.plot([r["radius_m"] for r in ok], [100.0 * (r["paraboloid_radius_m"] / r["radius_m"] - 1.0) for r in ok], ".",
           mfc="none", label="paraboloid, per run")  # fmt: skip
    s = [v for v in summary if "predicted_std_pct" in v]
    Rs = [v["radius_m"] for v in s]
    for sign in (1.0, -1.0):
        a.plot(Rs, [sign * 2.0 * v["predicted_std_pct"] for v in s], "k:", lw=0.8,
               label="±2 predicted std" if sign > 0 else None)  # fmt: skip
        a.axhline(sign * 5.0, color="r", lw=0.8, label="±5 %" if sign > 0 else None)
    a.set(xscale="log", xlabel="R (m)", ylabel="observed radius / R - 1 (%)", title="a) observed radius")
    b.plot([r["radius_m"] for r in runs], [r["final_depth_error_mm"] for r in runs], "x")
    b.set(xscale="log", xlabel="R (m)", ylabel="axis point - Z* (mm)", title="b) true axis point at the end")
    for ax in (a, b):
        ax.set_xticks(Rs or [1.0], [f"{R:g}" for R in Rs] or ["1"])
        ax.minorticks_off()
    a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def layouts_section(cfg: ReproduceConfig, bar: Progress | None = None) -> Section:
    """Laser layouts: the capability table, the loop table and the sphere table with its figure.

    Args:
        cfg: report settings (``quick``: QUICK, else FULL; ``seed``: the first noise seed).
        bar: progress bar (one unit).
    Returns:
        The section (data: ``capabilities``, ``loop``, ``spheres`` runs and ``sphere_summary``).
    """
    spec = QUICK if cfg.quick else FULL
    t0 = time.perf_counter()
    caps = capability_rows()
    loops = loop_rows(spec["loop_duration"])
    t1 = time.perf_counter()
    runs = [sphere_run(R, cfg.seed + k) for R in spec["radii"] for k in range(spec["seeds"])]
    summary = [sphere_summary(runs, R) for R in spec["radii"]]
    path = cfg.fig_dir / "layouts_spheres.png"
    _plot_spheres(runs, summary, path, cfg.dpi)
    if bar is not None:
        bar.update(label="reproduce: layouts".ljust(48))
    worst = max((s.get("worst_error_pct", float("inf")) for s in summary), default=float("inf"))
    cap = (
        f"Curvature layout (a ring of 4 lasers of radius {RING_RADIUS:g} m on the diagonals and a central beam, "
        f"mounted {100 * CURVATURE_TRANSLATION[0]:g} cm off the camera centre), features depths, spheres of radius R "
        f"without surface_radius, {PIXEL_NOISE:g} px of pixel noise, {SPHERE_START['duration']:g} s runs from "
        f"{1e3 * SPHERE_START['dz']:g} mm and {tuple(SPHERE_START['initial_tilt_deg'])} deg off the goal, "
        f"{spec['seeds']} seeds per radius: a) the radius simulate reports (the mean image of the last "
        f"{OBSERVED_WINDOW_S:g} s), exact sphere and paraboloid, with ±5 % and ±2 first-order standard deviations; "
        f"b) the true distance along the optical axis at the end, minus Z*. Ours: worst radius error {worst:.2f} %. Full numbers: docs/layouts.md."
    )
    note = (
        "Capabilities: check_layout's verdict (hover a 'no' for its message). Loop: noise-free runs from the default "
        "first pose (30°, 1.05 m), λ = 0.6, the true sensor as the model. Spheres: runs whose last window had not "
        "settled (simulate flags them) are counted, not averaged."
    )
    data = {"capabilities": caps, "loop": loops, "window_s": OBSERVED_WINDOW_S, "pixel_noise_px": PIXEL_NOISE,
            "spheres": runs, "sphere_summary": summary}  # fmt: skip
    return Section(
        "layouts",
        "Laser layouts",
        note=note,
        html=_capability_html(caps) + _loop_html(loops) + _sphere_html(summary),
        figures=[Figure(f"fig/{path.name}", "laser layouts: curvature", cap, "layouts")],
        data=data,
        timings={"layouts_tables": t1 - t0, "layouts_spheres": time.perf_counter() - t1},
    )
