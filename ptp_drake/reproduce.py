"""``ptp-drake reproduce``: the paper's simulation study regenerated into one HTML report.

Sections (each a plain function returning a :class:`Section`):

* ``runs``: every feature set x law under the ``ideal`` (Section 5.1.1) and ``misaligned``
  (Section 5.1.2) scenarios, with the paper's claim beside each run (Sections 5-8 text);
* ``figures``: Figs. 6-11, 13, 15-16, 24-28 (free camera, 40 ms, lambda = 0.12);
* ``fig26``: the closed form of the constant law with s' = s under ideal conditions
  (eqs. 136-141, 147, 149) beside a continuous simulation;
* ``table2``: Table 2 decided numerically (:func:`ptp_drake.cli_stability.table2`);
* ``maps``: stability maps and Lyapunov surfaces, from ``ptp_drake.maps.reproduce_section``
  when that module exists;
* ``arm``: Section 9 experiments (Figs. 29-36) with ``simulate(..., plant="arm")`` and the
  ``coarse`` / ``large-misalignment`` scenarios when they exist.

A section whose module is missing is reported as "not available". ``results.json`` holds
only numbers that a rerun with the same seed reproduces bit for bit; wall times go to
``timings.json``.
"""
from __future__ import annotations

import dataclasses as dc
import html
import importlib
import importlib.util
import json
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import ConfigError
from .features import FEATURE_SETS
from .progress import Progress
from .scenarios import Scenario, load_scenario

LAWS_ORDER = ("constant", "current")
SCENARIOS_ORDER = ("ideal", "misaligned")

#: Feature sets as the paper writes them.
FEATURE_LABELS = {
    "plane": "s = (γ, β, α) (eq. 53)",
    "points": "s = (y1, x2, y3, x4) (eq. 55)",
    "points-combination": "f (eq. 74)",
    "area-angles": "s = (a_n, α13n, α24n) (eq. 101)",
    "decoupled": "s (eq. 115)",
    "corrected": "s' (eqs. 170-172)",
}

#: Where this project and the paper differ (README "Where this project and the paper differ",
#: docs/stability_vs_paper.md), keyed for the captions.
DIFFERENCES = {
    "eq41": "Eq. 41 prints α = A/C; the consistent convention (eqs. 42, 102, 117, 119) is α = -A/C, "
            "β = -B/C, γ = -D/C, which we use.",
    "plane_direction": "At the goal the laser direction (u_xz, u_yz) of eq. 52 is not observable; we identify "
                       "it on the first image by a global scan and keep a weak prior (weight 1e-3), otherwise "
                       "the loop gain under misalignment drops to σ = (0.18, 0.47, 0.54).",
    "image_bounds": "With the Section 9 camera and the Section 5.1.2 misalignment the desired spot 1 is at "
                    "pixel (490, 981), outside the 782×582 image: the paper's simulation cannot have enforced "
                    "the image bounds, so the misaligned scenario does not (image_bounds: false).",
    "rotation": "The misalignment rotation '12° about Z, 9° about Y, -15° about X' is read as "
                "R_CL = Rz(12°) Ry(9°) Rx(-15°) (Drake RollPitchYaw).",
    "points_diverge": "Section 6.4.2 reports that s = (y1, x2, y3, x4) rapidly diverges under the Section 5.1.2 "
                      "errors; our run converges. The linearized loop has σ = 0.351, 0.979, 2.600 (all > 0): "
                      "t = (4, 10) cm is inside t_x² + t_y² < 2L² (eq. 63).",
    "angles": "The angles α_j (eq. 93) take k = j-1, i = j+1 (the other choice flips the sign of √2 in eq. "
              "100); eqs. 94, 100 are read as L_α13 = (0,0,0,2L/Z,0,0), L_α24 = (0,0,0,0,2L/Z,0); eqs. 98-99 "
              "as α13n = α13/√a.",
    "area_intrinsics": "Eqs. 113-114 (intrinsic errors, area-angles) are wrong as printed; ours: "
                       "1/√(KuKv), 2√(KuKv)/(Ku²+Kv²) (twice); all positive, so Table 2's ✓ stands.",
    "eq130": "Eq. 130 prints M22 = e2/4 + 1 (it is e2²/4 + 1) and eq. 131 det M = √(e2²+e3²+4)/4 "
             "(it is (e2²+e3²+4)/4).",
    "eq150": "Eq. 150 (closed-form X(t)) has two misprints: the last term of X(t), Y(t) is -b³Z*(a-2) "
             "(printed +) and Z(t) lacks the '+' before 2Z*(a - 2e^{λt}); corrected in "
             "ptp_drake.analytic.decoupled_fixed_point and checked against an RK4 integration of eq. 149 "
             "with the eq. 147 twist.",
    "eq156": "Eq. 156 prints lim Z(t) = (e1(0) L - 2Z* + h(0) Z*)/h(0) (0.638 m here); with D(0) = "
             "-(e1(0) L + 2Z*)/h(0) (eq. 124) it contradicts eq. 158, D(0) + Z* (-0.45 m), which the simulation "
             "confirms; the consistent form is -(e1(0) L + 2Z* - h(0) Z*)/h(0). Eqs. 154-155, 157 (X, Y) hold.",
    "corrected_signs": "Eq. 179 has a t_x where t_y belongs; eqs. 182, 185, 188 have the opposite sign of the "
                       "off-diagonal terms (σ is even in the angle, so the verdicts agree); eqs. 190-191 give "
                       "diag(Kv, Kv, Ku) where we find diag(1/Kv, 1/Kv, 1/Ku).",
    "decoupled_roty": "Table 2 gives ✓ for s under Rot(Y, θ); we find it unstable for 14.48° < |θ| < ~21° "
                      "(x2* = 0 at sin θ = L/Z*).",
    "eq82": "Eqs. 82-83 use L* L*^+ = I_4 (false for k = 4 > rank 3); f of eq. 74 only shares L* with "
            "Q = D W L*^+, hence only the local behaviour of s = (y1, x2, y3, x4).",
    "sprime_ideal": "Under ideal conditions T = I and x_q = 0, so s' = s (eq. 115) and e(0) is the same for "
                    "both sets.",
}

#: The paper's statement about each (features, scenario, law): (expected outcome or None, text, where).
PAPER_CLAIMS = {
    ("plane", "ideal", "current"): ("converged", "pure exponential decrease, straight-line trajectory", "Fig. 7"),
    ("plane", "ideal", "constant"): ("converged", "strictly monotonic e and v, small lateral motion", "Fig. 8"),
    ("plane", "misaligned", "current"): ("converged", "robust against large misalignment", "Fig. 10"),
    ("plane", "misaligned", "constant"): ("converged", "robust against large misalignment", "Fig. 11"),
    ("points", "ideal", "constant"): ("converged", "not pure exponential; non-monotonic rotations", "Fig. 13"),
    ("points", "ideal", "current"): (None, "not simulated in the paper", "Section 6.4"),
    ("points", "misaligned", "constant"): ("diverged", "'rapidly diverged'", "Section 6.4.2"),
    ("points", "misaligned", "current"): (None, "not simulated in the paper", "Section 6.4.2"),
    ("points-combination", "ideal", "constant"): (None, "not simulated; same dynamics as points (eq. 86)",
                                                  "Section 6.5"),
    ("points-combination", "ideal", "current"): (None, "not simulated", "Section 6.5"),
    ("points-combination", "misaligned", "constant"): (None, "not simulated; same dynamics as points (eq. 86)",
                                                       "Section 6.5"),
    ("points-combination", "misaligned", "current"): (None, "not simulated", "Section 6.5"),
    ("area-angles", "ideal", "constant"): ("converged", "strictly monotonic e and v", "Fig. 15"),
    ("area-angles", "ideal", "current"): (None, "not simulated in the paper", "Section 7.4"),
    ("area-angles", "misaligned", "constant"): ("converged", "almost unaffected by the misalignment", "Fig. 16"),
    ("area-angles", "misaligned", "current"): (None, "not simulated in the paper", "Section 7.4"),
    ("decoupled", "ideal", "constant"): ("converged", "globally asymptotically stable; closed form eqs. 136-141",
                                         "Section 8.1.2, Fig. 26"),
    ("decoupled", "ideal", "current"): ("converged", "pure exponential decrease (eq. 129)", "Section 8.1.1"),
    ("decoupled", "misaligned", "constant"): (None, "not simulated; 'quite sensitive to misalignment' "
                                              "(stable only for |t_x,y| < L, restricted Rot X)", "Section 8.3"),
    ("decoupled", "misaligned", "current"): (None, "not simulated; sensitive to misalignment", "Section 8.3"),
    ("corrected", "ideal", "current"): ("converged", "exponential decrease, straight-line trajectory", "Fig. 24"),
    ("corrected", "ideal", "constant"): ("converged", "strictly monotonic e and v", "Fig. 25"),
    ("corrected", "misaligned", "current"): ("converged", "almost unaffected by the calibration errors", "Fig. 27"),
    ("corrected", "misaligned", "constant"): ("converged", "robust against the misalignment", "Fig. 28"),
}


@dc.dataclass(frozen=True)
class FigureSpec:
    """One paper figure regenerated from a run.

    ``kind`` is ``servo`` (panels a-d), ``image`` (Figs. 6/9), ``experiment`` (a: e, b: ||e||, c: v,
    Figs. 30-36) or ``traces`` (Figs. 29/34).
    """

    number: int
    kind: str
    scenario: str
    features: str
    law: str
    paper_caption: str
    differences: tuple = ()


#: Figs. 6-28 (simulations; Figs. 12, 17-21 are maps, 14, 22, 23 are drawings, 26 is :func:`fig26_section`).
SIM_FIGURES = (
    FigureSpec(6, "image", "ideal", "plane", "current", "Simulation of the ideal system: initial (red) and "
               "desired (circles) spots, epipolar lines (blue)."),
    FigureSpec(7, "servo", "ideal", "plane", "current", "Ideal system, s = (γ, β, α), non-constant law.",
               ("eq41", "plane_direction")),
    FigureSpec(8, "servo", "ideal", "plane", "constant", "Ideal system, s = (γ, β, α), constant law.",
               ("eq41", "plane_direction")),
    FigureSpec(9, "image", "misaligned", "plane", "current", "Large laser-cross misalignment: initial and "
               "desired spots, epipolar lines.", ("image_bounds", "rotation")),
    FigureSpec(10, "servo", "misaligned", "plane", "current", "Large misalignment and image noise, "
               "s = (γ, β, α), non-constant law.", ("plane_direction", "image_bounds", "rotation")),
    FigureSpec(11, "servo", "misaligned", "plane", "constant", "Large misalignment and image noise, "
               "s = (γ, β, α), constant law.", ("plane_direction", "image_bounds", "rotation")),
    FigureSpec(13, "servo", "ideal", "points", "constant", "Ideal system, s = (y1, x2, y3, x4), constant law."),
    FigureSpec(15, "servo", "ideal", "area-angles", "constant", "Ideal system, s = (a_n, α13n, α24n), "
               "constant law.", ("angles",)),
    FigureSpec(16, "servo", "misaligned", "area-angles", "constant", "Large misalignment and image noise, "
               "s = (a_n, α13n, α24n), constant law.", ("angles", "image_bounds", "rotation")),
    FigureSpec(24, "servo", "ideal", "corrected", "current", "Ideal system, s', non-constant law.",
               ("sprime_ideal", "eq130")),
    FigureSpec(25, "servo", "ideal", "corrected", "constant", "Ideal system, s', constant law.",
               ("sprime_ideal", "eq130")),
    FigureSpec(27, "servo", "misaligned", "corrected", "current", "Large misalignment and image noise, s', "
               "non-constant law.", ("corrected_signs", "image_bounds", "rotation")),
    FigureSpec(28, "servo", "misaligned", "corrected", "constant", "Large misalignment and image noise, s', "
               "constant law.", ("corrected_signs", "image_bounds", "rotation")),
)

#: Runs without a paper figure that show where we differ (Section 6.4.2: no figure, the paper says diverged).
EXTRA_FIGURES = (
    ("points-misaligned", FigureSpec(0, "servo", "misaligned", "points", "constant",
                                     "No paper figure: Section 6.4.2 says this run 'rapidly diverged'.",
                                     ("points_diverge", "image_bounds", "rotation"))),
)

#: Section 9 experiments (Figs. 29-36) on the arm: (number, kind, scenario, features, law, paper caption).
ARM_FIGURES = (
    FigureSpec(29, "traces", "coarse", "points", "constant", "Coarse alignment: a) initial image, b) final "
               "image with the trace of each laser point."),
    FigureSpec(30, "experiment", "coarse", "points", "constant", "Coarse alignment, s = (y1, x2, y3, x4), "
               "constant law."),
    FigureSpec(31, "experiment", "coarse", "area-angles", "constant", "Coarse alignment, s = (a_n, α13n, α24n), "
               "constant law.", ("angles",)),
    FigureSpec(32, "experiment", "coarse", "corrected", "constant", "Coarse alignment, s', constant law."),
    FigureSpec(33, "experiment", "coarse", "corrected", "current", "Coarse alignment, s', non-constant law."),
    FigureSpec(34, "traces", "large-misalignment", "area-angles", "constant", "Large misalignment: a) initial "
               "image, b) final image with the trace of each laser point."),
    FigureSpec(35, "experiment", "large-misalignment", "area-angles", "constant", "Large misalignment, "
               "s = (a_n, α13n, α24n), constant law.", ("angles",)),
    FigureSpec(36, "experiment", "large-misalignment", "corrected", "constant", "Large misalignment, s', "
               "constant law."),
)


@dc.dataclass
class ReproduceConfig:
    """Settings of one report.

    Args:
        out: output directory.
        quick: short runs (duration ``quick_duration``), coarse Table 2, low-resolution figures.
        seed: seed of the pixel noise (Scenario.seed).
        quiet: no progress bar.
    """

    out: Path
    quick: bool = False
    seed: int = 0
    quiet: bool = False
    duration: float = 30.0
    quick_duration: float = 4.0
    table2_points: int = 61
    quick_table2_points: int = 7

    @property
    def run_duration(self) -> float:
        return self.quick_duration if self.quick else self.duration

    @property
    def dpi(self) -> int:
        return 50 if self.quick else 80

    @property
    def fig_dir(self) -> Path:
        return self.out / "fig"


@dc.dataclass
class Figure:
    """A figure of the report: file relative to the report, the paper figure it stands for, its caption."""

    file: str
    paper_figure: str
    caption: str
    section: str

    def to_json(self) -> dict:
        return {"file": self.file, "paper_figure": self.paper_figure, "caption": self.caption,
                "section": self.section}


@dc.dataclass
class Section:
    """One part of the report. ``available`` False means its module is not there (yet)."""

    key: str
    title: str
    available: bool = True
    note: str = ""
    html: str = ""
    figures: list = dc.field(default_factory=list)
    data: object = None
    timings: dict = dc.field(default_factory=dict)


# ----------------------------------------------------------------------------
# Helpers
# ----------------------------------------------------------------------------

def _f(x: float | None, digits: int = 4) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x:.{digits}g}"


def _floats(a) -> list:
    return [float(v) for v in np.asarray(a, float).ravel()]


def scenario_for(name: str, cfg: ReproduceConfig) -> Scenario:
    """A built-in scenario with the report's duration and seed.

    Args:
        name: scenario name.
        cfg: report settings.
    Returns:
        The validated scenario.
    """
    sc = load_scenario(name)
    sc.duration = cfg.run_duration
    sc.seed = cfg.seed
    return sc.validate()


def run_record(result, paper: tuple | None = None) -> dict:
    """The deterministic numbers of one run (no wall time).

    Args:
        result: a SimulationResult.
        paper: (expected, claim, where) from PAPER_CLAIMS or None.
    Returns:
        JSON-ready dict.
    """
    e0 = result.e[0] if len(result.e) else None
    eT = result.e[-1] if len(result.e) else None
    n0 = float(np.linalg.norm(e0)) if e0 is not None else None
    nT = float(np.linalg.norm(eT)) if eT is not None else None
    rec = {"id": f"{result.scenario.name}-{result.features}-{result.law}",
           "features": result.features, "law": result.law, "scenario": result.scenario.name,
           "plant": result.plant, "reason": result.reason, "message": result.message,
           "converged": result.converged, "T": result.sim_time_s, "samples": int(len(result.t)),
           "e0_norm": n0, "eT_norm": nT,
           "ratio": (nT / n0) if (n0 and nT is not None) else None,
           "s_star": _floats(result.s_star), "e0": _floats(e0) if e0 is not None else [],
           "eT": _floats(eT) if eT is not None else [],
           "seed": result.scenario.seed, "period": result.scenario.period}
    if paper is not None:
        expected, claim, where = paper
        rec["paper"] = {"expected": expected, "claim": claim, "where": where}
        rec["agrees"] = None if expected is None else (expected == result.reason)
    return rec


def _ours_text(rec: dict) -> str:
    return (f"{rec['reason']}, ‖e‖ {_f(rec['e0_norm'])} → {_f(rec['eT_norm'])} "
            f"(ratio {_f(rec['ratio'], 3)}) at T = {rec['T']:.2f} s")


def _caption(spec: FigureSpec, rec: dict, prefix: str) -> str:
    claim = PAPER_CLAIMS.get((spec.features, spec.scenario, spec.law))
    parts = [f"{prefix}{spec.paper_caption}", f"Scenario: {spec.scenario}; features {spec.features} "
             f"({FEATURE_LABELS.get(spec.features, spec.features)}), {spec.law} law."]
    if claim is not None:
        parts.append(f"Paper ({claim[2]}): {claim[1]}.")
    parts.append(f"Ours: {_ours_text(rec)}.")
    if spec.differences:
        parts.append("Differences: " + " ".join(DIFFERENCES[k] for k in spec.differences))
    else:
        parts.append("Differences: none known for this figure.")
    return " ".join(parts)


def _draw(spec: FigureSpec, result, path: Path, dpi: int) -> Path:
    from . import plotting
    title = f"Fig. {spec.number} analogue: {spec.features} / {spec.law} / {spec.scenario}: {result.reason}" \
        if spec.number else f"{spec.features} / {spec.law} / {spec.scenario}: {result.reason}"
    if spec.kind == "image":
        return plotting.plot_image(result, path)
    if spec.kind == "servo":
        return plotting.plot_servo_figure(result, path, title, dpi)
    if spec.kind == "experiment":
        return plotting.plot_experiment_figure(result, path, title, dpi)
    if spec.kind == "traces":
        return plotting.plot_image_traces(result, path, title, dpi)
    raise ValueError(spec.kind)


def _html_table(header: list, rows: list, cls: str = "") -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


# ----------------------------------------------------------------------------
# Sections
# ----------------------------------------------------------------------------

def run_matrix(cfg: ReproduceConfig, bar: Progress | None = None) -> tuple[dict, dict]:
    """Every feature set x law x {ideal, misaligned} on the free camera.

    Args:
        cfg: report settings.
        bar: progress bar advanced once per run.
    Returns:
        (results keyed by (scenario, features, law), wall time per run id).
    """
    from .simulate import simulate
    results, walls = {}, {}
    for sc_name in SCENARIOS_ORDER:
        for feat in FEATURE_SETS:
            for law in LAWS_ORDER:
                if bar is not None:
                    bar.update(0, label=f"reproduce: {sc_name}/{feat}/{law}".ljust(48))
                res = simulate(scenario_for(sc_name, cfg), feat, law)
                results[(sc_name, feat, law)] = res
                walls[f"{sc_name}-{feat}-{law}"] = res.wall_time_s
                if bar is not None:
                    bar.update()
    return results, walls


def runs_section(results: dict) -> Section:
    """Summary table: each run beside the paper's claim.

    Args:
        results: from :func:`run_matrix`.
    Returns:
        The section (data: list of run records).
    """
    recs, rows = [], []
    for (sc_name, feat, law), res in results.items():
        rec = run_record(res, PAPER_CLAIMS.get((feat, sc_name, law)))
        recs.append(rec)
        p = rec.get("paper", {})
        agree = {True: "agrees", False: "<b>differs</b>", None: "—"}[rec.get("agrees")]
        rows.append([html.escape(sc_name), html.escape(FEATURE_LABELS[feat]), law,
                     html.escape(rec["reason"]), _f(rec["e0_norm"]), _f(rec["eT_norm"]), _f(rec["ratio"], 3),
                     html.escape(f"{p.get('claim', '')} ({p.get('where', '')})"), agree])
    table = _html_table(["scenario", "features", "law", "ours", "‖e(0)‖", "‖e(T)‖", "‖e(T)‖/‖e(0)‖",
                         "paper", "verdict"], rows, "runs")
    note = ("Free camera, 40 ms sampling, λ = 0.12 s⁻¹, Z* = 60 cm, D(0) = 105 cm. 'converged' means "
            "‖e(T)‖ ≤ 0.1 ‖e(0)‖ (pure exponential decay gives 0.027 at 30 s). Known difference: "
            + DIFFERENCES["points_diverge"])
    return Section("runs", "All feature sets × control laws (Sections 5-8)", html=f"<p>{html.escape(note)}</p>"
                   + table, data=recs)


def figures_section(results: dict, cfg: ReproduceConfig, bar: Progress | None = None) -> Section:
    """Figs. 6-11, 13, 15-16, 24-25, 27-28 from the run matrix (and the extra runs).

    Args:
        results: from :func:`run_matrix`.
        cfg: report settings.
        bar: progress bar advanced once per figure.
    Returns:
        The section.
    """
    figs, epipolar = [], {}
    items = [(f"fig{spec.number:02d}", spec) for spec in SIM_FIGURES] + list(EXTRA_FIGURES)
    for stem, spec in items:
        res = results[(spec.scenario, spec.features, spec.law)]
        rec = run_record(res)
        path = cfg.fig_dir / f"{stem}.png"
        label = f"Fig. {spec.number}" if spec.number else "extra"
        if spec.kind == "image":
            _draw(spec, res, path, cfg.dpi)
            epi = epipolar_intersection(res)
            epipolar[f"Fig. {spec.number}"] = epi
            intr = res.scenario.intrinsics
            noise = (f" (the initial spots carry the {res.scenario.pixel_noise_std:g} px noise)"
                     if res.scenario.pixel_noise_std > 0 else "")
            paper = ("the epipolar lines of lasers 1-3 and 2-4 are perfectly orthogonal and intersect in the "
                     "central point of the image" if spec.scenario == "ideal" else
                     "all the epipolar lines intersect in a unique image point (same laser directions)")
            cap = (f"{label} analogue. {spec.paper_caption} Scenario: {spec.scenario}. Paper: {paper}. Ours: the "
                   f"four lines meet at ({epi['point_px'][0]:.2f}, {epi['point_px'][1]:.2f}) px (principal point "
                   f"({intr.u0:g}, {intr.v0:g})), every line within {epi['max_distance_px']:.1e} px of it{noise}; angle "
                   f"between the lines of lasers 1 and 2: {epi['angle_1_2_deg']:.2f}°. Differences: "
                   + (" ".join(DIFFERENCES[k] for k in spec.differences) or "none known for this figure."))
            figs.append(Figure(f"fig/{path.name}", label, cap, "figures"))
        elif len(res.t) > 1:
            _draw(spec, res, path, cfg.dpi)
            figs.append(Figure(f"fig/{path.name}", label,
                               _caption(spec, rec, f"{label} analogue. " if spec.number else ""), "figures"))
        if bar is not None:
            bar.update(label=f"reproduce: figure {stem}".ljust(48))
    return Section("figures", "Simulation figures (Figs. 6-28)", figures=figs, data={"epipolar": epipolar})


def fixed_point_from_twist(t: np.ndarray, v_of_t: Callable[[float], np.ndarray], X0=(0.0, 0.0, 0.0),
                           h: float = 0.01) -> np.ndarray:
    """Integrate the fixed-point kinematics X' = -V - Ω × X (eq. 148) with RK4.

    Args:
        t: output times (increasing, from 0).
        v_of_t: twist (V, Ω) at time t.
        X0: the point at t = 0 (the initial camera origin: 0).
        h: RK4 step (s).
    Returns:
        X(t), shape (len(t), 3).
    """
    def f(tt, X):
        v = v_of_t(tt)
        return -v[:3] - np.cross(v[3:], X)
    out, X, tc = [], np.asarray(X0, float), 0.0
    for tk in t:
        while tc < tk - 1e-12:
            dt = min(h, tk - tc)
            k1 = f(tc, X)
            k2 = f(tc + dt / 2, X + dt / 2 * k1)
            k3 = f(tc + dt / 2, X + dt / 2 * k2)
            k4 = f(tc + dt, X + dt * k3)
            X, tc = X + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), tc + dt
        out.append(X.copy())
    return np.array(out)


def analytic_constant_law(t: np.ndarray, e0: np.ndarray, lam: float, L: float, Z_star: float) -> dict:
    """Fig. 26 curves: e(t) (eqs. 136-141), v(t) (eq. 147), fixed point X(t) (eq. 150, or eq. 149 integrated).

    X(t) comes from ``ptp_drake.analytic.decoupled_fixed_point`` (eq. 150 with its misprints corrected)
    when it exists; the RK4 integration of eq. 149 with the eq. 147 twist is always computed as a check.

    Args:
        t: times (s).
        e0: e(0) of s (eq. 115).
        lam: gain λ.
        L: baseline (m).
        Z_star: desired depth (m).
    Returns:
        dict(e=(n, 3), v=(n, 6), X=(n, 3), X_rk4=(n, 3), source=str).
    """
    from . import analytic

    def twist(e):  # eq. 147
        return np.array([0.0, 0.0, lam * L / 2 * e[0], lam / 2 * e[1], -lam / 2 * e[2], 0.0])
    t = np.asarray(t, float)
    e = analytic.decoupled_error_closed_form(t, e0, lam, L, Z_star)
    v = np.array([twist(row) for row in e])
    X_rk4 = fixed_point_from_twist(t, lambda tt: twist(analytic.decoupled_error_closed_form([tt], e0, lam, L,
                                                                                          Z_star)[0]))
    if hasattr(analytic, "decoupled_fixed_point"):
        X = analytic.decoupled_fixed_point(t, e0, lam, L, Z_star)
        src = "ptp_drake.analytic: eqs. 136-141, 147 and 150 (corrected)"
    else:
        X, src = X_rk4, "ptp_drake.analytic: eqs. 136-141, 147; X(t) by RK4 of eq. 149"
    return {"e": e, "v": v, "X": X, "X_rk4": X_rk4, "source": src}


def fixed_point_limits(e0: np.ndarray, L: float, Z_star: float) -> np.ndarray:
    """lim X(t), Y(t), Z(t) for t -> inf (eqs. 154-157).

    Args:
        e0: e(0).
        L: baseline.
        Z_star: desired depth.
    Returns:
        (X, Y, Z) limits.
    """
    e10, e20, e30 = e0
    b = math.hypot(e20, e30)
    h0 = math.sqrt(b * b + 4.0)
    G = (-2 * b * b * Z_star * (h0 * math.atan(2.0 / b) + b) + math.pi * b * b * Z_star * h0
         + 2 * b * e10 * L * (2 - h0)) / (2 * b ** 3 * h0)
    # Eq. 156 prints (e1(0) L - 2Z* + h(0) Z*)/h(0); with D(0) = -(e1(0) L + 2Z*)/h(0) (eq. 124) the
    # limit of eq. 158, D(0) + Z*, is -(e1(0) L + 2Z* - h(0) Z*)/h(0): the printed signs are off.
    return np.array([e30 * G, e20 * G, -(e10 * L + 2 * Z_star - h0 * Z_star) / h0])


def epipolar_intersection(result) -> dict:
    """Least-squares common point of the four epipolar lines (initial -> desired spot) of a run (Figs. 6, 9).

    Args:
        result: a SimulationResult.
    Returns:
        dict(point=(u, v) px, max_distance_px=largest distance of that point to a line, angle_13_24_deg=
        angle between the lines of lasers 1 and 2).
    """
    p0 = result.pixels[0].reshape(4, 2)
    ps = result.x_star_pixels.reshape(4, 2)
    d = p0 - ps
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    nrm = np.column_stack([-d[:, 1], d[:, 0]])
    pt = np.linalg.lstsq(nrm, np.sum(nrm * ps, axis=1), rcond=None)[0]
    dist = np.abs(nrm @ pt - np.sum(nrm * ps, axis=1))
    ang = math.degrees(math.acos(min(1.0, abs(float(d[0] @ d[1])))))
    return {"point_px": _floats(pt), "max_distance_px": float(dist.max()), "angle_1_2_deg": ang,
            "initial_px": _floats(p0), "desired_px": _floats(ps)}


def fig26_section(cfg: ReproduceConfig, bar: Progress | None = None) -> Section:
    """Fig. 26: analytic behaviour of s' (= s, ideal) with the constant law vs a continuous simulation.

    Args:
        cfg: report settings.
        bar: progress bar (one unit).
    Returns:
        The section (data: e(0), limits, max deviations).
    """
    from .plotting import plot_analytic_figure
    from .simulate import simulate
    sc = scenario_for("ideal", cfg)
    sc.period = 0.0  # the closed form is the continuous loop
    t0 = time.perf_counter()
    sim = simulate(sc, "decoupled", "constant", log_period=0.04)
    wall = time.perf_counter() - t0
    e0 = sim.e[0]
    cur = analytic_constant_law(sim.t, e0, sc.gain, sc.cross.baseline, sc.depth)
    dX_rk4 = float(np.max(np.linalg.norm(cur["X"] - cur["X_rk4"], axis=1)))
    rel_e = float(np.max(np.linalg.norm(sim.e - cur["e"], axis=1)) / np.linalg.norm(e0))
    dv = float(np.max(np.abs(sim.v - cur["v"])))
    fp = sim.fixed_point_C()
    dX = float(np.max(np.linalg.norm(fp - cur["X"], axis=1)))
    lim = fixed_point_limits(e0, sc.cross.baseline, sc.depth)
    far = analytic_constant_law(np.array([0.0, 300.0]), e0, sc.gain, sc.cross.baseline, sc.depth)["X"][-1]
    paper_e0 = [8.5953, 0.5359, 1.1547]
    path = plot_analytic_figure(sim.t, cur["e"], cur["v"], cur["X"], cfg.fig_dir / "fig26.png", sim,
                                "Fig. 26 analogue: analytic (solid) vs continuous simulation (dotted), s' = s, "
                                "constant law", cfg.dpi)
    cap = (f"Fig. 26 analogue. Ideal system: analytic behaviour with s' and the constant law — a) e(t) of "
           f"eqs. 136-141, b) V_z, Ω_x, Ω_y of eq. 147, c-d) the initial camera origin in the camera frame. "
           f"Scenario: ideal, continuous loop (period 0) over [0, {sc.duration:g}] s. Paper: e(0) = (8.5953, "
           f"0.5359, 1.1547), 'coincides with the simulation of Fig. 25'. Ours: e(0) = ({e0[0]:.4f}, "
           f"{e0[1]:.4f}, {e0[2]:.4f}); simulation vs closed form: max ‖Δe‖/‖e(0)‖ = {rel_e:.2e}, max |Δv| = "
           f"{dv:.2e}, max ‖ΔX‖ = {dX:.2e} m (closed form vs RK4 of eq. 149: {dX_rk4:.1e} m); X(T) = ({fp[-1][0]:.4f}, {fp[-1][1]:.4f}, {fp[-1][2]:.4f}) m, "
           f"limit of eqs. 154-158 = ({lim[0]:.4f}, {lim[1]:.4f}, {lim[2]:.4f}) m (analytic X(300 s) = "
           f"({far[0]:.4f}, {far[1]:.4f}, {far[2]:.4f}) m). Curves from {cur['source']}. Differences: "
           + DIFFERENCES["sprime_ideal"] + " " + DIFFERENCES["eq150"] + " " + DIFFERENCES["eq156"] + " "
           + DIFFERENCES["eq130"])
    if bar is not None:
        bar.update(label="reproduce: Fig. 26 (analytic)".ljust(48))
    data = {"e0": _floats(e0), "paper_e0": paper_e0, "T": float(sim.t[-1]),
            "analytic_eT": _floats(cur["e"][-1]), "simulated_eT": _floats(sim.e[-1]),
            "max_rel_error_e": rel_e, "max_abs_error_v": dv, "max_error_fixed_point_m": dX,
            "fixed_point_T": _floats(fp[-1]), "fixed_point_limit_eqs154_158": _floats(lim),
            "analytic_fixed_point_300s": _floats(far), "max_closed_form_vs_rk4_fixed_point_m": dX_rk4,
            "source": cur["source"]}
    return Section("fig26", "Analytic behaviour (Fig. 26)", figures=[Figure(f"fig/{path.name}", "Fig. 26", cap,
                                                                           "fig26")],
                   data=data, timings={"fig26_simulation": wall})


def table2_section(cfg: ReproduceConfig, bar: Progress | None = None) -> Section:
    """Table 2 decided numerically, ours beside the paper's cell.

    Args:
        cfg: report settings.
        bar: progress bar (one unit).
    Returns:
        The section (data: the cells of :func:`ptp_drake.cli_stability.table2`).
    """
    from .cli_stability import COLUMNS, table2
    n = cfg.quick_table2_points if cfg.quick else cfg.table2_points
    rows = table2(n=n, seed=cfg.seed)
    head = "<tr><th rowspan=2>features</th>" + "".join(f"<th colspan=2>{html.escape(c)}</th>" for _, c in COLUMNS)
    head += "</tr><tr>" + "<th>ours</th><th>paper</th>" * len(COLUMNS) + "</tr>"
    body = []
    for r in rows:
        cells = []
        for k, _ in COLUMNS:
            ours, paper = r["ours"][k], r["paper"].get(k, "—")
            mark = ' class="differs"' if (paper not in ("—", "?") and ours != paper) else ""
            cells.append(f"<td{mark}>{html.escape(ours)}</td><td>{html.escape(paper)}</td>")
        body.append(f"<tr><td>{html.escape(r['label'])}</td>{''.join(cells)}</tr>")
    tab = f'<table class="table2"><thead>{head}</thead><tbody>{"".join(body)}</tbody></table>'
    note = (f"σ = eig M(e*) (eq. 61), direct route (eq. 18 interaction matrices of the actual sensor), "
            f"{n} samples per rotation sweep; ranges: |t_x,y| ≤ 1.5 L (t_z = ±5 cm), angles in [-60°, 60°], "
            f"K_u, K_v ∈ [0.5, 2], |U0|, |V0| ≤ 0.1. 'combined errors' is ours (no paper column). Differences: "
            + DIFFERENCES["decoupled_roty"] + " " + DIFFERENCES["area_intrinsics"] + " "
            + DIFFERENCES["corrected_signs"] + " Full comparison: docs/stability_vs_paper.md.")
    if bar is not None:
        bar.update(label="reproduce: Table 2".ljust(48))
    return Section("table2", "Table 2: local stability at the goal", html=f"<p>{html.escape(note)}</p>{tab}",
                   data=rows)


def _optional_module(name: str):
    """The module ``ptp_drake.<name>`` or None when it does not exist."""
    if importlib.util.find_spec(f"{__package__}.{name}") is None:
        return None
    return importlib.import_module(f".{name}", __package__)


def maps_section(cfg: ReproduceConfig, bar: Progress | None = None) -> Section:
    """Stability maps (Figs. 12, 17-21), Lyapunov surfaces (Figs. 42-43), from ``ptp_drake.maps``.

    Hook: ``ptp_drake.maps.reproduce_section(fig_dir: Path, quick: bool, seed: int) -> dict`` returning
    ``{"figures": [{"file": Path, "paper_figure": "Fig. 12", "caption": str}, ...], "data": <JSON>}``;
    files must be written under ``fig_dir``.

    Args:
        cfg: report settings.
        bar: progress bar (one unit).
    Returns:
        The section ("not available" when the module or its hook is missing).
    """
    title = "Stability maps and Lyapunov function (Figs. 12, 17-21, 42-43)"
    mod = _optional_module("maps")
    if bar is not None:
        bar.update(0, label="reproduce: stability maps".ljust(48))
    if mod is None:
        sec = Section("maps", title, available=False, note="not available: module ptp_drake.maps is missing")
    else:
        t0 = time.perf_counter()
        hook = getattr(mod, "reproduce_section", None) or _maps_adapter
        out = hook(cfg.fig_dir, cfg.quick, cfg.seed)
        figs = []
        for f in out.get("figures", []):
            p = Path(f["file"]).resolve()
            try:
                rel = p.relative_to(cfg.out.resolve()).as_posix()
            except ValueError:  # written elsewhere: copy it beside the report
                shutil.copy(p, cfg.fig_dir / p.name)
                rel = f"fig/{p.name}"
            figs.append(Figure(rel, f["paper_figure"], f["caption"], "maps"))
        sec = Section("maps", title, figures=figs, data=out.get("data"),
                      timings={"maps": time.perf_counter() - t0})
    if bar is not None:
        bar.update()
    return sec


def _maps_adapter(fig_dir: Path, quick: bool, seed: int) -> dict:
    """Figs. 12, 17-21, 42-43 from the public functions of ``ptp_drake.maps`` and ``ptp_drake.global_analysis``
    (used when ``maps.reproduce_section`` does not exist).

    Args:
        fig_dir: where the PNGs go.
        quick: coarse grids.
        seed: unused (the maps are deterministic).
    Returns:
        {"figures": [...], "data": {...}} as :func:`maps_section` expects.
    """
    from . import maps as mp
    L, Zs = 0.15, 0.60
    n, n_ang, n_rays = (21, 37, 24) if quick else (81, 179, 72)
    depths = np.round(np.union1d(np.linspace(0.30, 1.50, 5 if quick else 17), [0.60, 1.10]), 6)
    angles = np.linspace(-89.0, 89.0, n_ang)
    rays = np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False)
    figs, data = [], {}
    for num, feat, region in ((12, "points", "t_x² + t_y² < 2L² (eq. 63)"),
                              (17, "decoupled", "|t_x|, |t_y| < L (eq. 160)")):
        m = mp.translation_map(feat, n, 3.0 * L, "constant", Zs, L)
        radius = mp.stable_radius(feat, rays, r_max=3.0 * L, law="constant", depth=Zs, baseline=L)
        path = fig_dir / f"fig{num}.png"
        mp.plot_translation_map(m, path, radius, rays)
        agree = m.agreement()
        data[f"fig{num}"] = {"features": feat, "grid_n": n, "stable_fraction": float(np.mean(m.status == mp.STABLE)),
                             "agreement_with_paper_region": agree,
                             "first_unstable_radius_over_L": [float(np.nanmin(radius) / L),
                                                              float(np.nanmax(radius) / L)]}
        figs.append({"file": path, "paper_figure": f"Fig. {num}", "caption": (
            f"Fig. {num} analogue. Local asymptotic stability at the goal over the laser-cross centre offset "
            f"(t_x, t_y), t_z = 0, features {feat} ({FEATURE_LABELS[feat]}), constant law, Z* = 60 cm, L = 15 cm, "
            f"{n}×{n} grid. Paper: stable for {region}. Ours: σ = eig M(e*) on the grid agrees with the paper's "
            f"region on {100 * agree:.1f}% of the cells; first unstable offset along {n_rays} rays at "
            f"{data[f'fig{num}']['first_unstable_radius_over_L'][0]:.3f}-"
            f"{data[f'fig{num}']['first_unstable_radius_over_L'][1]:.3f} L. Differences: "
            + ("none beyond grid resolution." if agree is not None and agree > 0.98 else
               "see docs/stability_vs_paper.md."))})
    for nums, axis, name in (("18-19", "x", "ψ"), ("20-21", "y", "θ")):
        sw = mp.rotation_sweep("decoupled", axis, angles, depths, "constant", L)
        path = fig_dir / f"fig{nums.replace('-', '_')}.png"
        mp.plot_rotation_sweep(sw, path)
        iv = {f"{z:.2f}": [float(v) for v in sw.stable_interval(z)] for z in (0.60, 1.10)}
        data[f"fig{nums}"] = {"axis": axis, "stable_interval_deg": iv}
        paper = ("'restricted' (Table 2): σ2, σ3 vs ψ at Z* and at Zg = 1.1 m" if axis == "x" else
                 "'better tolerated', Table 2 ✓: σ2, σ3 vs θ at Z* and at Zg = 1.1 m")
        diff = (DIFFERENCES["decoupled_roty"] if axis == "y" else
                "none in the verdict ('restricted'); y1* = 0 (singular features) at sin ψ = L/Z* (14.48°).")
        figs.append({"file": path, "paper_figure": f"Figs. {nums}", "caption": (
            f"Figs. {nums} analogue. σ1..3 of the decoupled features s (eq. 115), constant law, laser cross "
            f"rotated about camera {axis.upper()} by {name} ∈ [-89°, 89°], over Z* ∈ [0.3, 1.5] m (top) and at "
            f"Z* = 0.6, 1.1 m (bottom). Paper: {paper}. Ours: widest stable interval around 0 at Z* = 0.60 m: "
            f"[{iv['0.60'][0]:.1f}°, {iv['0.60'][1]:.1f}°], at 1.10 m: [{iv['1.10'][0]:.1f}°, {iv['1.10'][1]:.1f}°]. "
            f"Differences: {diff}")})
    ga = _optional_module("global_analysis")
    if ga is not None and hasattr(ga, "plot_fig42_43"):
        out = ga.plot_fig42_43(fig_dir)
        figs.append({"file": Path(out["png"]), "paper_figure": "Figs. 42-43", "caption": (
            "Figs. 42-43 analogue. The Lyapunov function V = 4 + X²(4 - Y²) (eq. 233) of the decoupled "
            "features with the constant law over X = √(a²+b²), Y = D/(CL), and its zero level (green: "
            "sufficient condition S > 0). Scenario: ideal sensor, Z* = 60 cm, L = 15 cm. Paper: same surface and "
            "curve (Appendix D.1). Differences: eq. 130/131 misprints, see " + DIFFERENCES["eq130"])})
    return {"figures": figs, "data": data}


def arm_available() -> tuple[bool, str]:
    """Whether the Section 9 arm and its scenarios exist: (available, reason if not)."""
    if _optional_module("arm_diagrams") is None and _optional_module("arm") is None:
        return False, "not available: modules ptp_drake.arm / ptp_drake.arm_diagrams are missing"
    for name in ("coarse", "large-misalignment"):
        try:
            load_scenario(name)
        except ConfigError as exc:
            return False, f"not available: scenario {name!r}: {exc}"
    return True, ""


def arm_section(cfg: ReproduceConfig, bar: Progress | None = None) -> Section:
    """Section 9 experiments on the 6-DOF arm (Figs. 29-36 analogues).

    Hook: ``ptp_drake.simulate.simulate(scenario, features, law, plant="arm")`` with the built-in
    scenarios ``coarse`` and ``large-misalignment``.

    Args:
        cfg: report settings.
        bar: progress bar (one unit per run).
    Returns:
        The section ("not available" when the arm is missing).
    """
    title = "Section 9 experiments on the arm (Figs. 29-36)"
    ok, why = arm_available()
    runs = sorted({(s.scenario, s.features, s.law) for s in ARM_FIGURES})
    if not ok:
        if bar is not None:
            bar.update(len(runs))
        return Section("arm", title, available=False, note=why)
    from .simulate import simulate
    results, walls = {}, {}
    for key in runs:
        sc_name, feat, law = key
        if bar is not None:
            bar.update(0, label=f"reproduce: arm {sc_name}/{feat}/{law}".ljust(48))
        res = simulate(scenario_for(sc_name, cfg), feat, law, plant="arm")
        results[key] = res
        walls[f"arm-{sc_name}-{feat}-{law}"] = res.wall_time_s
        if bar is not None:
            bar.update()
    figs, recs = [], []
    for key, res in results.items():
        recs.append(run_record(res))
    for spec in ARM_FIGURES:
        res = results[(spec.scenario, spec.features, spec.law)]
        rec = run_record(res)
        if len(res.t) < 2:
            continue
        path = _draw(spec, res, cfg.fig_dir / f"fig{spec.number:02d}.png", cfg.dpi)
        cap = (f"Fig. {spec.number} analogue (simulated arm, not the real robot). {spec.paper_caption} "
               f"Scenario: {spec.scenario}; features {spec.features}, {spec.law} law. Ours: {_ours_text(rec)}. "
               f"Paper: the real experiment converged (Section 9) except s' with the non-constant law under the "
               f"large misalignment (joint limit) and s = (y1, x2, y3, x4) under the large misalignment "
               f"(diverged).")
        figs.append(Figure(f"fig/{path.name}", f"Fig. {spec.number}", cap, "arm"))
    rows = [[html.escape(r["scenario"]), html.escape(FEATURE_LABELS[r["features"]]), r["law"],
             html.escape(r["reason"]), _f(r["e0_norm"]), _f(r["eT_norm"]), _f(r["ratio"], 3)] for r in recs]
    tab = _html_table(["scenario", "features", "law", "ours", "‖e(0)‖", "‖e(T)‖", "ratio"], rows, "runs")
    return Section("arm", title, html=tab, figures=figs, data=recs, timings=walls)


def diagram_section(cfg: ReproduceConfig) -> Section:
    """The servo diagram picture (Graphviz when ``dot`` exists, else matplotlib).

    Args:
        cfg: report settings.
    Returns:
        The section.
    """
    path, how = render_diagram(cfg.fig_dir / "diagram.png")
    cap = (f"The servo loop as a Drake Diagram (MakeFreeCameraServoDiagram, misaligned scenario with the "
           f"pixel-noise RandomSource), drawn with {how}. Not a paper figure (compare Fig. 2).")
    return Section("diagram", "The Drake diagram", figures=[Figure(f"fig/{path.name}", "diagram", cap, "diagram")])


# ----------------------------------------------------------------------------
# Diagram picture
# ----------------------------------------------------------------------------

def diagram_blocks(diagram) -> tuple[list, list]:
    """Blocks (ordered along the signal flow) and labelled connections of a Drake Diagram.

    Args:
        diagram: a built Diagram.
    Returns:
        (names, [(source name, destination name, "out_port→in_port"), ...]).
    """
    systems = list(diagram.GetSystems())
    edges = []
    for (dst, iport), (src, oport) in diagram.connection_map().items():
        o = src.get_output_port(int(oport)).get_name()
        i = dst.get_input_port(int(iport)).get_name()
        edges.append((src.get_name(), dst.get_name(), o if o == i else f"{o}→{i}"))
    merged: dict = {}
    for src, dst, lab in sorted(edges):  # parallel connections share one arrow ("x, s, e")
        merged.setdefault((src, dst), []).append(lab)
    edges = [(src, dst, ", ".join(labs)) for (src, dst), labs in merged.items()]
    inputs = {s.get_name(): {e[0] for e in edges if e[1] == s.get_name()} for s in systems}
    order, placed = [], set()
    pending = [s for s in systems]
    while pending:
        ready = [s for s in pending if inputs[s.get_name()] <= placed]
        if not ready:  # break the loop at a system without direct feedthrough (the plant)
            ready = [next((s for s in pending if not s.HasAnyDirectFeedthrough()), pending[0])]
        s = ready[0]
        order.append(s.get_name())
        placed.add(s.get_name())
        pending.remove(s)
    return order, edges


def render_diagram(path: Path, diagram=None) -> tuple[Path, str]:
    """Render the servo diagram to PNG with ``dot`` (GetGraphvizString) or the matplotlib fallback.

    Args:
        path: PNG file.
        diagram: a Diagram (default: the misaligned corrected/constant loop without loggers).
    Returns:
        (path, "Graphviz dot" or "matplotlib").
    """
    if diagram is None:
        from .diagrams import MakeFreeCameraServoDiagram
        diagram = MakeFreeCameraServoDiagram(load_scenario("misaligned").validate(), "corrected", "constant").diagram
    path.parent.mkdir(parents=True, exist_ok=True)
    dot_src = diagram.GetGraphvizString(max_depth=1)
    path.with_suffix(".dot").write_text(dot_src)
    dot = shutil.which("dot")
    if dot:
        try:
            subprocess.run([dot, "-Tpng", "-o", str(path)], input=dot_src, text=True, check=True,
                           capture_output=True, timeout=60)
            return path, "Graphviz dot"
        except (subprocess.SubprocessError, OSError):
            pass
    from .plotting import plot_block_diagram
    blocks, edges = diagram_blocks(diagram)
    plot_block_diagram(blocks, edges, path, title=f"{diagram.get_name()} (Drake Diagram)")
    return path, "matplotlib (Graphviz dot not installed)"


# ----------------------------------------------------------------------------
# Report
# ----------------------------------------------------------------------------

CSS = """body{font-family:sans-serif;max-width:1200px;margin:auto;padding:1em;line-height:1.4}
table{border-collapse:collapse;margin:1em 0;font-size:0.85em}td,th{border:1px solid #aaa;padding:3px 6px}
th{background:#eef}td.differs{background:#fdd}figure{margin:1.5em 0;border-top:1px solid #ccc;padding-top:.5em}
figure img{max-width:100%}figcaption{font-size:0.9em}.na{color:#a00}"""


def _section_html(sec: Section) -> str:
    out = [f'<section id="{sec.key}"><h2>{html.escape(sec.title)}</h2>']
    if not sec.available:
        out.append(f'<p class="na">{html.escape(sec.note)}</p>')
    elif sec.note:
        out.append(f"<p>{html.escape(sec.note)}</p>")
    out.append(sec.html)
    for f in sec.figures:
        fid = f.paper_figure.replace("Fig. ", "fig-").replace(" ", "-")
        out.append(f'<figure id="{html.escape(fid)}" data-paper-figure="{html.escape(f.paper_figure)}">'
                   f'<img src="{html.escape(f.file)}" alt="{html.escape(f.paper_figure)}">'
                   f"<figcaption>{html.escape(f.caption)}</figcaption></figure>")
    out.append("</section>")
    return "\n".join(out)


def build_html(sections: list[Section], cfg: ReproduceConfig) -> str:
    """The whole report page.

    Args:
        sections: the report's sections in order.
        cfg: report settings.
    Returns:
        HTML text.
    """
    mode = "quick (short runs, for tests)" if cfg.quick else "full"
    toc = "".join(f'<li><a href="#{s.key}">{html.escape(s.title)}</a>'
                  f'{" — <span class=na>not available</span>" if not s.available else ""}</li>' for s in sections)
    diffs = "".join(f"<li>{html.escape(v)}</li>" for v in DIFFERENCES.values())
    head = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>ptp_drake: reproduction report</title>"
            f"<style>{CSS}</style></head><body><h1>Plane-to-plane visual servoing with a laser cross: "
            f"reproduction of the simulation study</h1><p>Pagès, Collewet, Chaumette, Salvi. Generated by "
            f"<code>ptp-drake reproduce{' --quick' if cfg.quick else ''} --seed {cfg.seed}</code> ({mode}); "
            f"every run {cfg.run_duration:g} s. Numbers: <a href='results.json'>results.json</a>, "
            f"<a href='runs.csv'>runs.csv</a>.</p><ul>{toc}</ul>")
    body = "\n".join(_section_html(s) for s in sections)
    tail = (f'<section id="differences"><h2>Where this project and the paper differ</h2><ul>{diffs}</ul>'
            f"<p>See README.md and docs/stability_vs_paper.md.</p></section></body></html>")
    return head + body + tail


def _write_runs_csv(path: Path, recs: list) -> None:
    import csv
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["id", "plant", "scenario", "features", "law", "reason", "e0_norm", "eT_norm", "ratio", "T",
                    "paper_expected", "agrees"])
        for r in recs:
            p = r.get("paper") or {}
            w.writerow([r["id"], r["plant"], r["scenario"], r["features"], r["law"], r["reason"],
                        repr(r["e0_norm"]), repr(r["eT_norm"]), repr(r["ratio"]), repr(r["T"]),
                        p.get("expected") or "", "" if r.get("agrees") is None else r["agrees"]])


def check_out_dir(out: Path) -> Path:
    """Validate ``--out``: a directory (created if missing), not a file.

    Args:
        out: the path.
    Returns:
        The path.
    Raises:
        ConfigError: when it is a file or cannot be created.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {out} exists and is not a directory; give a directory for the report")
    try:
        (out / "fig").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out: cannot create the report directory {out}: {exc.strerror}") from None
    return out


def reproduce(cfg: ReproduceConfig) -> dict:
    """Regenerate the simulation study into ``cfg.out`` (index.html, fig/*.png, results.json, runs.csv,
    timings.json).

    Args:
        cfg: report settings.
    Returns:
        The content of results.json.
    Raises:
        ConfigError: on a bad output directory or seed.
    """
    if not isinstance(cfg.seed, int) or cfg.seed < 0:
        raise ConfigError(f"--seed: must be a non-negative integer, got {cfg.seed}")
    check_out_dir(cfg.out)
    t_start = time.perf_counter()
    n_arm = len({(s.scenario, s.features, s.law) for s in ARM_FIGURES})
    n_runs = len(SCENARIOS_ORDER) * len(FEATURE_SETS) * len(LAWS_ORDER)
    total = n_runs + len(SIM_FIGURES) + len(EXTRA_FIGURES) + 1 + 1 + 1 + n_arm
    timings = {}
    with Progress(total, "reproduce".ljust(48), enabled=not cfg.quiet) as bar:
        t0 = time.perf_counter()
        diagram = diagram_section(cfg)
        timings["diagram"] = time.perf_counter() - t0
        results, walls = run_matrix(cfg, bar)
        timings["runs"] = walls
        runs = runs_section(results)
        t0 = time.perf_counter()
        figures = figures_section(results, cfg, bar)
        timings["figures"] = time.perf_counter() - t0
        fig26 = fig26_section(cfg, bar)
        timings.update(fig26.timings)
        t0 = time.perf_counter()
        t2 = table2_section(cfg, bar)
        timings["table2"] = time.perf_counter() - t0
        maps = maps_section(cfg, bar)
        timings.update(maps.timings)
        arm = arm_section(cfg, bar)
        timings["arm_runs"] = arm.timings
    sections = [diagram, runs, figures, fig26, t2, maps, arm]
    all_runs = list(runs.data) + (list(arm.data) if arm.available and arm.data else [])
    results_json = {
        "paper": "Pages, Collewet, Chaumette, Salvi: plane-to-plane positioning by structured light",
        "quick": cfg.quick, "seed": cfg.seed, "duration_s": cfg.run_duration,
        "runs": all_runs,
        "epipolar": figures.data["epipolar"],
        "fig26": fig26.data,
        "table2": t2.data,
        "maps": maps.data if maps.available else None,
        "figures": [f.to_json() for s in sections for f in s.figures],
        "sections": {s.key: {"available": s.available, "note": s.note} for s in sections},
    }
    (cfg.out / "results.json").write_text(json.dumps(results_json, indent=1, allow_nan=False,
                                                     ensure_ascii=False) + "\n")
    _write_runs_csv(cfg.out / "runs.csv", all_runs)
    (cfg.out / "index.html").write_text(build_html(sections, cfg))
    timings["total"] = time.perf_counter() - t_start
    (cfg.out / "timings.json").write_text(json.dumps(timings, indent=1) + "\n")
    return results_json


def main(argv: list[str] | None = None) -> int:
    """``python -m ptp_drake.reproduce --out DIR [--quick]`` (same as ``ptp-drake reproduce``)."""
    from .cli import main as cli_main
    return cli_main(["reproduce", *(argv if argv is not None else sys.argv[1:])])


if __name__ == "__main__":
    sys.exit(main())
