"""The Drake route: each run as a Drake Simulator of the servo diagram (simulate.run_servo), any feature set."""

from __future__ import annotations

import numpy as np

from ..config import Scenario
from ..config.run import RunConfig
from ..errors import ConfigError, ServoTermination
from ..servo import MakeServoDiagram
from ..simulate import SimulationResult, run_servo
from .batched import INVALID_GOAL, BatchOutcome
from .spec import Draws

#: ConfigErrors of a drawn sensor that has no valid goal (make_sensor_model's desired image, the drawn
#: cross rotation or intrinsic errors out of range): the row ends with ``invalid_goal``; any other is raised.
INVALID_GOAL_ERRORS = ("depth/cross: no valid desired image", "cross.rpy_deg:", "intrinsics_error:")


def row_run(base: Scenario, features: str, law: str, draws: Draws, i: int, sensing: str = "analytic") -> RunConfig:
    """The RunConfig of row ``i`` of ``draws``: its drawn scenario, the feature set, the law and the sensing (the
    run ``campaign --replay --out`` writes as run.yaml; not validated)."""
    return RunConfig(scenario=draws.scenario(base, i), features=features, law=law, sensing=sensing)


def simulate_row(
    base: Scenario, features: str, law: str, draws: Draws, i: int, sensing: str = "analytic"
) -> SimulationResult | tuple[str, str]:
    """Row ``i`` of ``draws`` (:func:`row_run`) through MakeServoDiagram + run_servo (logs at the control period).

    Returns the SimulationResult, or (reason, message) when the run cannot start: ``invalid_goal`` (no valid
    desired image for the drawn sensor) or the ServoTermination of the first image / of s*.
    """
    run = row_run(base, features, law, draws, i, sensing)
    try:
        sd = MakeServoDiagram(run)
    except ServoTermination as exc:
        return exc.reason, exc.detail
    except ConfigError as exc:
        if str(exc).startswith(INVALID_GOAL_ERRORS):  # a drawn sensor without a valid goal
            return INVALID_GOAL, str(exc)
        raise
    res = run_servo(sd)
    if res.reason == "interrupted":  # run_servo turns Ctrl-C into an end reason; a campaign stops instead
        raise KeyboardInterrupt
    return res


def outcome_of(res: SimulationResult | tuple[str, str]) -> tuple[str, float, float, int]:
    """(reason, t_end, ||e(T)|| / ||e(0)|| (NaN without a sample), rows) of a simulate_row result."""
    if isinstance(res, tuple):
        return res[0], 0.0, float("nan"), 0
    if len(res.e) == 0:
        return res.reason, 0.0, float("nan"), 0
    e0, ef = float(np.linalg.norm(res.e[0])), float(np.linalg.norm(res.e[-1]))
    return res.reason, float(res.t[-1]), ef / e0 if e0 > 0 else 0.0, len(res.e)


def simulate_drake(base: Scenario, features: str, law: str, draws: Draws, sensing: str = "analytic") -> BatchOutcome:
    """Every row of ``draws`` with the Drake route (``sensing``: analytic or rendered frames)."""
    out = [outcome_of(simulate_row(base, features, law, draws, i, sensing)) for i in range(len(draws))]
    return BatchOutcome(
        np.array([o[0] for o in out], dtype=str),
        np.array([o[1] for o in out], float),
        np.array([o[2] for o in out], float),
        np.array([o[3] for o in out], int),
    )
