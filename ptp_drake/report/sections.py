"""The sections of the report, one function each; every one returns a :class:`~.config.Section`.

``diagram`` (the Drake loop), ``runs`` (Sections 5-8 run matrix), ``figures`` (Figs. 6-28),
``fig26`` (closed form vs simulation), ``table2``, ``maps`` (Figs. 12, 17-21, 42-43) and
``arm`` (Section 9, Figs. 29-36 and the runs behind the paper's last two claims).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .. import maps as mp
from ..analytic import decoupled_fixed_point
from ..config import load_scenario
from ..features import FEATURE_SETS, feature_label
from ..global_analysis import plot_fig26, plot_fig42_43
from ..progress import Progress
from ..simulate import SimulationResult
from ..table2 import COLUMNS, NOT_DECIDED, ROTATION_RANGE_DEG, table2
from .config import Figure, ReproduceConfig, Section
from .diagram import render_diagram
from .figures import (
    ARM_CLAIM_RUNS,
    ARM_CLAIMS,
    ARM_FIGURES,
    DIFFERENCES,
    EXTRA_FIGURES,
    LAWS_ORDER,
    PAPER_CLAIMS,
    SCENARIOS_ORDER,
    SIM_FIGURES,
)
from .html import esc, html_table
from .runs import (
    RunKey,
    caption,
    differences_text,
    draw,
    epipolar_intersection,
    floats,
    fmt,
    ours_text,
    outcome_text,
    run_matrix,
    run_record,
    verdict_text,
)


def camera_runs() -> tuple[RunKey, ...]:
    """Runs of the ``runs`` section: every registered feature set x law x {ideal, misaligned}, free camera."""
    return tuple((sc, f, law) for sc in SCENARIOS_ORDER for f in FEATURE_SETS for law in LAWS_ORDER)


#: Runs of the ``arm`` section (figure runs and the Section 9 claim runs), in a fixed order.
ARM_RUNS: tuple[RunKey, ...] = tuple(
    sorted(
        {(s.scenario, s.features, s.law) for s in ARM_FIGURES}
        | {(s.scenario, s.features, s.law) for _, s in ARM_CLAIM_RUNS}
    )
)


def _tick(bar: Progress | None, label: str) -> None:
    if bar is not None:
        bar.update(label=f"reproduce: {label}".ljust(48))


def _runs_table(recs: list[dict]) -> str:
    """Each run beside the paper's claim (HTML)."""
    rows = [
        [
            esc(r["scenario"]),
            esc(feature_label(r["features"])),
            r["law"],
            esc(outcome_text(r)),
            fmt(r["e0_norm"]),
            fmt(r["eT_norm"]),
            fmt(r["ratio"], 3),
            f"{r['T']:.2f}",
            esc(f"{r['paper']['claim']} ({r['paper']['where']})" if "paper" in r else ""),
            "<b>differs</b>" if r.get("agrees") is False else verdict_text(r),
        ]
        for r in recs
    ]
    return html_table(
        ["scenario", "features", "law", "ours", "‖e(0)‖", "‖e(T)‖", "‖e(T)‖/‖e(0)‖", "T (s)", "paper", "verdict"],
        rows,
        "runs",
    )


def diagram_section(cfg: ReproduceConfig, bar: Progress | None = None) -> Section:
    """The servo diagram picture (Graphviz when ``dot`` exists, else matplotlib); not a paper figure."""
    t0 = time.perf_counter()
    path, how = render_diagram(cfg.fig_dir / "diagram.png")
    cap = (
        f"The servo loop as a Drake Diagram (MakeFreeCameraServoDiagram, misaligned scenario with the "
        f"pixel-noise RandomSource), drawn with {how}. Not a paper figure (compare Fig. 2)."
    )
    _tick(bar, "diagram")
    return Section(
        "diagram",
        "The Drake diagram",
        figures=[Figure(f"fig/{path.name}", "diagram", cap, "diagram")],
        timings={"diagram": time.perf_counter() - t0},
    )


def runs_section(results: dict[RunKey, SimulationResult], walls: dict[str, float]) -> Section:
    """Summary table of the free-camera runs (Sections 5-8), each beside the paper's claim.

    Args:
        results: from :func:`~.runs.run_matrix` over :func:`camera_runs`.
        walls: their wall times.
    Returns:
        The section (data: run records).
    """
    recs = [run_record(res, PAPER_CLAIMS.get((f, sc, law))) for (sc, f, law), res in results.items()]
    note = (
        "Free camera, 40 ms sampling, λ = 0.12 s⁻¹, Z* = 60 cm, D(0) = 105 cm. 'converged' means "
        "‖e(T)‖ ≤ 0.1 ‖e(0)‖ (pure exponential decay gives 0.027 at 30 s). Known difference: "
        + DIFFERENCES["points_diverge"]
    )
    return Section(
        "runs",
        "All feature sets × control laws (Sections 5-8)",
        note=note,
        html=_runs_table(recs),
        data=recs,
        timings={"runs": walls},
    )


def figures_section(
    results: dict[RunKey, SimulationResult], cfg: ReproduceConfig, bar: Progress | None = None
) -> Section:
    """Figs. 6-11, 13, 15-16, 24-25, 27-28 (and :data:`EXTRA_FIGURES`) from the free-camera runs.

    Args:
        results: from :func:`~.runs.run_matrix` over :func:`camera_runs`.
        cfg: report settings.
        bar: progress bar advanced once per figure.
    Returns:
        The section (data: the epipolar intersections of Figs. 6, 9).
    """
    t0 = time.perf_counter()
    figs, epipolar = [], {}
    for stem, spec in [(f"fig{s.number:02d}", s) for s in SIM_FIGURES] + list(EXTRA_FIGURES):
        res = results[(spec.scenario, spec.features, spec.law)]
        path = cfg.fig_dir / f"{stem}.png"
        label = f"Fig. {spec.number}" if spec.number else "extra"
        prefix = f"{label} analogue. " if spec.number else ""
        if spec.kind == "image":
            draw(spec, res, path, cfg.dpi)
            epi = epipolar[label] = epipolar_intersection(res)
            intr = res.scenario.intrinsics
            noise = (
                f" (the initial spots carry the {res.scenario.pixel_noise_std:g} px noise)"
                if res.scenario.pixel_noise_std > 0
                else ""
            )
            paper = (
                "the epipolar lines of lasers 1-3 and 2-4 are perfectly orthogonal and intersect in the "
                "central point of the image"
                if spec.scenario == "ideal"
                else "all the epipolar lines intersect in a unique image point (same laser directions)"
            )
            cap = (
                f"{prefix}{spec.paper_caption} Scenario: {spec.scenario}. Paper: {paper}. Ours: the four lines "
                f"meet at ({epi['point_px'][0]:.2f}, {epi['point_px'][1]:.2f}) px (principal point "
                f"({intr.u0:g}, {intr.v0:g})), every line within {epi['max_distance_px']:.1e} px of it{noise}; "
                f"angle between the lines of lasers 1 and 2: {epi['angle_1_2_deg']:.2f}°. "
                + differences_text(spec.differences)
            )
            figs.append(Figure(f"fig/{path.name}", label, cap, "figures"))
        elif len(res.t) > 1:
            draw(spec, res, path, cfg.dpi)
            rec = run_record(res, PAPER_CLAIMS.get((spec.features, spec.scenario, spec.law)))
            figs.append(Figure(f"fig/{path.name}", label, caption(spec, rec, prefix), "figures"))
        _tick(bar, f"figure {stem}")
    return Section(
        "figures",
        "Simulation figures (Figs. 6-28)",
        figures=figs,
        data={"epipolar": epipolar},
        timings={"figures": time.perf_counter() - t0},
    )


def fig26_section(cfg: ReproduceConfig, bar: Progress | None = None) -> Section:
    """Fig. 26: closed form of s (= s' under ideal conditions) with the constant law vs a continuous run.

    Uses :func:`ptp_drake.global_analysis.plot_fig26` (eqs. 136-141, 147, 150, limits of eqs. 154-158).

    Args:
        cfg: report settings (the run lasts ``cfg.run_duration``).
        bar: progress bar (one unit).
    Returns:
        The section (data: e(0), max errors, fixed point at T, its limit, the closed form at 300 s).
    """
    t0 = time.perf_counter()
    out = plot_fig26(cfg.fig_dir, cfg.run_duration)
    sc = load_scenario("ideal")
    e0, lim, end, err = out["e0"], out["X_limit"], out["X_end"], out["max_error"]
    far = decoupled_fixed_point(np.array([300.0]), np.array(e0), sc.gain, sc.cross.baseline, sc.depth)[0]
    paper_e0 = [8.5953, 0.5359, 1.1547]
    v3 = lambda x: f"({x[0]:.4f}, {x[1]:.4f}, {x[2]:.4f})"  # noqa: E731
    cap = (
        f"Fig. 26 analogue. Ideal system: analytic behaviour with s' and the constant law — a) e(t) of "
        f"eqs. 136-141, b) V_z, Ω_x, Ω_y of eq. 147, c) the camera trajectory, drawn as the start point in the camera frame "
        f"(eq. 150), d) its 3-D path; closed form (lines) over a continuous simulation (crosses). Scenario: "
        f"ideal, continuous loop (period 0) over [0, {cfg.run_duration:g}] s. Paper: e(0) = {v3(paper_e0)}, "
        f"'coincides with the simulation of Fig. 25'. Ours: e(0) = {v3(e0)}; simulation vs closed form: max "
        f"|Δe| = {err['e']:.1e}, max |Δv| = {err['v']:.1e}, max |ΔX| = {err['X']:.1e} m; X(T) = {v3(end)} m, "
        f"limit of eqs. 154-158 = {v3(lim)} m (closed form X(300 s) = {v3(far)} m). "
        + differences_text(("sprime_ideal", "eq150", "eq156", "eq130"))
    )
    _tick(bar, "Fig. 26 (analytic)")
    data = {
        "e0": floats(e0),
        "paper_e0": paper_e0,
        "T": cfg.run_duration,
        "max_error": err,
        "fixed_point_T": floats(end),
        "fixed_point_limit_eqs154_158": floats(lim),
        "analytic_fixed_point_300s": floats(far),
    }
    fig = Figure(f"fig/{Path(out['png']).name}", "Fig. 26", cap, "fig26")
    return Section(
        "fig26", "Analytic behaviour (Fig. 26)", figures=[fig], data=data, timings={"fig26": time.perf_counter() - t0}
    )


def table2_section(cfg: ReproduceConfig, bar: Progress | None = None) -> Section:
    """Table 2 decided numerically (:func:`ptp_drake.table2.table2`), ours beside the paper's cell.

    Args:
        cfg: report settings.
        bar: progress bar (one unit).
    Returns:
        The section (data: the table2 cells).
    """
    t0 = time.perf_counter()
    n = cfg.quick_table2_points if cfg.quick else cfg.table2_points
    rows = table2(n=n, seed=cfg.seed)
    head = "<tr><th rowspan=2>features</th>" + "".join(f"<th colspan=2>{esc(c)}</th>" for _, c in COLUMNS)
    head += "</tr><tr>" + "<th>ours</th><th>paper</th>" * len(COLUMNS) + "</tr>"
    body = []
    for r in rows:
        cells = []
        for k, _ in COLUMNS:
            ours, paper = r["ours"][k], r["paper"].get(k, "—")
            mark = ' class="differs"' if (paper not in ("—", "?") and ours not in (paper, NOT_DECIDED)) else ""
            cells.append(f"<td{mark}>{esc(ours)}</td><td>{esc(paper)}</td>")
        body.append(f"<tr><td>{esc(r['label'])}</td>{''.join(cells)}</tr>")
    note = (
        f"σ = eig M(e*) (eq. 61), direct route (eq. 18 interaction matrices of the actual sensor), "
        f"{n} samples per rotation sweep; ranges: |t_x,y| ≤ 1.5 L (t_z = ±5 cm), angles in "
        f"[{-ROTATION_RANGE_DEG:g}°, {ROTATION_RANGE_DEG:g}°], K_u, K_v ∈ [0.5, 2], |U0|, |V0| ≤ 0.1. "
        f"'ideal global' is the paper's 'Global' column: global asymptotic stability of the ideal system, "
        f"which this local test cannot decide ({NOT_DECIDED}; the global analysis of s is in Figs. 26, 42-43). "
        f"'combined errors' is ours (no paper column). Differences: "
        + " ".join(DIFFERENCES[k] for k in ("decoupled_roty", "area_intrinsics", "corrected_signs"))
        + " Full comparison: docs/stability_vs_paper.md."
    )
    _tick(bar, "Table 2")
    return Section(
        "table2",
        "Table 2: local stability at the goal",
        note=note,
        data=rows,
        html=f'<table class="table2"><thead>{head}</thead><tbody>{"".join(body)}</tbody></table>',
        timings={"table2": time.perf_counter() - t0},
    )


def _translation_figure(cfg: ReproduceConfig, num: int, feat: str, region: str, grid: dict) -> tuple[Figure, dict]:
    """Fig. 12 or 17: the translation map of ``feat`` against the paper's region; (figure, data)."""
    L, Zs, n, rays = 0.15, 0.60, grid["n"], grid["rays"]
    n_rays = len(rays)
    m = mp.translation_map(feat, n, 3.0 * L, "constant", Zs, L)
    radius = mp.stable_radius(feat, rays, r_max=3.0 * L, law="constant", depth=Zs, baseline=L)
    path = cfg.fig_dir / f"fig{num}.png"
    mp.plot_translation_map(m, path, radius, rays)
    agree = m.agreement()
    r_over_L = [float(np.nanmin(radius) / L), float(np.nanmax(radius) / L)]
    data = {
        "features": feat,
        "grid_n": n,
        "stable_fraction": float(np.mean(m.status == mp.STABLE)),
        "agreement_with_paper_region": agree,
        "first_unstable_radius_over_L": r_over_L,
    }
    diff = "none beyond grid resolution." if agree is not None and agree > 0.98 else "see docs/stability_vs_paper.md."
    fig = Figure(
        f"fig/{path.name}",
        f"Fig. {num}",
        (
            f"Fig. {num} analogue. Local asymptotic stability at the goal over the laser-cross centre offset "
            f"(t_x, t_y), t_z = 0, features {feat} ({feature_label(feat)}), constant law, Z* = 60 cm, L = 15 cm, "
            f"{n}×{n} grid. Paper: stable for {region}. Ours: σ = eig M(e*) on the grid agrees with the paper's "
            f"region on {100 * (agree or 0.0):.1f}% of the cells; first unstable offset along {n_rays} rays at "
            f"{r_over_L[0]:.3f}-{r_over_L[1]:.3f} L. Differences: {diff}"
        ),
        "maps",
    )
    return fig, data


def _rotation_figure(cfg: ReproduceConfig, nums: str, axis: str, name: str, grid: dict) -> tuple[Figure, dict]:
    """Figs. 18-19 or 20-21: sigma of the decoupled features against the cross rotation and Z*; (figure, data)."""
    L, angles, depths = 0.15, grid["angles"], grid["depths"]
    sw = mp.rotation_sweep("decoupled", axis, angles, depths, "constant", L)
    path = cfg.fig_dir / f"fig{nums.replace('-', '_')}.png"
    mp.plot_rotation_sweep(sw, path)
    iv = {f"{z:.2f}": [float(v) for v in sw.stable_interval(z)] for z in (0.60, 1.10)}
    data = {"axis": axis, "stable_interval_deg": iv}
    paper = (
        "'restricted' (Table 2): σ2, σ3 vs ψ at Z* and at Zg = 1.1 m"
        if axis == "x"
        else "'better tolerated', Table 2 ✓: σ2, σ3 vs θ at Z* and at Zg = 1.1 m"
    )
    diff = (
        DIFFERENCES["decoupled_roty"]
        if axis == "y"
        else "none in the verdict ('restricted'); y1* = 0 (singular features) at sin ψ = L/Z* (14.48°)."
    )
    fig = Figure(
        f"fig/{path.name}",
        f"Figs. {nums}",
        (
            f"Figs. {nums} analogue. σ1..3 of the decoupled features s (eq. 115), constant law, laser cross "
            f"rotated about camera {axis.upper()} by {name} ∈ [-89°, 89°], over Z* ∈ [0.3, 1.5] m (top) and at "
            f"Z* = 0.6, 1.1 m (bottom). Paper: {paper}. Ours: widest stable interval around 0 at Z* = 0.60 m: "
            f"[{iv['0.60'][0]:.1f}°, {iv['0.60'][1]:.1f}°], at 1.10 m: [{iv['1.10'][0]:.1f}°, {iv['1.10'][1]:.1f}°]. "
            f"Differences: {diff}"
        ),
        "maps",
    )
    return fig, data


def maps_section(cfg: ReproduceConfig, bar: Progress | None = None) -> Section:
    """Stability maps (Figs. 12, 17-21, :mod:`ptp_drake.maps`) and the Lyapunov function (Figs. 42-43).

    Args:
        cfg: report settings (``quick``: coarse grids).
        bar: progress bar (one unit).
    Returns:
        The section (data: agreement with the paper's regions, stable intervals).
    """
    t0 = time.perf_counter()
    n, n_ang, n_rays = (21, 37, 24) if cfg.quick else (81, 179, 72)
    depths = np.round(np.union1d(np.linspace(0.30, 1.50, 5 if cfg.quick else 17), [0.60, 1.10]), 6)
    angles = np.linspace(-89.0, 89.0, n_ang)
    rays = np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False)
    grid = {"n": n, "angles": angles, "depths": depths, "rays": rays}
    figs, data = [], {}
    for num, feat, region in (
        (12, "points", "t_x² + t_y² < 2L² (eq. 63)"),
        (17, "decoupled", "|t_x|, |t_y| < L (eq. 160)"),
    ):
        fig, data[f"fig{num}"] = _translation_figure(cfg, num, feat, region, grid)
        figs.append(fig)
    for nums, axis, name in (("18-19", "x", "ψ"), ("20-21", "y", "θ")):
        fig, data[f"fig{nums}"] = _rotation_figure(cfg, nums, axis, name, grid)
        figs.append(fig)
    png = Path(plot_fig42_43(cfg.fig_dir)["png"])
    figs.append(
        Figure(
            f"fig/{png.name}",
            "Figs. 42-43",
            (
                "Figs. 42-43 analogue. The Lyapunov function V = 4 + X²(4 - Y²) (eq. 233) of the decoupled features with "
                "the constant law over X = √(a²+b²), Y = D/(CL), and its zero level (green: sufficient condition S > 0). "
                "Scenario: ideal sensor, Z* = 60 cm, L = 15 cm. Paper: same surface and curve (Appendix D.1). "
                "Differences: eq. 130/131 misprints, see " + DIFFERENCES["eq130"]
            ),
            "maps",
        )
    )
    _tick(bar, "stability maps")
    return Section(
        "maps",
        "Stability maps and Lyapunov function (Figs. 12, 17-21, 42-43)",
        figures=figs,
        data=data,
        timings={"maps": time.perf_counter() - t0},
    )


def arm_section(cfg: ReproduceConfig, bar: Progress | None = None) -> Section:
    """Section 9 on the simulated 6-DOF arm (kinematic mode): Figs. 29-36 and the two claim runs.

    The claim runs test the paper's statements that, under the large misalignment, s' with the
    non-constant law drove the robot into a joint limit and s = (y1, x2, y3, x4) diverged.

    Args:
        cfg: report settings.
        bar: progress bar (one unit per run and per figure).
    Returns:
        The section (data: run records with the paper's claim and the verdict).
    """
    t0 = time.perf_counter()
    results, walls = run_matrix(ARM_RUNS, cfg, plant="arm", bar=bar)
    recs = {k: run_record(res, ARM_CLAIMS.get((k[1], k[0], k[2]))) for k, res in results.items()}
    figs = []
    items = [(f"fig{s.number:02d}", s) for s in ARM_FIGURES] + list(ARM_CLAIM_RUNS)
    for stem, spec in items:
        key = (spec.scenario, spec.features, spec.law)
        res, rec = results[key], recs[key]
        if len(res.t) > 1:
            path = draw(spec, res, cfg.fig_dir / f"{stem}.png", cfg.dpi)
            label = f"Fig. {spec.number}" if spec.number else "extra"
            prefix = (
                f"{label} analogue (simulated arm, kinematic mode, not the real robot). "
                if spec.number
                else "Simulated arm, kinematic mode. "
            )
            figs.append(Figure(f"fig/{path.name}", label, caption(spec, rec, prefix), "arm"))
        _tick(bar, f"arm figure {stem}")
    note = (
        "6-DOF arm, kinematic mode (joint velocities integrated, joint position and velocity limits on), "
        f"{cfg.run_duration:g} s per run; failures of any kind (diverged, joint limit, laser off the panel) "
        "count as the paper's failure. Paper (Section 9): under the large misalignment s' with the "
        "non-constant law reached a joint limit and s = (y1, x2, y3, x4) diverged. Ours: "
        + "; ".join(
            f"{r['features']}/{r['law']}: {ours_text(r)} ({verdict_text(r)})"
            for k, r in recs.items()
            if k[0] == "large-misalignment" and ARM_CLAIMS[(k[1], k[0], k[2])][0] != "converged"
        )
        + ". Measured outcomes of every cell: docs/arm.md."
    )
    return Section(
        "arm",
        "Section 9 experiments on the arm (Figs. 29-36)",
        note=note,
        html=_runs_table(list(recs.values())),
        figures=figs,
        data=list(recs.values()),
        timings={"arm": time.perf_counter() - t0, "arm_runs": walls},
    )
