"""Replay one run of a finished campaign through the Drake diagram (its draws come from (seed, run) alone)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from ..errors import ConfigError
from .drake_route import outcome_of, row_run, simulate_row
from .run import read_rows, scenario_from_state, stored_spec
from .spec import draw_runs


def replay_run(out_dir: Path | str, run: int, runs_out: Path | str | None = None) -> list[dict]:
    """For each feature set x law: the stored row of ``run`` and the Drake route's outcome of the same draws.

    ``runs_out``: also write each replayed run as ``simulate`` does (``runs_out/<features>_<law>/``: run.yaml,
    trajectory.csv, summary.json), so ``ptp-drake simulate --config .../run.yaml`` runs that row again.
    Returns:
        [{"features", "law", "route", "stored": {reason, final_error_ratio, t_end}, "drake": {...}, "dir"}, ...].
    """
    out_dir = Path(out_dir)
    state_path = out_dir / "campaign.json"
    if not state_path.is_file():
        raise ConfigError(f"replay: {out_dir} holds no campaign.json")
    state = json.loads(state_path.read_text())
    spec = stored_spec(out_dir)
    if not (isinstance(run, int) and 0 <= run < spec.runs):
        raise ConfigError(f"run: must be in [0, {spec.runs - 1}] for this campaign, got {run}")
    base = scenario_from_state(state)
    stored = {}
    if (out_dir / "runs.csv").is_file():
        stored = {(r["features"], r["law"]): r for r in read_rows(out_dir / "runs.csv") if int(r["run"]) == run}
    draws = draw_runs(spec, [run], base)
    out = []
    for f in spec.features:
        for law in spec.laws:
            res = simulate_row(base, f, law, draws, 0, spec.sensing)
            reason, t_end, ratio, _ = outcome_of(res)
            row = stored.get((f, law))
            where = None if runs_out is None else _write_row(Path(runs_out) / f"{f}_{law}", res, row_run(
                base, f, law, draws, 0, spec.sensing))  # fmt: skip
            out.append(
                {
                    "features": f,
                    "law": law,
                    "route": row["route"] if row else None,
                    "stored": None
                    if row is None
                    else {
                        "reason": row["reason"],
                        "final_error_ratio": float(row["final_error_ratio"]) if row["final_error_ratio"] else None,
                        "t_end": float(row["t_end"]),
                    },
                    "drake": {
                        "reason": reason,
                        "final_error_ratio": ratio if math.isfinite(ratio) else None,
                        "t_end": t_end,
                    },
                    "dir": where,
                }
            )
    return out


def _write_row(out: Path, res, run) -> str:
    """The simulate outputs of a replayed row (run.yaml alone when the run could not start)."""
    from ..config.run import save_run
    from ..outputs import atomic_write_text, check_output_dir
    from ..simulate import SimulationResult, write_outputs

    out = check_output_dir(out, "--out")
    if isinstance(res, SimulationResult):
        write_outputs(res, out)
    else:
        atomic_write_text(out / "run.yaml", save_run(run))
    return str(out)


def _text(r: dict | None) -> str:
    if r is None:
        return "not in runs.csv"
    ratio = "-" if r["final_error_ratio"] is None else f"{r['final_error_ratio']:.10g}"
    return f"{r['reason']}, ||e(T)||/||e(0)|| = {ratio}, t_end = {r['t_end']:.4g} s"


def replay(out_dir: Path | str, run: int, runs_out: Path | str | None = None) -> list[str]:
    """The lines ``campaign --replay`` prints: both results of every feature set x law of run ``run``."""
    lines = []
    for r in replay_run(out_dir, run, runs_out):
        s, d = r["stored"], r["drake"]
        lines.append(f"run {run} {r['features']} / {r['law']}:")
        lines.append(f"  campaign ({r['route']}): {_text(s)}")
        lines.append(f"  drake replay: {_text(d)}")
        if s and s["final_error_ratio"] and d["final_error_ratio"]:
            rel = abs(d["final_error_ratio"] / s["final_error_ratio"] - 1.0)
            lines.append(f"  same reason: {s['reason'] == d['reason']}, ratio relative difference {rel:.2g}")
        if r["dir"] is not None:
            lines.append(f"  run file: {r['dir']}/run.yaml (ptp-drake simulate --config it)")
    return lines
