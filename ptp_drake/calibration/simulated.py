"""Calibration observations made in simulation: the scenario's true sensor seen on planes at N poses.

``analytic`` sensing computes each spot's pixel from the geometry (ray-plane intersection, projection, Gaussian
pixel noise; spots outside the image dropped when the scenario enforces image bounds); ``rendered`` sensing detects
the spots in images rendered by Drake (calibration/rendered.py; ``noise_px`` is then added to the detected
centroids, on top of the image noise). The plane of each view comes from the camera pose (the robot's
kinematics). The observations are then calibrated like any OBS.csv.
"""

import dataclasses as dc
from pathlib import Path

import numpy as np

from ..choices import PLANE_SOURCES, SENSING, SENSOR_PARAMETRISATIONS, check_choice
from ..config import Scenario
from ..config.sensor import cross_sensor_file, save_sensor_file
from ..errors import ConfigError
from ..outputs import atomic_write_json
from ..sensor import Sensor, line_errors
from ..validation import check_seed
from .fit import MAX_LINE_SE_M, OUTLIER_SIGMA, CalibrationResult, calibrate
from .observations import (
    MAX_OBSERVATION_ROWS,
    MAX_RENDERED_VIEWS,
    Observations,
    ViewPlan,
    observations_from_geometry,
    write_observations,
)


@dc.dataclass
class SimulatedCalibration:
    """Observations, the calibration and its errors against the scenario's true sensor."""

    observations: Observations
    result: CalibrationResult
    truth: Sensor
    #: Per laser: distance (m) of the estimated and true lines on the plane Z_C = Z*, angle (rad) between them.
    position_error_m: np.ndarray
    direction_error_rad: np.ndarray
    #: Views or spots the rendered route dropped, and why.
    notes: list[str] = dc.field(default_factory=list)

    def to_json(self) -> dict:
        """The calibration's JSON plus the errors against the truth (mm at Z*, deg)."""
        out = self.result.to_json()
        out["truth_errors"] = {
            "position_mm_at_depth": [float(v) * 1e3 for v in self.position_error_m],
            "direction_deg": [float(np.degrees(v)) for v in self.direction_error_rad],
        }
        out["notes"] = list(self.notes)
        return out


def simulated_observations(
    scenario: Scenario, plan: ViewPlan, noise_px: float, seed: int, sensing: str = "analytic", plane: str = "kinematics"
) -> tuple[Observations, list[str]]:
    """Observations of the scenario's true sensor on the planes of ``plan`` (seeded) and notes on dropped views;
    ``plane`` (rendered only): the view planes from the camera pose or from a rendered target
    (rendered.rendered_observations)."""
    check_choice(sensing, SENSING, "sensing")
    check_choice(plane, PLANE_SOURCES, "plane")
    if plane == "target" and sensing != "rendered":
        raise ConfigError("plane: a calibration target is found in rendered images; use --sensing rendered")
    plan.validate()
    n_lasers = scenario.cross.n_lasers
    if plan.n_views * n_lasers > MAX_OBSERVATION_ROWS:
        raise ConfigError(
            f"views: at most {MAX_OBSERVATION_ROWS // n_lasers} views of {n_lasers} lasers ({MAX_OBSERVATION_ROWS:,} "
            f"rows), got {plan.n_views}"
        )
    if sensing == "rendered" and plan.n_views > MAX_RENDERED_VIEWS:
        raise ConfigError(f"views: at most {MAX_RENDERED_VIEWS} rendered views, got {plan.n_views}")
    check_seed(seed, "seed")
    if not (np.isfinite(noise_px) and noise_px >= 0):
        raise ConfigError(f"noise: pixel noise must be >= 0 px, got {noise_px}")
    rng = np.random.default_rng(seed)
    n, d = plan.planes(rng)
    truth = Sensor.from_scenario(scenario, "true")
    if sensing == "analytic":
        obs = observations_from_geometry(
            truth.p_CO, truth.u_C, scenario.intrinsics, n, d, noise_px, rng, scenario.image_bounds
        )
        return obs, []
    from .rendered import rendered_observations

    sc = dc.replace(scenario, seed=int(seed))
    return rendered_observations(sc, n, d, noise_px, rng, plane)


def simulate_calibration(
    scenario: Scenario,
    plan: ViewPlan,
    noise_px: float,
    seed: int,
    model: str = "cross",
    sensing: str = "analytic",
    out_dir: Path | None = None,
    outlier_sigma: float = OUTLIER_SIGMA,
    plane: str = "kinematics",
    max_line_se_m: float = MAX_LINE_SE_M,
) -> SimulatedCalibration:
    """Observe, calibrate and compare with the truth; with ``out_dir`` write OBS.csv, sensor.yaml (the estimate),
    true_sensor.yaml and calibration.json."""
    check_choice(model, SENSOR_PARAMETRISATIONS, "model")
    scenario.validate()
    obs, notes = simulated_observations(scenario, plan, noise_px, seed, sensing, plane)
    result = calibrate(
        obs,
        scenario.estimated_intrinsics(),
        model,
        float(scenario.cross.translation[2]),
        outlier_sigma,
        scenario.image_bounds,
        scenario.depth,
        max_line_se_m,
        layout=scenario.cross.layout,
        baseline=scenario.cross.baseline,
    )
    truth = Sensor.from_scenario(scenario, "true")
    ep, ea = line_errors(result.sensor(), truth, scenario.depth)
    sim = SimulatedCalibration(obs, result, truth, ep, ea, notes)
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        write_observations(obs, out_dir / "OBS.csv")
        save_sensor_file(result.sensor_file(), out_dir / "sensor.yaml")
        save_sensor_file(cross_sensor_file(scenario.cross, scenario.intrinsics), out_dir / "true_sensor.yaml")
        atomic_write_json(out_dir / "calibration.json", sim.to_json())
    return sim
