"""The search: scipy's differential evolution over the ring family, every evaluation journaled and reused.

* The vector is the searched parameters of :data:`~.tolerances.PARAMETERS` (a bound with low == high is fixed);
  ``integrality`` marks the number of lasers and the central beam; ``polish=False``, ``updating="deferred"``,
  a fixed ``seed`` and ``tol=0`` (the whole budget is used), and the paper's cross (when inside the bounds) as
  ``x0``, so the search starts from it and its result is at least as good.
* ``workers=`` is :class:`JournalMap`: each generation's vectors are looked up in the journal
  (``evaluations.jsonl``: one JSON line per evaluation, the parameters, the identity of the tolerances and
  objective, the numbers), the missing ones evaluated in this process or as Dask tasks (a LocalCluster or a
  scheduler, campaign.executor), each appended to the journal in one ``write`` and fsynced as it returns. A rerun
  on the same directory replays the search from the journal without evaluating anything again.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
from scipy.optimize import differential_evolution

from ..campaign.executor import run_tasks
from .objective import Evaluation, evaluate_layout
from .tolerances import INTEGER_PARAMETERS, Tolerances, cross_params, layout_params

#: The journal of a design directory.
JOURNAL = "evaluations.jsonl"
#: Population members per searched parameter, at most (scipy's ``popsize``), and at least.
POPSIZE = (15, 2)
#: Generations the budget is shared between (the population is the budget / GENERATIONS, within POPSIZE).
GENERATIONS = 5


def param_key(params: dict) -> str:
    """The journal key of a layout: its parameters as JSON (floats written to round-trip)."""
    return json.dumps(params, sort_keys=True)


def read_journal(path: Path, identity: str) -> dict[str, dict]:
    """{param_key: record} of the journal's complete lines for ``identity`` (tolerances hash + objective); a last
    line cut by an interruption, and lines of other tolerances, are skipped."""
    out: dict[str, dict] = {}
    if not path.is_file():
        return out
    for line in path.read_bytes().split(b"\n"):
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        if isinstance(rec, dict) and rec.get("identity") == identity and "params" in rec and "evaluation" in rec:
            out[param_key(rec["params"])] = rec
    return out


def append_record(path: Path, rec: dict) -> None:
    """One journal line, appended in a single ``write`` (O_APPEND) and fsynced."""
    data = (json.dumps(rec, sort_keys=True, allow_nan=True) + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)


def _evaluate_task(task: tuple) -> dict:
    """A Dask task (or an in-process call): ``(tolerances, params, objective)`` -> the evaluation as a dict."""
    tol, params, objective = task
    return evaluate_layout(tol, params, objective).to_json()


class JournalMap:
    """The ``workers=`` map of differential_evolution: journal lookups, then the missing evaluations."""

    def __init__(self, tol: Tolerances, objective: str, journal: Path, client=None, identity: str = ""):
        self.tol, self.objective, self.journal, self.client = tol, objective, journal, client
        self.identity = identity
        self.records = read_journal(journal, identity)
        self.order: list[str] = []  # keys in the order the search asked for them (first time)
        self.new = 0

    def params_of(self, x) -> dict:
        """The layout parameters of the search vector ``x`` (the tolerances' bounds)."""
        return layout_params(x, self.tol.bounds)

    def evaluate(self, params_list: list[dict]) -> None:
        """Evaluate and journal the layouts of ``params_list`` that the journal lacks."""
        todo, seen = [], set()
        for p in params_list:
            k = param_key(p)
            if k not in self.records and k not in seen:
                todo.append(p)
                seen.add(k)

        def done(ev: dict) -> None:
            rec = {"identity": self.identity, "params": ev["params"], "evaluation": ev}
            append_record(self.journal, rec)
            self.records[param_key(ev["params"])] = rec
            self.new += 1

        tasks = [(self.tol, p, self.objective) for p in todo]
        if self.client is None:
            for t in tasks:
                done(_evaluate_task(t))
        elif tasks:
            run_tasks(self.client, _evaluate_task, tasks, done)
        for p in params_list:
            k = param_key(p)
            if k not in self.order:
                self.order.append(k)

    def __call__(self, func, xs) -> list[float]:
        params_list = [self.params_of(x) for x in xs]
        self.evaluate(params_list)
        return [float(self.records[param_key(p)]["evaluation"]["objective"]) for p in params_list]

    def evaluations(self) -> list[dict]:
        """The evaluations of this search, in the order first asked for."""
        return [self.records[k]["evaluation"] for k in self.order]


def search_setup(tol: Tolerances, budget: int) -> dict:
    """The keyword arguments of differential_evolution for ``budget`` evaluations: bounds, integrality, popsize,
    maxiter (generations after the first), x0 (the cross, if inside the bounds). The population is the budget
    shared between GENERATIONS generations (popsize within POPSIZE per parameter), then as many generations as the
    budget holds: popsize x parameters x (maxiter + 1) <= budget from a budget of 2 x parameters on."""
    names = tol.bounds.searched()
    bounds = [tuple(float(v) for v in getattr(tol.bounds, p)) for p in names]
    dim = max(1, len(names))
    popsize = int(min(POPSIZE[0], max(POPSIZE[1], budget // (GENERATIONS * dim))))
    maxiter = max(0, budget // (popsize * dim) - 1)
    cross = cross_params()
    inside = all(getattr(tol.bounds, p)[0] <= cross[p] <= getattr(tol.bounds, p)[1] for p in cross)
    x0 = [float(cross[p]) for p in names] if inside else None
    return {
        "names": names,
        "bounds": bounds,
        "integrality": [p in INTEGER_PARAMETERS for p in names],
        "popsize": popsize,
        "maxiter": maxiter,
        "x0": x0,
    }


def run_search(tol: Tolerances, objective: str, budget: int, journal: Path, client=None) -> JournalMap:
    """Differential evolution over the ring family (module docstring); returns the map with every evaluation."""
    identity = f"{tol.identity()}/{objective}"
    jm = JournalMap(tol, objective, journal, client, identity)
    setup = search_setup(tol, budget)
    if not setup["names"]:  # every parameter fixed: one layout
        jm.evaluate([layout_params([], tol.bounds)])
        return jm
    differential_evolution(
        lambda x: math.nan,  # never called: JournalMap evaluates
        setup["bounds"],
        integrality=setup["integrality"],
        popsize=setup["popsize"],
        maxiter=setup["maxiter"],
        x0=setup["x0"],
        polish=False,
        seed=tol.seed,
        tol=0.0,
        atol=0.0,
        updating="deferred",
        workers=jm,
        init="latinhypercube",
    )
    return jm


def ranked(evaluations: list[dict]) -> list[dict]:
    """The distinct evaluations by objective (ascending: best first), ties in the order they were first asked for."""
    order = sorted(range(len(evaluations)), key=lambda i: (float(evaluations[i]["objective"]), i))
    return [dict(evaluations[i], rank=r + 1) for r, i in enumerate(order)]


def best_params(evaluations: list[dict]) -> dict:
    """The parameters of the best layout (the first of :func:`ranked`)."""
    return ranked(evaluations)[0]["params"]


def as_evaluation(d: dict) -> Evaluation:
    """An Evaluation from its journal dict."""
    return Evaluation(**d)


def objective_array(evaluations: list[dict]) -> np.ndarray:
    """The objectives (minimised) of the evaluations, in order."""
    return np.array([float(e["objective"]) for e in evaluations])
