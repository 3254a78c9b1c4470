"""Run a campaign: chunks of runs as Dask tasks, results written chunk by chunk, resumable.

Output directory:

* ``campaign.json``: the campaign (its result-determining fields, the base scenario, the routes, the
  chunk size and their hash ``campaign_sha256``), written before any work; ``--resume`` checks it.
* ``chunks/<features>__<law>__<start>.csv`` + ``.json``: one finished chunk (rows; its range, route, hashes
  and compute time: :mod:`.chunks`); each written atomically as soon as its task returns to the client, the
  ``.json`` last. ``--resume`` verifies every chunk and runs again each one that does not verify.
* ``runs.csv`` (one row per run and feature set x law, sorted by run, then the order of ``features`` and
  ``laws``), ``summary.json`` and the figures, assembled from the verified chunks at the end, and only when
  every chunk of the campaign verifies.
* ``campaign.lock``: held (``fcntl.flock``) while a process works on the directory.

A chunk is one (feature set, law, run range) task. Workers receive plain dataclasses (the spec, the base
Scenario, the run indices), draw their runs from (seed, run) and build their own diagrams or arrays; the
client alone writes files.
"""

from __future__ import annotations

import csv
import dataclasses as dc
import io
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from ..config import Scenario
from ..errors import ConfigError
from ..inputs import read_text_input
from .batched import batched_supports, simulate_batch
from .chunks import (
    atomic_write_bytes,
    campaign_hash,
    campaign_lock,
    columns,
    sha256,
    stray_files,
    verify_chunk,
    write_chunk,
)
from .drake_route import simulate_drake
from .executor import available_cores, connect, local_client, quiet_close, run_tasks
from .spec import MAX_CHUNK_SIZE, MAX_CHUNKS, CampaignSpec, Draws, draw_runs
from .stats import wilson_interval

#: Runs per chunk when ``chunk_size`` is 0, per route.
DEFAULT_CHUNK = {"batched": 500, "drake": 10}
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
    start: int
    stop: int
    rows: list
    compute_s: float


def tilt_angle_deg(tilt_deg: np.ndarray) -> np.ndarray:
    """Angle between the optical axis and the plane normal (deg) of Appendix A tilts (alpha_x, alpha_y)."""
    t = np.tan(np.radians(tilt_deg))
    return np.degrees(np.arctan(np.hypot(t[..., 0], t[..., 1])))


def _fmt(v: float) -> str:
    return "" if not math.isfinite(v) else f"{float(v) + 0.0:.12g}"


def spec_columns(spec: CampaignSpec, lasers: int = 4) -> list[str]:
    """runs.csv's columns of the campaign ``spec`` with ``lasers`` lasers (chunks.columns: the lens columns only
    when it draws the lens, one pair of direction columns per laser)."""
    return columns(len(spec.lens_deviations()) if spec.draws_distortion() else 0, lasers)


def rows_of(task: ChunkTask, draws: Draws, out) -> list:
    """runs.csv rows (lists of strings) of ``draws`` and their outcome ``out``."""
    n_lasers = task.base.cross.n_lasers
    dirs = np.zeros((len(draws), n_lasers, 2)) if draws.direction_deg is None else draws.direction_deg
    tilt = tilt_angle_deg(draws.tilt_deg)
    rows = []
    for i in range(len(draws)):
        vals = (
            list(draws.translation[i])
            + list(draws.rpy_deg[i])
            + list(dirs[i].reshape(2 * n_lasers))
            + list(draws.intrinsics_error[i])
            + [draws.tilt_deg[i, 0], draws.tilt_deg[i, 1], tilt[i], draws.distance[i]]
            + [task.base.faults.latency_frames, task.base.faults.drop_rate]
        )
        reason = str(out.reason[i])
        rows.append(
            [str(int(draws.run[i])), task.features, task.law, task.route]
            + [_fmt(v) for v in vals]
            + [task.spec.sensing, str(int(draws.seed[i]))]
            + ([] if draws.distortion_error is None else [_fmt(v) for v in draws.distortion_error[i]])
            + [reason, str(int(reason == "converged"))]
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
    dt = time.perf_counter() - t0
    return ChunkResult(task.key, task.features, task.law, task.route, task.start, task.stop, rows, dt)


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
    """Every chunk of the campaign (ConfigError past MAX_CHUNKS, before the list is built)."""
    n = sum(-(-spec.runs // chunk_size[route]) for route in routes.values())
    if n > MAX_CHUNKS:
        raise ConfigError(
            f"chunk-size: {spec.runs} runs x {len(routes)} feature set x law in chunks of "
            f"{', '.join(f'{chunk_size[r]} ({r})' for r in sorted(set(routes.values())))} make {n} chunks; at most "
            f"{MAX_CHUNKS} (each is a Dask task and two files): give a larger --chunk-size"
        )
    tasks = []
    for (f, law), route in routes.items():
        size = chunk_size[route]
        for a in range(0, spec.runs, size):
            tasks.append(ChunkTask(spec, base, f, law, route, a, min(spec.runs, a + size)))
    return tasks


def scenario_from_state(state: dict) -> Scenario:
    """The base Scenario stored in campaign.json (Drake YAML, so every nested dataclass comes back)."""
    return yaml_load_typed(schema=Scenario, data=state["base_scenario_yaml"])


def load_state(out: Path | str) -> dict:
    """campaign.json of ``out``, checked: ConfigError (one line) if it is missing, unreadable or edited.

    Returns the stored dict with ``spec`` (CampaignSpec), ``base`` (Scenario) and ``campaign_sha256`` set."""
    path = Path(out) / "campaign.json"
    if not path.is_file():
        raise ConfigError(f"resume: {out} holds no campaign.json to resume")
    refuse = f"resume: {path} is not a readable campaign file"
    try:
        state = json.loads(path.read_bytes())
        stored = state["spec"]
        spec = CampaignSpec(**stored)
        spec.validate()
        base = scenario_from_state(state)
        chunk = {r: int(state["chunk_size"][r]) for r in DEFAULT_CHUNK}
    except ConfigError as exc:
        raise ConfigError(f"{refuse} ({str(exc)[:120]}); it was left as it is") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"{refuse} ({exc.msg} at line {exc.lineno} column {exc.colno}); it was left as it is"
        ) from None
    except Exception as exc:  # a missing key, a field of the wrong type, Drake's YAML parser
        raise ConfigError(f"{refuse} ({type(exc).__name__}: {str(exc)[:100]}); it was left as it is") from None
    if not all(isinstance(v, int) and 1 <= v <= MAX_CHUNK_SIZE for v in state["chunk_size"].values()):
        raise ConfigError(f"{refuse} (chunk_size {state['chunk_size']}); it was left as it is")
    h = campaign_hash(stored, state["base_scenario_yaml"])
    if "campaign_sha256" in state and state["campaign_sha256"] != h:
        raise ConfigError(f"{refuse} (its campaign_sha256 does not match its content: edited); it was left as it is")
    return dict(state, spec=spec, base=base, chunk_size=chunk, campaign_sha256=h)


def stored_spec(out: Path | str) -> CampaignSpec:
    """The CampaignSpec stored in ``out/campaign.json`` (ConfigError if there is none or it is unreadable)."""
    return load_state(out)["spec"]


def _prepare_out(out: Path, spec: CampaignSpec, base: Scenario, routes: dict, resume: bool) -> dict:
    """Check ``out``'s campaign.json (resume) or write it (new); returns {chunk_size, campaign_sha256}."""
    state_path = out / "campaign.json"
    if state_path.exists():
        if not resume:
            raise ConfigError(
                f"out: {out} already holds a campaign; add --resume to continue it or choose another --out"
            )
        state = load_state(out)
        stored = state["spec"].identity()
        diff = sorted(k for k, v in spec.identity().items() if stored.get(k) != json.loads(json.dumps(v)))
        if diff:
            raise ConfigError(
                f"resume: the campaign in {out} differs in {', '.join(diff)}; resume it with the same fields "
                "(or with --resume --out DIR alone)"
            )
        if state["base_scenario_yaml"] != yaml_dump_typed(base):
            raise ConfigError(f"resume: the scenario {spec.scenario} has changed since the campaign in {out} started")
        if spec.chunk_size and any(spec.chunk_size != state["chunk_size"][r] for r in set(routes.values())):
            raise ConfigError(
                f"chunk-size: the campaign in {out} has chunks of {state['chunk_size']} runs and keeps them when "
                "resumed; leave --chunk-size out"
            )
        if (out / "chunks").exists() and not (out / "chunks").is_dir():
            raise ConfigError(f"resume: {out / 'chunks'} is not a directory; move it away to resume")
        (out / "chunks").mkdir(exist_ok=True)  # deleted: every chunk is run again
        return state
    if resume and any(p.name != "campaign.lock" for p in out.iterdir()):
        raise ConfigError(f"resume: {out} holds no campaign.json to resume")
    chunk = {r: (spec.chunk_size or DEFAULT_CHUNK[r]) for r in DEFAULT_CHUNK}
    (out / "chunks").mkdir(exist_ok=True)
    identity, base_yaml = spec.identity(), yaml_dump_typed(base)
    state = {
        "format": 2,
        "spec": identity,
        "base_scenario_yaml": base_yaml,
        "routes": {f"{f}/{law}": r for (f, law), r in routes.items()},
        "chunk_size": chunk,
        "campaign_sha256": campaign_hash(json.loads(json.dumps(identity)), base_yaml),
    }
    atomic_write_bytes(state_path, (json.dumps(state, indent=1) + "\n").encode())
    return state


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


def _open_executor(spec: CampaignSpec, client) -> tuple:
    """(client, cluster, info) for the campaign: ``client`` (its scheduler), a LocalCluster, or none."""
    if client is not None:
        info = client.scheduler_info()
        workers = info.get("workers", {})
        threads = sum(int(w.get("nthreads", 1)) for w in workers.values())
        return client, None, {"executor": "scheduler", "scheduler": spec.scheduler, "workers": len(workers),
                              "threads": threads}  # fmt: skip
    if spec.workers == 0:
        return None, None, {"executor": "in-process", "workers": 0}
    n = spec.workers or available_cores()
    client, cluster = local_client(n)
    return client, cluster, {"executor": "LocalCluster", "workers": n}


def _execute(tasks: list[ChunkTask], spec: CampaignSpec, on_result, client=None, bar=None) -> dict:
    """Run the tasks in this process (workers = 0), on a LocalCluster or on ``client`` (``spec.scheduler``);
    ``client`` is closed at the end. ``bar``: (total, initial, True) of the progress bar, or None."""
    if not tasks:
        quiet_close(client)
        return {"executor": "none"}
    cluster = None
    try:
        client, cluster, info = _open_executor(spec, client)
        with _progress_bar(*bar) if bar else _NoBar() as b:

            def counted(res: ChunkResult) -> None:
                on_result(res)
                b.update(len(res.rows))

            if client is None:
                for t in tasks:
                    counted(run_chunk(t))
            else:
                run_tasks(client, run_chunk, tasks, counted)
    finally:
        quiet_close(client, cluster)
    return info


def read_rows(path: Path) -> list[dict]:
    """runs.csv (or a chunk file) as a list of dicts of strings."""
    return list(csv.DictReader(io.StringIO(read_text_input(path, str(path.name)), newline="")))


def _fields(task: ChunkTask, h: str) -> dict:
    return {"features": task.features, "law": task.law, "route": task.route, "start": task.start,
            "stop": task.stop, "campaign_sha256": h}  # fmt: skip


def scan_chunks(out: Path, plan: list[ChunkTask], h: str, sensing: str, warn=None) -> tuple[dict, list]:
    """({key: (rows, meta)} of the chunks that verify, [tasks to run]); ``warn(line)`` once per chunk that does
    not verify (it is run again) and per stray chunk outside the plan (ignored)."""
    chunks = out / "chunks"
    good, todo = {}, []
    for t in plan:
        cols = spec_columns(t.spec, t.base.cross.n_lasers)
        rows, meta, why = verify_chunk(chunks, t.key, _fields(t, h), sensing, cols)
        if rows is not None:
            good[t.key] = (rows, meta)
            continue
        todo.append(t)
        if why and warn is not None:
            warn(f"campaign: chunk {t.key} (runs {t.start}-{t.stop - 1}): {why}; it is run again")
    stray = sorted({Path(n).stem for n in stray_files(chunks, {t.key for t in plan})})
    for stem in stray if warn is not None else []:
        warn(f"campaign: chunks/{stem}.* is not a chunk of this campaign; ignored")
    return good, todo


def _unchanged(chunks: Path, key: str, meta: dict) -> bool:
    """True if the chunk verified by the scan still has its bytes (both files; checksums only)."""
    try:
        data = (chunks / f"{key}.csv").read_bytes()
        return sha256(data) == meta["csv_sha256"] and json.loads((chunks / f"{key}.json").read_bytes()) == meta
    except (OSError, ValueError):
        return False


def _assemble(out: Path, spec: CampaignSpec, plan: list[ChunkTask], h: str, known: dict) -> tuple[list, list]:
    """(rows, metas) of every chunk (``known``: those the scan verified, checked again by their checksums, the
    others verified in full); runs.csv written atomically, sorted by run, then features and law in the
    campaign's order. ConfigError (runs.csv untouched) if a chunk does not verify."""
    chunks = out / "chunks"
    rows: list[dict] = []
    metas: list[dict] = []
    for t in plan:
        got = known.get(t.key)
        if got is None or not _unchanged(chunks, t.key, got[1]):
            cols = spec_columns(spec, t.base.cross.n_lasers)
            r, m, why = verify_chunk(chunks, t.key, _fields(t, h), spec.sensing, cols)
            if r is None or m is None:
                raise ConfigError(
                    f"campaign: chunk {t.key} of {out} does not verify after the run ({why or 'missing'}); "
                    "runs.csv was left as it is; run --resume again"
                )
            got = (r, m)
        rows.extend(got[0])
        metas.append(got[1])
    order_f = {f: i for i, f in enumerate(spec.features)}
    order_l = {law: i for i, law in enumerate(spec.laws)}
    rows.sort(key=lambda r: (int(r["run"]), order_f[r["features"]], order_l[r["law"]]))
    buf = io.StringIO()
    lasers = plan[0].base.cross.n_lasers if plan else 4
    w = csv.DictWriter(buf, fieldnames=spec_columns(spec, lasers), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_bytes(out / "runs.csv", buf.getvalue().encode())
    return rows, metas


def summarize(
    rows: list[dict], spec: CampaignSpec, out: Path, routes: dict, wall_s: float, info: dict, metas: list[dict]
) -> dict:
    """summary.json: per feature set x law the count, success rate (Wilson 95 %), reasons, median ratio, times."""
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
    atomic_write_bytes(out / "summary.json", (json.dumps(summary, indent=1, allow_nan=False) + "\n").encode())
    return summary


class CampaignInterrupted(KeyboardInterrupt):
    """Ctrl-C during a campaign: ``verified`` of ``total`` chunks are on disk and verify."""

    def __init__(self, out: Path, verified: int, total: int):
        super().__init__(f"{verified} of {total} chunks are verified in {out}")
        self.out, self.verified, self.total = out, verified, total


def _warn(line: str) -> None:
    print(line, file=sys.stderr)


def _make_dir(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise ConfigError(f"out: {out} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"out: cannot create {out}: {exc.strerror}") from None


def run_campaign(
    spec: CampaignSpec,
    out: Path | str,
    resume: bool = False,
    progress: bool = True,
    on_chunk=None,
    figures: bool = True,
    dpi: int = 80,
    warn=_warn,
) -> dict:
    """Run (or resume) ``spec`` into ``out``; returns summary.json's content.

    ``on_chunk(result)`` runs after each chunk is written (tests use it to interrupt a campaign);
    ``figures``: draw the PNGs (at ``dpi``); ``warn(line)``: each chunk that does not verify on resume and each
    stray chunk (default: a line on stderr). Raises ConfigError on bad input, before any run, and
    CampaignInterrupted (a KeyboardInterrupt) on Ctrl-C, the chunks written so far kept.
    """
    t0 = time.perf_counter()
    spec.validate()
    out = Path(out)
    base = spec.base_scenario()
    routes = choose_routes(spec, base)
    plan_tasks(spec, base, routes, {r: (spec.chunk_size or DEFAULT_CHUNK[r]) for r in DEFAULT_CHUNK})  # the limit
    client = connect(spec.scheduler) if spec.scheduler is not None else None  # fail fast, before any file
    try:
        _make_dir(out)
        with campaign_lock(out):
            state = _prepare_out(out, spec, base, routes, resume)
            plan = plan_tasks(spec, base, routes, state["chunk_size"])
            h = state["campaign_sha256"]
            known, tasks = scan_chunks(out, plan, h, spec.sensing, warn)
            how, client = (client, progress, on_chunk), None  # _execute closes it
            info = _run_tasks(out, spec, plan, tasks, h, how)
            rows, metas = _assemble(out, spec, plan, h, known)
            summary = summarize(rows, spec, out, routes, time.perf_counter() - t0, info, metas)
    finally:
        quiet_close(client)
    if figures:
        from .figures import plot_campaign

        plot_campaign(rows, spec, out, dpi=dpi)
    return summary


def _run_tasks(out: Path, spec: CampaignSpec, plan: list, tasks: list, h: str, how: tuple) -> dict:
    """Run ``tasks`` and write each chunk as it returns; returns the execution info (CampaignInterrupted on
    Ctrl-C)."""
    client, progress, on_chunk = how
    written = [0]

    def on_result(res: ChunkResult) -> None:
        fields = {"features": res.features, "law": res.law, "route": res.route, "start": res.start,
                  "stop": res.stop, "campaign_sha256": h}  # fmt: skip
        cols = spec_columns(spec, plan[0].base.cross.n_lasers)
        write_chunk(out / "chunks", res.key, fields, res.rows, res.compute_s, cols)
        written[0] += 1
        if on_chunk is not None:
            on_chunk(res)

    total = spec.runs * len({(t.features, t.law) for t in plan})
    bar = (total, total - sum(t.stop - t.start for t in tasks), True) if progress else None
    try:
        return _execute(tasks, spec, on_result, client, bar)
    except KeyboardInterrupt:
        raise CampaignInterrupted(out, len(plan) - len(tasks) + written[0], len(plan)) from None
