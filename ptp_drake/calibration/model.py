"""The sensor model: intrinsics and each laser's line in the camera frame.

The file on disk is :class:`ptp_drake.config.sensor.SensorFile`;
:class:`LaserModel` is what the sensor side of the loop consumes: estimated intrinsics and the laser rays
  p_CO, u_C (4x3 each) in the camera frame, with the desired image of eq. 206-style ray-plane intersection and
  the model-based plane estimate (triangulation of the four spots, replacing eq. 52 when a model is given).
"""

import dataclasses as dc
import math
from pathlib import Path

import numpy as np

from ..choices import check_choice
from ..config import Intrinsics, LaserCross, Scenario
from ..config.run import RunConfig
from ..config.sensor import LaserLine, SensorFile, lines_from_rays, load_sensor_file
from ..errors import ConfigError, ServoTermination
from ..geometry import intersect_plane, normalized_points, reference_points_X0
from ..scalar import is_symbolic, scalar_value, solve

#: Which model a scenario gives: its ideal cross (what a user assumes before calibrating) or its true sensor.
SCENARIO_MODELS = ("nominal", "true")


def sensor_of_run(run: RunConfig) -> "LaserModel | None":
    """The estimated sensor model of a validated run: None (the paper's ideal model), the scenario's ``nominal``
    or ``true`` sensor, or the run's ``sensor_file`` (named after the file it was read from)."""
    if run.sensor_file is not None:
        model = LaserModel.from_file(run.sensor_file)
        model.name = run.sensor
        return model
    return resolve_sensor(run.sensor or None, run.scenario)


def resolve_sensor(spec: str | None, scenario: Scenario) -> "LaserModel | None":
    """``--sensor``: None (the paper's ideal model), ``nominal`` or ``true`` (from the scenario) or a YAML file."""
    if spec is None:
        return None
    if spec in SCENARIO_MODELS:
        return LaserModel.from_scenario(scenario, spec)
    if Path(spec).suffix not in (".yaml", ".yml"):
        raise ConfigError(f"sensor: {spec!r} is neither {' nor '.join(SCENARIO_MODELS)} nor a .yaml sensor file")
    model = LaserModel.from_file(load_sensor_file(spec))
    model.name = str(spec)
    return model


@dc.dataclass
class LaserModel:
    """The estimated sensor the loop's sensor side uses: intrinsics and laser rays p_CO, u_C in the camera frame.

    ``baseline`` is the L of the ideal model (Table 1) used by the interaction matrices; None: half the mean
    distance between opposite lasers at Z_C = 0 (:meth:`ideal_baseline`).
    """

    intrinsics: Intrinsics
    p_CO: np.ndarray
    u_C: np.ndarray
    baseline: float | None = None
    name: str = ""

    def __post_init__(self):
        self.p_CO = np.asarray(self.p_CO, float).reshape(4, 3)
        u = np.asarray(self.u_C, float).reshape(4, 3)
        self.u_C = u / np.linalg.norm(u, axis=1, keepdims=True)

    @classmethod
    def from_file(cls, sensor: SensorFile) -> "LaserModel":
        """The model of a sensor file (its four lines and intrinsics)."""
        sensor.validate()
        p_CO, u_C = sensor.rays()
        L = sensor.cross.baseline if sensor.model == "cross" and sensor.cross is not None else None
        return cls(sensor.intrinsics, p_CO, u_C, baseline=L, name=f"file ({sensor.model})")

    @classmethod
    def from_cross(cls, cross: LaserCross, intrinsics: Intrinsics, name: str = "") -> "LaserModel":
        """The model of a laser cross (eqs. 202-203)."""
        p_CO, u_C = cross.rays_C()
        return cls(intrinsics, p_CO, u_C, cross.baseline, name)

    @classmethod
    def from_scenario(cls, scenario: Scenario, which: str) -> "LaserModel":
        """``nominal``: the ideal cross of baseline L with the estimated intrinsics; ``true``: the scenario's sensor."""
        check_choice(which, SCENARIO_MODELS, "sensor")
        if which == "nominal":
            return cls.from_cross(LaserCross(baseline=scenario.cross.baseline), scenario.estimated_intrinsics(), which)
        return cls.from_cross(scenario.cross, scenario.intrinsics, which)

    def ideal_baseline(self) -> float:
        """L of the ideal model: ``baseline`` or half the mean distance of lasers 1-3 and 2-4 on Z_C = 0."""
        if self.baseline is not None:
            return float(self.baseline)
        X0 = reference_points_X0(self.p_CO, self.u_C)
        return 0.25 * float(np.linalg.norm(X0[0] - X0[2]) + np.linalg.norm(X0[1] - X0[3]))

    def spots(self, n_C: np.ndarray, D) -> np.ndarray:
        """Spots p_CS (4x3) of the model's lasers on the plane n.X + D = 0 (eq. 20)."""
        return intersect_plane(n_C, D, self.p_CO, self.u_C)

    def desired_points(self, Z_star: float) -> np.ndarray:
        """Normalized desired image x* (4x2) predicted by the model at the plane Z = Z* (no image needed)."""
        return normalized_points(self.spots(np.array([0.0, 0.0, 1.0]), -float(Z_star)))

    def triangulate(self, x: np.ndarray) -> np.ndarray:
        """Spots p_CS (4x3) on the laser lines closest to the pixel rays (x, y, 1) of normalized points x (4x2).

        For each laser the point p + mu u minimizing its distance to the ray t (x, y, 1):
        mu = ((r.u)(r.p) - (r.r)(u.p)) / ((r.r) - (r.u)^2), u unit. Float or AutoDiffXd x.
        """
        x = np.asarray(x).reshape(4, 2)
        r = np.column_stack([x[:, 0], x[:, 1], 1.0 + 0.0 * x[:, 0]])
        p, u = self.p_CO, self.u_C
        rr, ru = np.sum(r * r, axis=1), np.sum(r * u, axis=1)
        rp, up = np.sum(r * p, axis=1), np.sum(u * p, axis=1)
        den = rr - ru * ru
        for i in range(4):
            if scalar_value(den[i]) <= 1e-12 * scalar_value(rr[i]):
                raise ServoTermination("singular_features", f"laser {i + 1} is parallel to its pixel ray")
        mu = (ru * rp - rr * up) / den
        return p + mu[:, None] * u

    def fit_plane(self, x: np.ndarray) -> np.ndarray:
        """xi = (alpha, beta, gamma, u_xz, u_yz) like eq. 52, from the model: the plane Z = gamma + beta Y + alpha X
        (eq. 41) fitted by least squares to the triangulated spots; (u_xz, u_yz) the model's mean direction."""
        P = self.triangulate(x)
        M = np.column_stack([P[:, 0], P[:, 1], 1.0 + 0.0 * P[:, 2]])
        MtM, Mtz = M.T @ M, M.T @ P[:, 2]
        abg = solve(MtM, Mtz) if is_symbolic(P) else np.linalg.solve(MtM, Mtz)
        if not (scalar_value(abg[2]) > 0.0 and math.isfinite(scalar_value(abg[2]))):
            raise ServoTermination("singular_features", f"model plane estimate has gamma = {scalar_value(abg[2]):.3g}")
        u = self.u_C.mean(axis=0)
        return np.array([abg[0], abg[1], abg[2], u[0] / u[2] + 0.0 * abg[0], u[1] / u[2] + 0.0 * abg[0]])

    def lines(self) -> list[LaserLine]:
        """The four lines (point on Z_C = 0, unit direction with Z > 0)."""
        return lines_from_rays(self.p_CO, self.u_C)


def line_errors(model: LaserModel, truth: LaserModel, Z: float) -> tuple[np.ndarray, np.ndarray]:
    """Per laser: distance (m) between the two lines' points on the plane Z_C = Z, and angle (rad) between them."""
    pa = model.p_CO + ((Z - model.p_CO[:, 2]) / model.u_C[:, 2])[:, None] * model.u_C
    pb = truth.p_CO + ((Z - truth.p_CO[:, 2]) / truth.u_C[:, 2])[:, None] * truth.u_C
    out_p = np.linalg.norm(pa - pb, axis=1)
    out_a = np.arctan2(np.linalg.norm(np.cross(model.u_C, truth.u_C), axis=1), np.sum(model.u_C * truth.u_C, axis=1))
    return out_p, out_a
