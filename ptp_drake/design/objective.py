"""One evaluation of the layout designer: a layout's batched campaign over the tolerance box (and its stability
margins), with the same unit draws for every layout (common random numbers), so the comparison is fair and the
objective a deterministic function of the layout.

* ``success``: the fraction of converged runs of campaign.batched.simulate_batch over the box (runs from
  SeedSequence([seed, run]), campaign.spec.draw_runs with the box), maximised;
* ``margin``: the worst over the same draws of the local stability margin min Re(sigma) of M(e*)
  (stability.batch.direct_sigma_batch: the closed loop e' = -lambda M e is locally stable iff every eigenvalue
  has a positive real part; a sample without a valid goal counts as -1), maximised;
* ``accuracy``: the 95th percentile of the final depth error |D - Z*| (mm) of the runs (a run that does not reach
  the end of its duration counts as FAILED_ERROR_MM), minimised.

The search minimises :attr:`Evaluation.objective` (the negated success or margin, the accuracy as is).
"""

from __future__ import annotations

import dataclasses as dc
import math
import time

import numpy as np

from ..campaign.batched import batched_supports, simulate_batch
from ..campaign.spec import draw_runs
from ..errors import ConfigError
from ..features import make_feature_set
from ..stability.batch import direct_sigma_batch
from .tolerances import Tolerances, layout_scenario

#: Final depth error (mm) given to a run that ends before its duration in the ``accuracy`` objective.
FAILED_ERROR_MM = 1000.0
#: Margin given to a sample whose goal is invalid or whose loop cannot be evaluated.
INVALID_MARGIN = -1.0


@dc.dataclass
class Evaluation:
    """The numbers of one layout: ``objective`` (minimised) and what it is made of."""

    params: dict
    objective: float
    success_rate: float
    converged: int
    runs: int
    margin: float
    accuracy_mm: float
    reasons: dict
    n_lasers: int
    baseline: float
    compute_s: float
    #: Why the layout could not be evaluated ("" when it was): a refusal of the feature set or of the route.
    refused: str = ""

    def to_json(self) -> dict:
        """A JSON-ready dict (a number not computed, NaN, as None)."""
        return {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in dc.asdict(self).items()}


def _span(params: dict) -> float:
    """The layout's largest semi-axis (m): the 'baseline' the figures plot."""
    return float(params["radius"] * max(1.0, params["aspect"]))


def _margin(tol: Tolerances, sc, features: str, draws) -> np.ndarray:
    """min Re(sigma) of M(e*) for each draw (INVALID_MARGIN where the goal or the loop is invalid)."""
    res = direct_sigma_batch(
        features,
        draws.translation,
        draws.rpy_deg,
        draws.intrinsics_error,
        depth=sc.depth,
        baseline=sc.cross.baseline,
        law=tol.law,
        direction_errors_deg=draws.direction_deg,
        layout=sc.cross.layout,
    )
    m = np.min(res.sigma.real, axis=1)
    return np.where(np.isfinite(m), m, INVALID_MARGIN)


def check_layout(features: str, sc) -> None:
    """ConfigError when the feature set cannot run the scenario's lasers (FeatureSet.check_layout where the set has
    it; otherwise the set knows four lasers only)."""
    fs = make_feature_set(features)
    check = getattr(fs, "check_layout", None)
    if check is not None:
        check(sc.cross)
    elif sc.cross.n_lasers != 4:
        raise ConfigError(f"features {features}: works with four lasers only; this layout has {sc.cross.n_lasers}")


def _refused(params: dict, objective: str, why: str, t0: float) -> Evaluation:
    """The worst value of ``objective`` for a layout that cannot run, with the reason."""
    worst = {"success": 0.0, "margin": -INVALID_MARGIN, "accuracy": FAILED_ERROR_MM}[objective]
    n = params["n_lasers"] + int(params["central"])
    dt = time.perf_counter() - t0
    return Evaluation(params, worst, 0.0, 0, 0, INVALID_MARGIN, FAILED_ERROR_MM, {}, n, _span(params), dt, why)


def evaluate_layout(tol: Tolerances, params: dict, objective: str) -> Evaluation:
    """The batched campaign (and, for ``margin``, the stability margins) of the layout ``params`` over the box of
    ``tol``; a layout the feature set or the batched route refuses gets the worst value with the reason."""
    t0 = time.perf_counter()
    base = tol.base_scenario()
    outcomes, margins = [], []
    start = 0
    try:
        for spec, (surface, n) in zip(tol.campaign_specs(base), tol.surfaces(base)):
            sc = layout_scenario(base, params, surface).validate()
            check_layout(tol.features, sc)
            ok, why = batched_supports(tol.features, tol.law, sc)
            if not ok:
                raise ConfigError(f"batched route: {why}")
            draws = draw_runs(spec, range(start, start + n), sc)
            start += n
            outcomes.append(simulate_batch(sc, tol.features, tol.law, draws))
            if objective == "margin":
                margins.append(_margin(tol, sc, tol.features, draws))
    except ConfigError as exc:
        return _refused(params, objective, str(exc), t0)
    reasons = np.concatenate([o.reason for o in outcomes])
    err = np.concatenate([np.abs(np.asarray(o.final_distance, float) - base.depth) for o in outcomes]) * 1e3
    err = np.where(np.isfinite(err), err, FAILED_ERROR_MM)
    k, n_runs = int(np.sum(reasons == "converged")), len(reasons)
    margin = float(np.min(np.concatenate(margins))) if margins else math.nan
    accuracy = float(np.percentile(err, 95))
    value = {"success": -k / n_runs, "margin": -margin, "accuracy": accuracy}[objective]
    names, counts = np.unique(reasons, return_counts=True)
    return Evaluation(
        params=params,
        objective=float(value),
        success_rate=k / n_runs,
        converged=k,
        runs=n_runs,
        margin=margin,
        accuracy_mm=accuracy,
        reasons={str(a): int(b) for a, b in zip(names, counts)},
        n_lasers=params["n_lasers"] + int(params["central"]),
        baseline=_span(params),
        compute_s=time.perf_counter() - t0,
    )
