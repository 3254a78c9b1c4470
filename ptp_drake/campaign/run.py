"""Run a campaign: chunks of runs as Dask tasks, results written chunk by chunk, resumable.

Output directory:

* ``campaign.json``: the campaign (its result-determining fields, the base scenario, the routes and the
  chunk size), written before any work; ``--resume`` checks it.
* ``chunks/<features>__<law>__<start>.csv`` + ``.json``: one finished chunk (rows, and its route and compute
  time); each written atomically as soon as its task returns to the client, the ``.json`` last.
* ``runs.csv`` (one row per run and feature set x law, sorted by run, then the order of ``features`` and
  ``laws``), ``summary.json`` and the figures, assembled from the chunks at the end.

A chunk is one (feature set, law, run range) task. Workers receive plain dataclasses (the spec, the base
Scenario, the run indices), draw their runs from (seed, run) and build their own diagrams or arrays; the
client alone writes files.
"""

from __future__ import annotations

import csv
import dataclasses as dc
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from ..config import Scenario
from ..errors import ConfigError
from .batched import batched_supports, simulate_batch
from .drake_route import simulate_drake
from .spec import CampaignSpec, Draws, draw_runs
from .stats import wilson_interval

#: Runs per chunk when ``chunk_size`` is 0, per route.
DEFAULT_CHUNK = {"batched": 500, "drake": 10}
#: Seconds to wait for an existing scheduler before giving up (exit 2).
SCHEDULER_TIMEOUT_S = 3.0
#: Columns of runs.csv (``d<i>x``, ``d<i>y``: direction error of laser i about X and Y of L, deg).
COLUMNS = (
    ["run", "features", "law", "route", "tx", "ty", "tz", "roll", "pitch", "yaw"]
    + [f"d{i}{a}" for i in range(1, 5) for a in "xy"]
    + ["ku", "kv", "u0", "v0", "tilt_x", "tilt_y", "tilt", "distance", "latency_frames", "drop_rate", "sensing"]
    + ["seed"]
    + ["reason", "converged", "final_error_ratio", "t_end", "steps"]
)
#: Drawn parameters of runs.csv that the figures plot success against.
PARAMETERS = ("tx", "ty", "tz", "roll", "pitch", "yaw", "ku", "kv", "u0", "v0", "tilt_x", "tilt_y", "distance")


@dc.dataclass
class ChunkTask:
    """One task: runs [start, stop) of one feature set x law with one route (picklable)."""

    spec: CampaignSpec
    base: Scenario
    features: str
    law: str
    route: str
    start: int
    stop: int

    @property
    def key(self) -> str:
        """File stem of the chunk."""
        return f"{self.features}__{self.law}__{self.start:08d}"


@dc.dataclass
class ChunkResult:
    """What a task sends back: its rows and its compute time (s)."""

    key: str
    features: str
    law: str
    route: str
    rows: list
    compute_s: float


def tilt_angle_deg(tilt_deg: np.ndarray) -> np.ndarray:
    """Angle between the optical axis and the plane normal (deg) of Appendix A tilts (alpha_x, alpha_y)."""
    t = np.tan(np.radians(tilt_deg))
    return np.degrees(np.arctan(np.hypot(t[..., 0], t[..., 1])))


def _fmt(v: float) -> str:
    return "" if not math.isfinite(v) else f"{float(v) + 0.0:.12g}"


def rows_of(task: ChunkTask, draws: Draws, out) -> list:
    """runs.csv rows (lists of strings) of ``draws`` and their outcome ``out``."""
    dirs = np.zeros((len(draws), 4, 2)) if draws.direction_deg is None else draws.direction_deg
    tilt = tilt_angle_deg(draws.tilt_deg)
    rows = []
    for i in range(len(draws)):
        vals = (
            list(draws.translation[i])
            + list(draws.rpy_deg[i])
            + list(dirs[i].reshape(8))
            + list(draws.intrinsics_error[i])
            + [draws.tilt_deg[i, 0], draws.tilt_deg[i, 1], tilt[i], draws.distance[i]]
            + [task.base.faults.latency_frames, task.base.faults.drop_rate]
        )
        reason = str(out.reason[i])
        rows.append(
            [str(int(draws.run[i])), task.features, task.law, task.route]
            + [_fmt(v) for v in vals]
            + [task.spec.sensing, str(int(draws.seed[i])), reason, str(int(reason == "converged"))]
            + [_fmt(out.final_error_ratio[i]), _fmt(out.t_end[i]), str(int(out.steps[i]))]
        )
    return rows


def run_chunk(task: ChunkTask) -> ChunkResult:
    """Draw and run one chunk (on a worker or in this process)."""
    t0 = time.perf_counter()
    draws = draw_runs(task.spec, range(task.start, task.stop), task.base)
    if task.route == "batched":
        out = simulate_batch(task.base, task.features, task.law, draws)
    else:
        out = simulate_drake(task.base, task.features, task.law, draws, task.spec.sensing)
    rows = rows_of(task, draws, out)
    return ChunkResult(task.key, task.features, task.law, task.route, rows, time.perf_counter() - t0)


def choose_routes(spec: CampaignSpec, base: Scenario) -> dict:
    """{(features, law): route}: ``spec.route`` (ConfigError where batched is not supported) or the default."""
    routes = {}
    for f in spec.features:
        for law in spec.laws:
            ok, why = batched_supports(f, law, base)
            if spec.sensing != "analytic":
                ok, why = False, f"sensing {spec.sensing}: the batched route computes the spots analytically"
            if spec.route == "batched" and not ok:
                raise ConfigError(f"route: the batched route does not support {f} / {law}: {why}; use --route drake")
            routes[(f, law)] = spec.route or ("batched" if ok else "drake")
    return routes


def plan_tasks(spec: CampaignSpec, base: Scenario, routes: dict, chunk_size: dict) -> list[ChunkTask]:
    """Every chunk of the campaign."""
    tasks = []
    for (f, law), route in routes.items():
        size = chunk_size[route]
        for a in range(0, spec.runs, size):
            tasks.append(ChunkTask(spec, base, f, law, route, a, min(spec.runs, a + size)))
    return tasks


def scenario_from_state(state: dict) -> Scenario:
    """The base Scenario stored in campaign.json (Drake YAML, so every nested dataclass comes back)."""
    return yaml_load_typed(schema=Scenario, data=state["base_scenario_yaml"])


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _write_chunk(out: Path, res: ChunkResult) -> None:
    buf = [",".join(COLUMNS)] + [",".join(r) for r in res.rows]
    _atomic_write(out / "chunks" / f"{res.key}.csv", "\n".join(buf) + "\n")
    meta = {"features": res.features, "law": res.law, "route": res.route, "runs": len(res.rows)}
    meta["compute_s"] = res.compute_s
    _atomic_write(out / "chunks" / f"{res.key}.json", json.dumps(meta) + "\n")


def _finished(out: Path) -> set:
    d = out / "chunks"
    return {p.stem for p in d.glob("*.json")} if d.is_dir() else set()


def stored_spec(out: Path | str) -> CampaignSpec:
    """The CampaignSpec stored in ``out/campaign.json`` (ConfigError if there is none)."""
    path = Path(out) / "campaign.json"
    if not path.is_file():
        raise ConfigError(f"resume: {out} holds no campaign.json to resume")
    return CampaignSpec(**json.loads(path.read_text())["spec"])


def _prepare_out(out: Path, spec: CampaignSpec, base: Scenario, routes: dict, resume: bool) -> dict:
    """Create/check ``out`` and campaign.json; returns the chunk sizes to use."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"out: {out} exists and is not a directory")
    state_path = out / "campaign.json"
    chunk = {r: (spec.chunk_size or DEFAULT_CHUNK[r]) for r in DEFAULT_CHUNK}
    if state_path.exists():
        if not resume:
            raise ConfigError(
                f"out: {out} already holds a campaign; add --resume to continue it or choose another --out"
            )
        state = json.loads(state_path.read_text())
        stored = state["spec"]
        diff = sorted(k for k, v in spec.identity().items() if stored.get(k) != json.loads(json.dumps(v)))
        if diff:
            raise ConfigError(
                f"resume: the campaign in {out} differs in {', '.join(diff)}; resume it with the same fields "
                "(or with --resume --out DIR alone)"
            )
        if state.get("base_scenario_yaml") != yaml_dump_typed(base):
            raise ConfigError(f"resume: the scenario {spec.scenario} has changed since the campaign in {out} started")
        return {r: int(s) for r, s in state["chunk_size"].items()}
    if resume and out.exists() and any(out.iterdir()):
        raise ConfigError(f"resume: {out} holds no campaign.json to resume")
    try:
        (out / "chunks").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"out: cannot create {out}: {exc.strerror}") from None
    state = {
        "spec": spec.identity(),
        "base_scenario_yaml": yaml_dump_typed(base),
        "routes": {f"{f}/{law}": r for (f, law), r in routes.items()},
        "chunk_size": chunk,
    }
    _atomic_write(state_path, json.dumps(state, indent=1) + "\n")
    return chunk


class _NoBar:
    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass

    def update(self, n: int = 1) -> None:
        pass


def _progress_bar(total: int, initial: int, enabled: bool):
    """tqdm on stderr; nothing when disabled."""
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc="campaign", unit="run", file=sys.stderr)


def _distributed():
    """The ``distributed`` module; ConfigError naming the extra when it is not installed."""
    try:
        import distributed
    except ImportError:
        raise ConfigError(
            "workers/scheduler: Dask is not installed: pip install 'ptp_drake[campaign]', or run in this "
            "process with --workers 0"
        ) from None
    return distributed


def connect(scheduler: str):
    """A distributed.Client on an existing scheduler; ConfigError within SCHEDULER_TIMEOUT_S if unreachable."""
    Client = _distributed().Client

    try:
        return Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)
    except (OSError, TimeoutError) as exc:
        raise ConfigError(
            f"scheduler: cannot reach the Dask scheduler at {scheduler} within {SCHEDULER_TIMEOUT_S:g} s ({exc})"
        ) from None


def _local_client(workers: int):
    import logging

    dist = _distributed()
    Client, LocalCluster = dist.Client, dist.LocalCluster

    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=logging.ERROR,
    )
    return Client(cluster), cluster


def _execute(tasks: list[ChunkTask], spec: CampaignSpec, on_result, client=None) -> dict:
    """Run the tasks in this process (workers = 0), on a LocalCluster or on ``client`` (``spec.scheduler``)."""
    if not tasks:
        if client is not None:
            client.close()
        return {"executor": "none"}
    if spec.scheduler is None and spec.workers == 0:
        for t in tasks:
            on_result(run_chunk(t))
        return {"executor": "in-process", "workers": 0}
    as_completed = _distributed().as_completed
    cluster = None
    info: dict[str, object]
    if client is not None:
        info = {"executor": "scheduler", "scheduler": spec.scheduler}
    else:
        n = spec.workers or os.cpu_count() or 1
        client, cluster = _local_client(n)
        info = {"executor": "LocalCluster", "workers": n}
    try:
        info.setdefault("workers", len(client.scheduler_info().get("workers", {})))
        futures = client.map(run_chunk, tasks, pure=False)
        for fut in as_completed(futures):
            on_result(fut.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return info


def read_rows(path: Path) -> list[dict]:
    """runs.csv (or a chunk file) as a list of dicts of strings."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _assemble(out: Path, spec: CampaignSpec) -> list[dict]:
    """runs.csv from the chunk files, sorted by run, then features and law in the campaign's order."""
    order_f = {f: i for i, f in enumerate(spec.features)}
    order_l = {law: i for i, law in enumerate(spec.laws)}
    rows = []
    for p in sorted((out / "chunks").glob("*.csv")):
        if (out / "chunks" / f"{p.stem}.json").exists():
            rows.extend(read_rows(p))
    rows.sort(key=lambda r: (int(r["run"]), order_f[r["features"]], order_l[r["law"]]))
    with open(out / "runs.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    return rows


def summarize(rows: list[dict], spec: CampaignSpec, out: Path, routes: dict, wall_s: float, info: dict) -> dict:
    """summary.json: per feature set x law the count, success rate (Wilson 95 %), reasons, median ratio, times."""
    metas = [json.loads(p.read_text()) for p in sorted((out / "chunks").glob("*.json"))]
    groups = []
    for (f, law), route in routes.items():
        g = [r for r in rows if r["features"] == f and r["law"] == law]
        n = len(g)
        k = sum(r["reason"] == "converged" for r in g)
        reasons: dict = {}
        for r in g:
            reasons[r["reason"]] = reasons.get(r["reason"], 0) + 1
        ratios = [float(r["final_error_ratio"]) for r in g if r["final_error_ratio"] != ""]
        compute = sum(m["compute_s"] for m in metas if m["features"] == f and m["law"] == law)
        lo, hi = wilson_interval(k, n)
        groups.append(
            {
                "features": f,
                "law": law,
                "route": route,
                "runs": n,
                "converged": k,
                "success_rate": k / n if n else 0.0,
                "success_rate_wilson95": [lo, hi],
                "reasons": dict(sorted(reasons.items())),
                "median_final_error_ratio": float(np.median(ratios)) if ratios else None,
                "compute_time_s": compute,
                "runs_per_s": n / compute if compute > 0 else None,
            }
        )
    summary = {
        "campaign": spec.identity(),
        "groups": groups,
        "batched_route_supports": "constant law of points, points-combination, area-angles, decoupled, corrected; "
        "current law of decoupled, corrected (sampled loop, period > 0, faults included); everything else runs on "
        "the drake route",
        "wall_time_s": wall_s,
        "runs_per_s": len(rows) / wall_s if wall_s > 0 else None,
        "execution": info,
    }
    _atomic_write(out / "summary.json", json.dumps(summary, indent=1, allow_nan=False) + "\n")
    return summary


def run_campaign(
    spec: CampaignSpec,
    out: Path | str,
    resume: bool = False,
    progress: bool = True,
    on_chunk=None,
    figures: bool = True,
    dpi: int = 80,
) -> dict:
    """Run (or resume) ``spec`` into ``out``; returns summary.json's content.

    ``on_chunk(result)`` runs after each chunk is written (tests use it to interrupt a campaign);
    ``figures``: draw the PNGs (at ``dpi``).
    Raises ConfigError on bad input, before any run.
    """
    t0 = time.perf_counter()
    spec.validate()
    out = Path(out)
    base = spec.base_scenario()
    routes = choose_routes(spec, base)
    client = connect(spec.scheduler) if spec.scheduler is not None else None  # fail fast, before any file
    try:
        chunk = _prepare_out(out, spec, base, routes, resume)
    except ConfigError:
        if client is not None:
            client.close()
        raise
    done = _finished(out)
    tasks = [t for t in plan_tasks(spec, base, routes, chunk) if t.key not in done]
    total = spec.runs * len(routes)
    done_runs = total - sum(t.stop - t.start for t in tasks)
    with _progress_bar(total, done_runs, progress) as bar:

        def on_result(res: ChunkResult) -> None:
            _write_chunk(out, res)
            bar.update(len(res.rows))
            if on_chunk is not None:
                on_chunk(res)

        info = _execute(tasks, spec, on_result, client)
    rows = _assemble(out, spec)
    summary = summarize(rows, spec, out, routes, time.perf_counter() - t0, info)
    if figures:
        from .figures import plot_campaign

        plot_campaign(rows, spec, out, dpi=dpi)
    return summary
