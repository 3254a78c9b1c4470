"""Report section ``curved``: curved parts (the curvature table of stability/curvature.py) and moving parts (the lag
table of tracking.py), with a figure each.

Curved: for each feature set, law, sphere or cylinder (convex, concave) and radius, Linearize's verdict at the
curved equilibrium beside the verdict of a run from near the goal (:func:`~ptp_drake.stability.curvature.
curvature_table`); the figure draws the depth offset and the normal error against the radius with the sphere's
closed form R - sqrt(R^2 - L^2) (config.surface.sphere_depth_offset). Moving: a plane receding along its normal at
1, 2, 5 mm/s, proportional law and Kalman feedforward (:func:`~ptp_drake.tracking.lag_table`); the figure draws
the depth lag against time with the steady lag r / (lambda sigma) (tracking.steady_error) as a line.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..config.surface import sphere_depth_offset
from ..progress import Progress
from ..stability.curvature import FAMILIES, RADII, CurvatureRow, curvature_table
from ..tracking import TABLE_MOTIONS, lag_table, steady_error
from .config import Figure, ReproduceConfig, Section
from .html import esc, html_table

#: Quick report: one feature set and law, spheres and cylinders along y, two radii, 15 s runs.
QUICK_CURVATURE: dict[str, Any] = dict(features=("corrected",), laws=("constant",), radii=(0.5, 2.0), duration=15.0)
#: Full report: two feature sets, both laws, the radii of docs/surfaces.md, 60 s runs.
FULL_CURVATURE: dict[str, Any] = dict(
    features=("corrected", "points"), laws=("constant", "current"), radii=RADII, duration=60.0
)
CURVATURE_FAMILIES = ("sphere", "sphere, concave", "cylinder y", "cylinder y, concave")
#: Quick report: corrected features, 1 and 5 mm/s, lambda = 0.5, 15 s runs; full: the paper's gain, 60 s, two
#: feature sets, every motion of docs/tracking.md.
QUICK_TRACKING: dict[str, Any] = dict(features=("corrected",), gain=0.5, duration=15.0, motions=TABLE_MOTIONS[0:3:2])
FULL_TRACKING: dict[str, Any] = dict(features=("corrected", "points"), gain=None, duration=60.0, motions=TABLE_MOTIONS)
FEEDFORWARDS = ("none", "kalman")
BASELINE = 0.15


def _verdict(v: bool | None) -> str:
    return "-" if v is None else ("S" if v else "U")


def _row_json(r: CurvatureRow) -> dict:
    """A curvature row for results.json (sigma as [re, im] pairs)."""
    return {
        "features": r.features,
        "law": r.law,
        "family": r.family,
        "radius_m": r.radius,
        "linearized_stable": r.linearized_stable,
        "sigma": None if r.sigma is None else [[z.real, z.imag] for z in r.sigma],
        "goal_depth_error_mm": r.goal_depth_error_mm,
        "goal_normal_error_deg": r.goal_normal_error_deg,
        "reason": r.reason,
        "simulated_stable": r.simulated_stable,
        "final_depth_error_mm": r.final_depth_error_mm,
        "final_normal_error_deg": r.final_normal_error_deg,
        "agree": r.agree,
    }


def _curvature_html(rows: list[CurvatureRow]) -> str:
    """One line per feature set, law and family; per radius 'Linearize / run, depth offset at the equilibrium'."""
    radii = sorted({r.radius for r in rows})
    by = {(r.features, r.law, r.family, r.radius): r for r in rows}
    cells = []
    for f, law, fam in dict.fromkeys((r.features, r.law, r.family) for r in rows):
        line = [esc(f), law, esc(fam)]
        for R in radii:
            r = by[(f, law, fam, R)]
            depth = "" if r.goal_depth_error_mm is None else f", {r.goal_depth_error_mm:+.2f} mm"
            text = f"{_verdict(r.linearized_stable)} / {_verdict(r.simulated_stable)}{depth}"
            line.append(text if r.agree else f"<b>{esc(text)}</b>")
        cells.append(line)
    return html_table(["features", "law", "surface"] + [f"R = {R:g} m" for R in radii], cells, "curvature")


def _plot_curvature(rows: list[CurvatureRow], path, dpi: int) -> None:
    """Depth offset (Linearize's equilibrium, the run's end) and final normal error against R, first set and law."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = [r for r in rows if (r.features, r.law) == (rows[0].features, rows[0].law)]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    Rs = np.geomspace(min(r.radius for r in first), max(r.radius for r in first), 100)
    for sign, name in ((1.0, "convex"), (-1.0, "concave")):
        a.plot(Rs, [1e3 * sphere_depth_offset(sign * R, BASELINE) for R in Rs], "k-", lw=0.8,
               label=f"sphere {name}: {'-' if sign > 0 else '+'}(R - √(R² - L²))")  # fmt: skip
    for k, fam in enumerate(dict.fromkeys(r.family for r in first)):
        fr = [r for r in first if r.family == fam]
        c = f"C{k}"
        lin = [(r.radius, r.goal_depth_error_mm) for r in fr if r.goal_depth_error_mm is not None]
        sim = [(r.radius, r.final_depth_error_mm, r.final_normal_error_deg) for r in fr if r.simulated_stable]
        if lin:
            a.plot(*zip(*lin), "o", mfc="none", color=c, label=f"{fam}: Linearize")
        if sim:
            a.plot([s[0] for s in sim], [s[1] for s in sim], "x", color=c, label=f"{fam}: run")
            b.plot([s[0] for s in sim], [s[2] for s in sim], "x-", color=c, label=fam)
    a.set(xscale="log", xlabel="R (m)", ylabel="depth offset (mm)", title="a) axis distance - Z*")
    b.set(xscale="log", xlabel="R (m)", ylabel="normal error (deg)", title="b) final normal error (settled runs)")
    a.legend(fontsize=7)
    b.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def _plot_tracking(histories: list, closed: dict, path, dpi: int) -> None:
    """Depth lag against time per speed, proportional law (solid) and Kalman feedforward (dashed), closed form."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    speeds = list(closed)
    for label, ff, _run, lag in histories:
        c = f"C{speeds.index(label)}"
        ax.plot(lag.t, 1e3 * lag.depth_t, "-" if ff == "none" else "--", color=c, lw=1.0, label=f"{label}, {ff}")
    for label, z in closed.items():
        ax.axhline(z, color=f"C{speeds.index(label)}", lw=0.6, ls=":")
    ax.axhline(np.nan, color="k", lw=0.6, ls=":", label="r / (λσ)")
    ax.set(xlabel="t (s)", ylabel="depth lag Z - Z* (mm)", title="Plane receding along its normal")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def curvature_part(cfg: ReproduceConfig) -> tuple[str, Figure, dict]:
    """The curvature table, its figure and its data."""
    spec = QUICK_CURVATURE if cfg.quick else FULL_CURVATURE
    rows = curvature_table(spec["features"], spec["laws"], CURVATURE_FAMILIES, spec["radii"],
                           duration=spec["duration"])  # fmt: skip
    path = cfg.fig_dir / "curvature.png"
    _plot_curvature(rows, path, cfg.dpi)
    sph = [r for r in rows if r.family.startswith("sphere") and r.goal_depth_error_mm is not None]
    worst = max((abs(r.goal_depth_error_mm - 1e3 * sphere_depth_offset(_signed(r), BASELINE)) for r in sph),
                default=float("nan"))  # fmt: skip
    bad = [r for r in rows if not r.agree]
    cap = (
        f"Curved parts: a) the depth offset (axis distance - Z*) at Linearize's equilibrium (circles) and at the end "
        f"of a {spec['duration']:g} s run from 2 cm and (2, -1.5)° off the goal (crosses) against the radius, with "
        f"the sphere's closed form ∓(R - √(R² - L²)) (lines, L = {BASELINE:g} m); b) the final normal error of the "
        f"runs that settled. Features {rows[0].features}, {rows[0].law} law, Z* = 60 cm, λ = 0.5. Ours: on the "
        f"spheres the equilibrium's offset is the closed form within {worst:.1e} mm; Linearize and the run agree in "
        f"{len(rows) - len(bad)} of {len(rows)} configurations. Full table: docs/surfaces.md."
    )
    data = {"families": list(CURVATURE_FAMILIES), "duration_s": spec["duration"], "baseline_m": BASELINE,
            "rows": [_row_json(r) for r in rows]}  # fmt: skip
    return _curvature_html(rows), Figure(f"fig/{path.name}", "curved parts", cap, "curved"), data


def _signed(r: CurvatureRow) -> float:
    """The radius with sphere_depth_offset's sign convention (< 0: concave)."""
    return -r.radius if FAMILIES[r.family][1] else r.radius


def tracking_part(cfg: ReproduceConfig) -> tuple[str, Figure, dict]:
    """The lag table, the depth-lag figure and their data."""
    spec = QUICK_TRACKING if cfg.quick else FULL_TRACKING
    histories: list = []

    def keep(label, fs, ff, run, lag):
        if fs == spec["features"][0] and "along n" in label:
            histories.append((label, ff, run, lag))

    rows = lag_table(spec["features"], FEEDFORWARDS, spec["duration"], spec["motions"], gain=spec["gain"],
                     on_lag=keep)  # fmt: skip
    run = histories[0][2]
    lam, T, N = run.scenario.gain, run.scenario.period, run.scenario.faults.latency_frames
    speeds = {label: -tw[5] for label, tw in spec["motions"] if not any(tw[:3])}
    closed = {label: 1e3 * steady_error(1.0, lam, T, N, "none", v).real for label, v in speeds.items()}
    path = cfg.fig_dir / "tracking.png"
    _plot_tracking(histories, closed, path, cfg.dpi)
    cap = (
        f"Moving parts: depth lag Z - Z* against time of a plane receding along its normal at "
        f"{', '.join(speeds)} (features {spec['features'][0]}, ideal sensor, λ = {lam:g} s⁻¹, T = {1e3 * T:g} ms, "
        f"N = {N} frames, {spec['duration']:g} s, started parallel 2 cm beyond Z*): proportional law (solid), "
        f"--feedforward kalman (dashed), the steady lag r / (λσ) of the sampled loop, σ = 1 (dotted). Ours: "
        + "; ".join(
            f"{r[0]} {r[2]}: {r[4]:.3g} mm ({r[5]:.3f}× the exact steady depth {r[3]:.3g} mm)"
            for r in rows
            if r[1] == spec["features"][0] and r[0] in speeds
        )
        + ". Derivation: docs/tracking.md."
    )
    table = html_table(
        ["motion", "features", "feedforward", "closed form", "measured", "measured / closed", "end"],
        [[esc(r[0]), esc(r[1]), r[2], f"{r[3]:.4g}", f"{r[4]:.4g}", f"{r[5]:.3g}", r[6]] for r in rows],
        "lag",
    )
    keys = ("motion", "features", "feedforward", "closed_form", "measured", "ratio", "reason")
    data = {"gain": lam, "period_s": T, "latency_frames": N, "duration_s": spec["duration"],
            "rows": [dict(zip(keys, r)) for r in rows], "steady_lag_mm": closed}  # fmt: skip
    return table, Figure(f"fig/{path.name}", "moving parts", cap, "curved"), data


def curved_section(cfg: ReproduceConfig, bar: Progress | None = None) -> Section:
    """Curved and moving parts: the curvature table and figure, the lag table and the depth-lag figure.

    Args:
        cfg: report settings (``quick``: one feature set and law, two radii, short runs).
        bar: progress bar (two units).
    Returns:
        The section (data: ``curvature`` rows, ``tracking`` lag rows and steady lags).
    """
    t0 = time.perf_counter()
    curv_html, curv_fig, curv = curvature_part(cfg)
    if bar is not None:
        bar.update(label="reproduce: curvature table".ljust(48))
    t1 = time.perf_counter()
    lag_html, lag_fig, lag = tracking_part(cfg)
    if bar is not None:
        bar.update(label="reproduce: lag table".ljust(48))
    note = (
        "Cells of the curvature table: Linearize's verdict / the run's verdict (S stable, U unstable, - no "
        "equilibrium), then the depth offset at the equilibrium; bold where they disagree. Lag table: depth lag (mm) "
        "for the motions along n, angular lag (deg) for the rotation; closed form: the exact steady depth "
        "(tracking.steady_depth) or ω / λ."
    )
    return Section(
        "curved",
        "Curved and moving parts",
        note=note,
        html=curv_html + lag_html,
        figures=[curv_fig, lag_fig],
        data={"curvature": curv, "tracking": lag},
        timings={"curvature": t1 - t0, "tracking": time.perf_counter() - t1},
    )
