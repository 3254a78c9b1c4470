"""A sensor model on disk as data: intrinsics and each laser's line in the camera frame.

:class:`SensorFile` is the YAML file written by ``ptp-drake calibrate`` and read by ``--sensor``
(``yaml_load_typed`` / ``yaml_dump_typed``). Its ``model`` is ``cross`` (the paper's parametrisation: the pose
C M_L of a cross of four parallel lasers at distance L from its centre, Appendix B, or of any laser layout in
the frame L, ``cross.layout``) or ``lines`` (N >= 3 independent lines). Both carry the N ``lines`` (the point where a line crosses the camera plane Z_C = 0 and
its unit direction with positive Z), which are what the servo loop uses.
"""

import dataclasses as dc
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from ..choices import SENSOR_PARAMETRISATIONS, check_choice
from ..errors import ConfigError
from ..geometry import reference_points_X0
from ..inputs import read_yaml_input
from ..outputs import atomic_write_text
from .camera import Intrinsics
from .cross import LaserCross
from .layout import MAX_LASERS, MIN_LASERS

#: How far a ``cross`` file's lines may be from the lines of its cross (point on Z_C = 0 in m, direction in rad).
#: ``yaml_dump_typed`` writes floats to round-trip, so a file calibrate wrote agrees to ~1e-16; 1e-6 admits a
#: hand copy to 6 decimals, and at Z* = 0.6 m it moves a spot by 1.6 um, 2e-3 px at the paper's 1024 px focal
#: length, far below the 0.5 px pixel noise of the misaligned scenario.
LINE_TOLERANCE_M = 1e-6
LINE_TOLERANCE_RAD = 1e-6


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
class RelabelledObservation:
    """A spot written under laser ``written`` in ``view`` that the fit gave to laser ``assigned`` (the labels of
    the view permuted against the lines), with its reprojection error (px) under each label."""

    view: int = 0
    written: int = 1
    assigned: int = 1
    residual_written_px: float = 0.0
    residual_assigned_px: float = 0.0


@dc.dataclass
class LineUncertainty:
    """One laser line's 1-sigma uncertainty: its point on the plane Z_C = ``depth`` (m, largest axis of the 2x2
    covariance) and its direction (deg), from the covariance of the fit."""

    laser: int = 1
    depth: float = 0.0
    position_m: float = 0.0
    direction_deg: float = 0.0
    n_views: int = 0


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
    relabelled: list[RelabelledObservation] = dc.field(default_factory=list)
    line_uncertainty: list[LineUncertainty] = dc.field(default_factory=list)


@dc.dataclass
class SensorFile:
    """A sensor model on disk: intrinsics, the model's parameters and the N laser lines (camera frame).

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
        n = self.cross.n_lasers if self.model == "cross" and self.cross is not None else len(self.lines)
        if not MIN_LASERS <= n <= MAX_LASERS:
            raise ConfigError(f"{what}.lines: needs {MIN_LASERS} to {MAX_LASERS} lines, got {n}")
        if sorted(line.laser for line in self.lines) != list(range(1, n + 1)):
            raise ConfigError(f"{what}.lines: needs one line for each laser 1, ..., {n}")
        for line in self.lines:
            p, u = np.asarray(line.point, float), np.asarray(line.direction, float)
            if p.shape != (3,) or u.shape != (3,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(u))):
                raise ConfigError(f"{what}.lines[laser {line.laser}]: point and direction take 3 finite numbers")
            if abs(np.linalg.norm(u) - 1.0) > 1e-6 or u[2] <= 0.0:
                raise ConfigError(f"{what}.lines[laser {line.laser}]: direction must be a unit vector with Z > 0")
            if abs(p[2]) > 1e-9:
                raise ConfigError(f"{what}.lines[laser {line.laser}]: point must lie on Z_C = 0, got Z = {p[2]}")
        if self.model == "cross":
            self._check_lines_match_cross(what)
        return self

    def _check_lines_match_cross(self, what: str) -> None:
        """A ``cross`` file's lines are its cross's (eqs. 202-203, 206) to LINE_TOLERANCE: the loop uses the
        lines, the cross is what a reader sees, so a file where they differ says two things."""
        assert self.cross is not None
        p_CO, u_C = self.rays()
        for want in lines_from_rays(*self.cross.rays_C()):
            k = want.laser - 1
            dp = float(np.linalg.norm(p_CO[k] - np.asarray(want.point)))
            du = float(np.linalg.norm(np.cross(u_C[k], np.asarray(want.direction))))
            if dp > LINE_TOLERANCE_M or du > LINE_TOLERANCE_RAD:
                raise ConfigError(
                    f"{what}.lines[laser {want.laser}]: contradicts `cross` (the line of its laser is "
                    f"{dp:.3g} m and {du:.3g} rad away; at most {LINE_TOLERANCE_M:g} m and {LINE_TOLERANCE_RAD:g} rad): "
                    "fix or delete `lines` (ptp-drake calibrate writes both from one fit)"
                )

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """(p_CO, u_C), N x 3 each, in laser order 1..N."""
        by_laser = sorted(self.lines, key=lambda line: line.laser)
        return np.array([line.point for line in by_laser], float), np.array(
            [line.direction for line in by_laser], float
        )


def lines_from_rays(p_CO: np.ndarray, u_C: np.ndarray) -> list[LaserLine]:
    """The LaserLine of each of N rays (any origins): point on Z_C = 0 (eq. 206), direction normalized with Z > 0."""
    u = np.asarray(u_C, float) / np.linalg.norm(u_C, axis=1, keepdims=True)
    u = u * np.sign(u[:, 2:3])
    X0 = reference_points_X0(np.asarray(p_CO, float), u)
    return [LaserLine(i + 1, [float(v) + 0.0 for v in X0[i]], [float(v) + 0.0 for v in u[i]]) for i in range(len(u))]


def cross_sensor_file(cross: LaserCross, intrinsics: Intrinsics, fit: CalibrationFit | None = None) -> SensorFile:
    """The SensorFile of a cross (its lines from laser_rays_C, eqs. 202-203)."""
    p_CO, u_C = cross.rays_C()
    model = "cross" if cross.direction_errors() is None else "lines"
    kept = dc.replace(cross) if model == "cross" else None
    return SensorFile(model, dc.replace(intrinsics), kept, lines_from_rays(p_CO, u_C), fit)


def save_sensor_file(sensor: SensorFile, path: Path | str) -> None:
    """Write ``sensor`` as YAML (yaml_dump_typed)."""
    sensor.validate()
    atomic_write_text(Path(path), yaml_dump_typed(sensor))


def load_sensor_file(path: Path | str) -> SensorFile:
    """Read and validate a sensor YAML file; ConfigError if missing or malformed."""
    path = Path(path)
    text = read_yaml_input(path, "sensor")  # one line for a missing, binary or malformed file, a repeated key
    try:
        sensor = yaml_load_typed(schema=SensorFile, data=text)
    except Exception as exc:  # Drake raises RuntimeError with the YAML location
        raise ConfigError(f"sensor: cannot read {path}: {exc}") from None
    return sensor.validate(f"sensor ({path})")
