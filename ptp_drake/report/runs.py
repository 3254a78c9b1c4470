"""Runs of the report: scenarios, simulation, the deterministic record of a run, captions and drawing."""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .. import plotting
from ..config import Scenario, load_scenario
from ..features import feature_label
from ..progress import Progress
from ..simulate import SimulationResult, simulate
from .config import ReproduceConfig
from .figures import DIFFERENCES, FigureSpec, agrees

RunKey = tuple[str, str, str]  # (scenario, features, law)


def fmt(x: float | None, digits: int = 4) -> str:
    """A number for the tables ('—' for None/NaN)."""
    return "—" if x is None or not math.isfinite(x) else f"{x:.{digits}g}"


def floats(a) -> list[float]:
    """A flat list of Python floats (JSON)."""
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


def run_matrix(
    keys: Iterable[RunKey], cfg: ReproduceConfig, plant: str = "camera", bar: Progress | None = None
) -> tuple[dict[RunKey, SimulationResult], dict[str, float]]:
    """Simulate each (scenario, features, law) once (the arm in its kinematic mode).

    Args:
        keys: the runs.
        cfg: report settings.
        plant: ``camera`` or ``arm``.
        bar: progress bar advanced once per run.
    Returns:
        (results by key, wall time per run id).
    """
    results, walls = {}, {}
    prefix = "" if plant == "camera" else f"{plant}-"
    for key in keys:
        sc_name, feat, law = key
        if bar is not None:
            bar.update(0, label=f"reproduce: {prefix}{sc_name}/{feat}/{law}".ljust(48))
        res = simulate(scenario_for(sc_name, cfg), feat, law, plant=plant, arm_mode="kinematic")
        results[key] = res
        walls[f"{prefix}{sc_name}-{feat}-{law}"] = res.wall_time_s
        if bar is not None:
            bar.update()
    return results, walls


def run_record(result: SimulationResult, paper: tuple | None = None) -> dict:
    """The deterministic numbers of one run (no wall time).

    Args:
        result: a finished run.
        paper: (expected, claim, where) from PAPER_CLAIMS / ARM_CLAIMS, or None.
    Returns:
        JSON-ready dict.
    """
    e0 = result.e[0] if len(result.e) else None
    eT = result.e[-1] if len(result.e) else None
    n0 = float(np.linalg.norm(e0)) if e0 is not None else None
    nT = float(np.linalg.norm(eT)) if eT is not None else None
    prefix = "" if result.plant == "camera" else f"{result.plant}-"
    rec: dict[str, Any] = {
        "id": f"{prefix}{result.scenario.name}-{result.features}-{result.law}",
        "features": result.features,
        "law": result.law,
        "scenario": result.scenario.name,
        "plant": result.plant,
        "reason": result.reason,
        "message": result.message,
        "converged": result.converged,
        "T": result.sim_time_s,
        "samples": int(len(result.t)),
        "e0_norm": n0,
        "eT_norm": nT,
        "ratio": (nT / n0) if (n0 and nT is not None) else None,
        "s_star": floats(result.s_star),
        "e0": floats(e0) if e0 is not None else [],
        "eT": floats(eT) if eT is not None else [],
        "seed": result.scenario.seed,
        "period": result.scenario.period,
    }
    rec["shape"] = shape_record(result)
    if paper is not None:
        expected, claim, where = paper
        rec["paper"] = {"expected": expected, "claim": claim, "where": where}
        rec["agrees"] = agrees(expected, result.reason)
        shape_ok = shape_agrees(claim, rec["shape"]) if rec["agrees"] else None
        if shape_ok is not None:
            rec["agrees_shape"] = shape_ok
            rec["agrees"] = shape_ok
    return rec


TWIST_NAMES = ("Vx", "Vy", "Vz", "Wx", "Wy", "Wz")


def is_monotonic(x: np.ndarray, rtol: float = 1e-9) -> bool:
    """Whether a sampled signal never changes direction (steps below rtol * max|x| are ignored)."""
    d = np.diff(np.asarray(x, float))
    tol = rtol * max(float(np.max(np.abs(x))) if len(x) else 0.0, 1e-12)
    return bool(np.all(d <= tol) or np.all(d >= -tol))


def shape_record(result: SimulationResult) -> dict:
    """Monotonicity of each e_i and of each non-zero twist component, and ‖e‖/‖e(0)‖ against exp(-λt).

    These are what the paper's captions claim ("strictly monotonic e and v", "pure exponential
    decrease", "non-monotonic rotations"), so the report checks them instead of only the end reason.
    """
    if len(result.t) < 3:
        return {}
    active = [i for i in range(6) if np.max(np.abs(result.v[:, i])) > 1e-9]
    ratio = np.linalg.norm(result.e, axis=1) / np.linalg.norm(result.e[0])
    return {
        "monotonic_e": [is_monotonic(result.e[:, i]) for i in range(result.e.shape[1])],
        "monotonic_v": {TWIST_NAMES[i]: is_monotonic(result.v[:, i]) for i in active},
        "max_deviation_from_exp": float(np.max(np.abs(ratio - np.exp(-result.scenario.gain * result.t)))),
    }


#: Largest |‖e‖/‖e(0)‖ - exp(-λt)| that still counts as "exponential" (the 40 ms hold gives ~5e-4).
EXPONENTIAL_TOL = 2e-3


def shape_agrees(claim: str, shape: dict) -> bool | None:
    """Check the shape words of a paper claim against :func:`shape_record` (None: nothing to check)."""
    if not shape:
        return None
    checks = []
    if "strictly monotonic e and v" in claim:
        checks.append(all(shape["monotonic_e"]) and all(shape["monotonic_v"].values()))
    if "non-monotonic rotations" in claim:
        checks.append(not all(v for k, v in shape["monotonic_v"].items() if k.startswith("W")))
    if "not pure exponential" in claim:
        checks.append(shape["max_deviation_from_exp"] > EXPONENTIAL_TOL)
    elif "exponential decrease" in claim:
        checks.append(shape["max_deviation_from_exp"] <= EXPONENTIAL_TOL)
    return all(checks) if checks else None


def shape_text(shape: dict) -> str:
    """e.g. 'e monotonic: all; v monotonic: Vz, Wx (not Wy); max |‖e‖/‖e(0)‖ - exp(-λt)| = 5.4e-04'."""
    if not shape:
        return ""
    me = shape["monotonic_e"]
    e_txt = "all" if all(me) else ", ".join(f"e{i + 1}" for i, m in enumerate(me) if m) or "none"
    v_yes = [k for k, m in shape["monotonic_v"].items() if m]
    v_no = [k for k, m in shape["monotonic_v"].items() if not m]
    v_txt = "all non-zero" if not v_no else (", ".join(v_yes) or "none") + f" (not {', '.join(v_no)})"
    return (
        f"e monotonic: {e_txt}; v monotonic: {v_txt}; max |‖e‖/‖e(0)‖ - exp(-λt)| = "
        f"{shape['max_deviation_from_exp']:.1e}"
    )


def outcome_text(rec: dict) -> str:
    """The end reason, with the first clause of the message for a run that did not converge."""
    msg = rec["message"].split(";")[0].strip()
    return rec["reason"] if rec["converged"] or not msg else f"{rec['reason']} ({msg})"


def ours_text(rec: dict) -> str:
    """Our outcome in words: reason, ‖e(0)‖ → ‖e(T)‖, ratio, T."""
    shape = shape_text(rec.get("shape", {}))
    return (
        f"{outcome_text(rec)}, ‖e‖ {fmt(rec['e0_norm'])} → {fmt(rec['eT_norm'])} "
        f"(ratio {fmt(rec['ratio'], 3)}) at T = {rec['T']:.2f} s" + (f"; {shape}" if shape else "")
    )


def verdict_text(rec: dict) -> str:
    """'agrees', 'differs' or '—' (paper silent)."""
    return {True: "agrees", False: "differs", None: "—"}[rec.get("agrees")]


def differences_text(keys: Iterable[str]) -> str:
    """The 'Differences:' part of a caption."""
    text = " ".join(DIFFERENCES[k] for k in keys)
    return "Differences: " + (text or "none known for this figure.")


def caption(spec: FigureSpec, rec: dict, prefix: str = "") -> str:
    """Caption of a run figure: paper caption, scenario, the paper's claim, our numbers, differences.

    Args:
        spec: the figure.
        rec: its run record (with ``paper`` when the paper states an outcome).
        prefix: e.g. "Fig. 7 analogue. ".
    Returns:
        The caption.
    """
    parts = [
        f"{prefix}{spec.paper_caption}",
        f"Scenario: {spec.scenario}; features {spec.features} ({feature_label(spec.features)}), {spec.law} law.",
    ]
    if "paper" in rec:
        parts.append(f"Paper ({rec['paper']['where']}): {rec['paper']['claim']}.")
    parts.append(f"Ours: {ours_text(rec)}" + (f"; {verdict_text(rec)}." if rec.get("agrees") is not None else "."))
    parts.append(differences_text(spec.differences))
    return " ".join(parts)


def draw(spec: FigureSpec, result: SimulationResult, path: Path, dpi: int) -> Path:
    """The picture of ``spec.kind`` (image, servo, experiment, traces) for one run.

    Args:
        spec: the figure.
        result: its run.
        path: PNG file.
        dpi: resolution.
    Returns:
        ``path``.
    """
    what = f"{spec.features} / {spec.law} / {spec.scenario}: {result.reason}"
    title = f"Fig. {spec.number} analogue: {what}" if spec.number else what
    if spec.kind == "image":
        return plotting.plot_image(result, path)
    if spec.kind == "servo":
        return plotting.plot_servo_figure(result, path, title, dpi)
    if spec.kind == "experiment":
        return plotting.plot_experiment_figure(result, path, title, dpi)
    if spec.kind == "traces":
        return plotting.plot_image_traces(result, path, title, dpi)
    raise ValueError(f"unknown figure kind {spec.kind!r}")


def epipolar_intersection(result: SimulationResult) -> dict:
    """Least-squares common point of the N epipolar lines (initial -> desired spot) of a run (Figs. 6, 9).

    Args:
        result: a finished run.
    Returns:
        dict(point_px, max_distance_px (largest distance of that point to a line), angle_1_2_deg
        (between the lines of lasers 1 and 2), initial_px, desired_px).
    """
    p0 = result.pixels[0].reshape(-1, 2)
    ps = result.x_star_pixels.reshape(-1, 2)
    d = p0 - ps
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    nrm = np.column_stack([-d[:, 1], d[:, 0]])
    pt = np.linalg.lstsq(nrm, np.sum(nrm * ps, axis=1), rcond=None)[0]
    dist = np.abs(nrm @ pt - np.sum(nrm * ps, axis=1))
    ang = math.degrees(math.acos(min(1.0, abs(float(d[0] @ d[1])))))
    return {
        "point_px": floats(pt),
        "max_distance_px": float(dist.max()),
        "angle_1_2_deg": ang,
        "initial_px": floats(p0),
        "desired_px": floats(ps),
    }


def write_runs_csv(path: Path, recs: list[dict]) -> None:
    """runs.csv: one line per run (id, plant, scenario, features, law, reason, norms, ratio, T, paper, agrees).

    Args:
        path: CSV file.
        recs: run records (:func:`run_record`).
    """
    import csv

    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "id",
                "plant",
                "scenario",
                "features",
                "law",
                "reason",
                "e0_norm",
                "eT_norm",
                "ratio",
                "T",
                "paper_expected",
                "agrees",
            ]
        )
        for r in recs:
            p = r.get("paper") or {}
            w.writerow(
                [
                    r["id"],
                    r["plant"],
                    r["scenario"],
                    r["features"],
                    r["law"],
                    r["reason"],
                    repr(r["e0_norm"]),
                    repr(r["eT_norm"]),
                    repr(r["ratio"]),
                    repr(r["T"]),
                    p.get("expected") or "",
                    "" if r.get("agrees") is None else r["agrees"],
                ]
            )
