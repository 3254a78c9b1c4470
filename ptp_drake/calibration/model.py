"""The sensor model: intrinsics and each laser's line in the camera frame.

Two layers:

* :class:`SensorFile`, the YAML file written by ``ptp-drake calibrate`` and read by ``simulate --sensor`` and
  ``stability --sensor`` (``yaml_load_typed`` / ``yaml_dump_typed``). Its ``model`` is ``cross`` (the paper's
  parametrisation: the pose C M_L of a cross of four parallel lasers at distance L from its centre, Appendix B)
  or ``lines`` (four independent lines). Both carry the four ``lines`` (the point where a line crosses the
  camera plane Z_C = 0 and its unit direction with positive Z), which are what the servo loop uses.
* :class:`LaserModel`, what the sensor side of the loop consumes: estimated intrinsics and the laser rays
  p_CO, u_C (4x3 each) in the camera frame, with the desired image of eq. 206-style ray-plane intersection and
  the model-based plane estimate (triangulation of the four spots, replacing eq. 52 when a model is given).
"""

import dataclasses as dc
import math
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from ..choices import SENSOR_PARAMETRISATIONS, check_choice
from ..errors import ConfigError, ServoTermination
from ..geometry import intersect_plane, laser_rays_C, normalized_points, reference_points_X0
from ..scalar import is_symbolic, scalar_value, solve
from ..scenarios import Intrinsics, LaserCross, Scenario

#: Which model a scenario gives: its ideal cross (what a user assumes before calibrating) or its true sensor.
SCENARIO_MODELS = ("nominal", "true")


@dc.dataclass
class LaserLine:
    """One laser's line in the camera frame: ``point`` where it crosses Z_C = 0 (m), unit ``direction``, Z > 0."""

    laser: int = 1
    point: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    direction: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 1.0])


@dc.dataclass
class ParameterEstimate:
    """One estimated parameter, its standard error (from the Jacobian at the solution) and unit."""

    name: str = ""
    value: float = 0.0
    standard_error: float = 0.0
    unit: str = ""


@dc.dataclass
class RejectedObservation:
    """An observation left out of the final fit: its view, laser and reprojection error (px) at the robust fit."""

    view: int = 0
    laser: int = 1
    residual_px: float = 0.0


@dc.dataclass
class CalibrationFit:
    """How a sensor file was estimated (written by ``ptp-drake calibrate``)."""

    rms_px: float = 0.0
    n_views: int = 0
    n_observations: int = 0
    noise_px: float = 0.0
    parameters: list[ParameterEstimate] = dc.field(default_factory=list)
    line_parameters: list[ParameterEstimate] = dc.field(default_factory=list)
    rejected: list[RejectedObservation] = dc.field(default_factory=list)
    note: str = ""


@dc.dataclass
class SensorFile:
    """A sensor model on disk: intrinsics, the model's parameters and the four laser lines (camera frame).

    ``cross`` holds the cross pose and baseline for ``model: cross`` (its ``direction_errors_deg`` stays empty:
    the lasers are parallel); ``lines`` is authoritative for both models.
    """

    model: str = "cross"
    intrinsics: Intrinsics = dc.field(default_factory=Intrinsics)
    cross: LaserCross | None = None
    lines: list[LaserLine] = dc.field(default_factory=list)
    fit: CalibrationFit | None = None

    def validate(self, what: str = "sensor") -> "SensorFile":
        """Check the fields; ConfigError naming the field and its range."""
        check_choice(self.model, SENSOR_PARAMETRISATIONS, f"{what}.model")
        self.intrinsics.validate(f"{what}.intrinsics")
        if self.model == "cross":
            if self.cross is None:
                raise ConfigError(f"{what}.cross: a `cross` model needs the cross pose and baseline")
            self.cross.validate()
            if self.cross.direction_errors_deg:
                raise ConfigError(
                    f"{what}.cross.direction_errors_deg: the cross model has parallel lasers (leave empty)"
                )
        if sorted(line.laser for line in self.lines) != [1, 2, 3, 4]:
            raise ConfigError(f"{what}.lines: needs one line for each laser 1, 2, 3, 4")
        for line in self.lines:
            p, u = np.asarray(line.point, float), np.asarray(line.direction, float)
            if p.shape != (3,) or u.shape != (3,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(u))):
                raise ConfigError(f"{what}.lines[laser {line.laser}]: point and direction take 3 finite numbers")
            if abs(np.linalg.norm(u) - 1.0) > 1e-6 or u[2] <= 0.0:
                raise ConfigError(f"{what}.lines[laser {line.laser}]: direction must be a unit vector with Z > 0")
            if abs(p[2]) > 1e-9:
                raise ConfigError(f"{what}.lines[laser {line.laser}]: point must lie on Z_C = 0, got Z = {p[2]}")
        return self

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """(p_CO, u_C), 4x3 each, in laser order 1-4."""
        by_laser = sorted(self.lines, key=lambda line: line.laser)
        return np.array([line.point for line in by_laser], float), np.array(
            [line.direction for line in by_laser], float
        )

    def laser_model(self) -> "LaserModel":
        """The model the servo loop consumes."""
        self.validate()
        p_CO, u_C = self.rays()
        L = self.cross.baseline if self.model == "cross" and self.cross is not None else None
        return LaserModel(self.intrinsics, p_CO, u_C, baseline=L, name=f"file ({self.model})")


def lines_from_rays(p_CO: np.ndarray, u_C: np.ndarray) -> list[LaserLine]:
    """The four LaserLine of rays (any origins): point on Z_C = 0 (eq. 206), direction normalized with Z > 0."""
    u = np.asarray(u_C, float) / np.linalg.norm(u_C, axis=1, keepdims=True)
    u = u * np.sign(u[:, 2:3])
    X0 = reference_points_X0(np.asarray(p_CO, float), u)
    return [LaserLine(i + 1, [float(v) + 0.0 for v in X0[i]], [float(v) + 0.0 for v in u[i]]) for i in range(4)]


def cross_sensor_file(cross: LaserCross, intrinsics: Intrinsics, fit: CalibrationFit | None = None) -> SensorFile:
    """The SensorFile of a cross (its lines from laser_rays_C, eqs. 202-203)."""
    X_CL = cross.X_CL()
    p_CO, u_C = laser_rays_C(cross.baseline, X_CL.rotation().matrix(), X_CL.translation(), cross.direction_errors())
    model = "cross" if cross.direction_errors() is None else "lines"
    kept = dc.replace(cross) if model == "cross" else None
    return SensorFile(model, dc.replace(intrinsics), kept, lines_from_rays(p_CO, u_C), fit)


def save_sensor_file(sensor: SensorFile, path: Path | str) -> None:
    """Write ``sensor`` as YAML (yaml_dump_typed)."""
    from ..outputs import atomic_write_text

    sensor.validate()
    atomic_write_text(Path(path), yaml_dump_typed(sensor))


def load_sensor_file(path: Path | str) -> SensorFile:
    """Read and validate a sensor YAML file; ConfigError if missing or malformed."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"sensor: file {path} does not exist")
    try:
        sensor = yaml_load_typed(schema=SensorFile, filename=str(path))
    except Exception as exc:  # Drake raises RuntimeError with the YAML location
        raise ConfigError(f"sensor: cannot read {path}: {exc}") from None
    return sensor.validate(f"sensor ({path})")


def resolve_sensor(spec: str | None, scenario: Scenario) -> "LaserModel | None":
    """``--sensor``: None (the paper's ideal model), ``nominal`` or ``true`` (from the scenario) or a YAML file."""
    if spec is None:
        return None
    if spec in SCENARIO_MODELS:
        return LaserModel.from_scenario(scenario, spec)
    if Path(spec).suffix not in (".yaml", ".yml"):
        raise ConfigError(f"sensor: {spec!r} is neither {' nor '.join(SCENARIO_MODELS)} nor a .yaml sensor file")
    model = load_sensor_file(spec).laser_model()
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
    def from_cross(cls, cross: LaserCross, intrinsics: Intrinsics, name: str = "") -> "LaserModel":
        """The model of a laser cross (eqs. 202-203)."""
        X_CL = cross.X_CL()
        p_CO, u_C = laser_rays_C(cross.baseline, X_CL.rotation().matrix(), X_CL.translation(), cross.direction_errors())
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
