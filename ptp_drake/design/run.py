"""``ptp-drake design``: the search, its outputs and the Drake-route verification of the best layout and the cross.

Directory ``out``:

* ``evaluations.jsonl``: the journal (design.search), appended as the search goes; a rerun reuses it;
* ``verify/<best|cross>[_r<i>]/``: the verification campaigns (campaign.run, route drake; resumed on a rerun);
* the outputs, built in a stage and moved in together at the end (outputs.staged_dir: an interrupted run leaves
  the previous ones or none): ``ranking.csv`` and ``ranking.json`` (every distinct layout evaluated, best first),
  ``pareto.png`` (the objective against the baseline and against the number of lasers), ``best_sensor.yaml``
  (a SensorFile, model cross with ``cross.layout``, for ``--sensor``), ``best_layout.yaml`` (its LaserLayout),
  ``best_scenario.yaml``, ``verification.json`` and ``design.json`` (the summary, written last).
"""

from __future__ import annotations

import csv
import dataclasses as dc
import io
import json
import time
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed

from ..campaign.executor import connect, local_client, quiet_close
from ..campaign.run import run_campaign
from ..campaign.stats import wilson_interval
from ..config.sensor import cross_sensor_file
from ..errors import ConfigError
from ..outputs import atomic_write_text, staged_dir
from .figures import plot_pareto
from .search import JOURNAL, ranked, run_search, search_setup
from .tolerances import PARAMETERS, Tolerances, cross_params, layout_scenario, scenario_yaml

#: The files of ``out`` the command replaces as a whole (outputs.staged_dir's ``owned``).
OUTPUTS = ("ranking.csv", "ranking.json", "pareto.png", "best_sensor.yaml", "best_layout.yaml",
           "best_scenario.yaml", "verification.json", "design.json")  # fmt: skip
#: Columns of ranking.csv.
RANK_COLUMNS = ["rank", *PARAMETERS, "lasers", "baseline", "objective", "success_rate", "converged", "runs",
                "margin", "accuracy_mm", "refused"]  # fmt: skip


def _cell(v) -> str:
    """A number of ranking.csv as it round-trips ("" where it was not computed)."""
    return "" if v is None else repr(v)


def _ranking_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(RANK_COLUMNS)
    for r in rows:
        p = r["params"]
        w.writerow(
            [r["rank"], *(p[k] for k in PARAMETERS), r["n_lasers"], _cell(r["baseline"]), _cell(r["objective"])]
            + [_cell(r["success_rate"]), r["converged"], r["runs"], _cell(r["margin"]), _cell(r["accuracy_mm"])]
            + [r["refused"]]
        )
    return buf.getvalue()


def _executor(workers: int, scheduler: str | None):
    """(client, cluster) of the evaluations: none (in this process), a LocalCluster or a scheduler's client."""
    if scheduler is not None:
        return connect(scheduler), None
    if workers > 0:
        return local_client(workers)
    return None, None


def verify(tol: Tolerances, params: dict, name: str, out: Path, workers: int, scheduler: str | None) -> dict:
    """The Drake-route campaign of the layout ``params`` over the box (``verify_runs`` runs, split between the
    surfaces), resumed when ``out/verify/<name>*`` holds it; its counts and Wilson 95 % interval."""
    base = tol.base_scenario()
    parts, k_total, n_total = [], 0, 0
    for i, (spec, (surface, _)) in enumerate(zip(tol.campaign_specs(base, tol.verify_runs), tol.surfaces(base))):
        d = out / "verify" / (name if i == 0 else f"{name}_r{i}")
        d.mkdir(parents=True, exist_ok=True)
        sc_path = d.parent / f"{d.name}.scenario.yaml"
        atomic_write_text(sc_path, scenario_yaml(layout_scenario(base, params, surface)))
        spec = dc.replace(spec, scenario=str(sc_path), route="drake", workers=workers, scheduler=scheduler)
        if scheduler is not None:
            spec.workers = None
        try:
            summary = run_campaign(spec.validate(), d, resume=(d / "campaign.json").exists(), progress=False,
                                   figures=False)  # fmt: skip
        except ConfigError as exc:  # a directory moved since (the campaign names its scenario file by its path)
            why = f"verify: {d} holds another verification campaign ({exc}); remove {d} to run it again"
            raise ConfigError(why) from None
        g = summary["groups"][0]
        k_total, n_total = k_total + g["converged"], n_total + g["runs"]
        parts.append({"surface_radius": surface.radius if surface.kind != "plane" else None, "dir": str(d)}
                     | {key: g[key] for key in ("runs", "converged", "success_rate", "success_rate_wilson95", "reasons")})  # fmt: skip
    lo, hi = wilson_interval(k_total, n_total)
    rate = k_total / n_total
    return {"params": params, "runs": n_total, "converged": k_total, "success_rate": rate,
            "success_rate_wilson95": [lo, hi], "parts": parts}  # fmt: skip


def _verification(tol: Tolerances, best: dict, out: Path, workers: int, scheduler: str | None) -> dict:
    """Both verification campaigns side by side (the cross's reused when the best is the cross)."""
    v_best = verify(tol, best, "best", out, workers, scheduler)
    v_cross = v_best if best == cross_params() else verify(tol, cross_params(), "cross", out, workers, scheduler)
    (b_lo, b_hi), (c_lo, c_hi) = v_best["success_rate_wilson95"], v_cross["success_rate_wilson95"]
    verdict = "best above the cross" if b_lo > c_hi else "cross above the best" if c_lo > b_hi else "overlapping"
    return {"route": "drake", "best": v_best, "cross": v_cross, "intervals": verdict}


def _write_outputs(stage: Path, tol: Tolerances, objective: str, rows: list[dict], summary: dict) -> None:
    """Every output but the verification into ``stage``."""
    atomic_write_text(stage / "ranking.csv", _ranking_csv(rows))
    atomic_write_text(stage / "ranking.json", json.dumps(rows, indent=1, sort_keys=True) + "\n")
    plot_pareto(rows, objective, stage / "pareto.png")
    base = tol.base_scenario()
    sc = layout_scenario(base, rows[0]["params"])
    sensor = cross_sensor_file(sc.cross, base.intrinsics)
    sensor.validate()
    atomic_write_text(stage / "best_sensor.yaml", yaml_dump_typed(sensor))
    if sc.cross.layout is not None:
        atomic_write_text(stage / "best_layout.yaml", yaml_dump_typed(sc.cross.layout))
    else:
        from ..config import cross_layout

        atomic_write_text(stage / "best_layout.yaml", yaml_dump_typed(cross_layout(sc.cross.baseline)))
    atomic_write_text(stage / "best_scenario.yaml", scenario_yaml(sc))


def run_design(
    tol: Tolerances,
    objective: str,
    out: Path,
    budget: int = 200,
    workers: int = 0,
    scheduler: str | None = None,
    verify_drake: bool = True,
) -> dict:
    """Search, write the outputs, verify on the Drake route; returns design.json's content."""
    t0 = time.perf_counter()
    tol.validate()
    client, cluster = _executor(workers, scheduler)  # a scheduler that does not answer: refused before any file
    try:
        out.mkdir(parents=True, exist_ok=True)
        jm = run_search(tol, objective, budget, out / JOURNAL, client)
    finally:
        quiet_close(client, cluster)
    rows = ranked(jm.evaluations())
    t_search = time.perf_counter() - t0
    verification = _verification(tol, rows[0]["params"], out, workers, scheduler) if verify_drake else None
    setup = search_setup(tol, budget)
    summary = {
        "objective": objective,
        "tolerances": dc.asdict(tol),
        "tolerances_sha256": tol.identity(),
        "budget": budget,
        "search": {k: setup[k] for k in ("names", "bounds", "popsize", "maxiter")},
        "evaluations": len(rows),
        "best": rows[0],
        "cross": next((r for r in rows if r["params"] == cross_params()), None),
        "verification": verification,
    }
    with staged_dir(out, markers=("design.json",), owned=OUTPUTS) as stage:
        _write_outputs(stage, tol, objective, rows, summary)
        if verification is not None:
            atomic_write_text(stage / "verification.json", json.dumps(verification, indent=1, sort_keys=True) + "\n")
        atomic_write_text(stage / "design.json", json.dumps(summary, indent=1, sort_keys=True) + "\n")
    return summary | {"new_evaluations": jm.new, "search_wall_s": t_search}
