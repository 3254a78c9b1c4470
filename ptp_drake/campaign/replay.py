"""Replay one run of a finished campaign through the Drake diagram (its draws come from (seed, run) alone)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from ..errors import ConfigError
from .drake_route import outcome_of, simulate_row
from .run import read_rows, scenario_from_state, stored_spec
from .spec import draw_runs


def replay_run(out_dir: Path | str, run: int) -> list[dict]:
    """For each feature set x law: the stored row of ``run`` and the Drake route's outcome of the same draws.

    Returns:
        [{"features", "law", "route", "stored": {reason, final_error_ratio, t_end}, "drake": {...}}, ...].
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
            reason, t_end, ratio, _ = outcome_of(simulate_row(base, f, law, draws, 0, spec.sensing))
            row = stored.get((f, law))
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
                }
            )
    return out


def _text(r: dict | None) -> str:
    if r is None:
        return "not in runs.csv"
    ratio = "-" if r["final_error_ratio"] is None else f"{r['final_error_ratio']:.10g}"
    return f"{r['reason']}, ||e(T)||/||e(0)|| = {ratio}, t_end = {r['t_end']:.4g} s"


def replay(out_dir: Path | str, run: int) -> list[str]:
    """The lines ``campaign --replay`` prints: both results of every feature set x law of run ``run``."""
    lines = []
    for r in replay_run(out_dir, run):
        s, d = r["stored"], r["drake"]
        lines.append(f"run {run} {r['features']} / {r['law']}:")
        lines.append(f"  campaign ({r['route']}): {_text(s)}")
        lines.append(f"  drake replay: {_text(d)}")
        if s and s["final_error_ratio"] and d["final_error_ratio"]:
            rel = abs(d["final_error_ratio"] / s["final_error_ratio"] - 1.0)
            lines.append(f"  same reason: {s['reason'] == d['reason']}, ratio relative difference {rel:.2g}")
    return lines
