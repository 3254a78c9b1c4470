"""The estimated sensor: intrinsics and each laser's ray in the camera frame, the one model the loop's sensor side uses.

:class:`Sensor` is what the feature extractor normalizes with (its intrinsics), what the ideal model of the
interaction matrices takes its baseline from (Table 1), what the plane is triangulated from (its lines, replacing
eq. 52 when they are known), what predicts the desired image (eq. 206-style ray-plane intersection) and what gives
each laser's epipolar segment to the identification of the blobs (Figs. 6, 9; sensing.identify.EpipolarModel is a
view of it with a depth range).

Where it comes from: a scenario (``nominal``: the ideal cross of baseline L with the estimated intrinsics, what a
user assumes before calibrating; ``true``: the scenario's own sensor), a laser cross and intrinsics, a sensor file
(:class:`ptp_drake.config.sensor.SensorFile`, written by ``ptp-drake calibrate``), or the paper's ideal model
(:meth:`Sensor.ideal`: no line known to the feature side, the plane from eq. 52).
"""

from __future__ import annotations

import dataclasses as dc
import functools
import math
from pathlib import Path

import numpy as np

from .camera import project
from .choices import check_choice
from .config import Intrinsics, LaserCross, Scenario
from .config.run import RunConfig
from .config.sensor import LaserLine, SensorFile, lines_from_rays, load_sensor_file
from .errors import ConfigError, ServoTermination
from .geometry import LASER_AXES_L, intersect_plane, normalized_points, points_at_depth, reference_points_X0
from .scalar import is_symbolic, scalar_value, solve

#: Which model a scenario gives: its ideal cross (what a user assumes before calibrating) or its true sensor.
SCENARIO_MODELS = ("nominal", "true")


def sensor_of_run(run: RunConfig) -> Sensor | None:
    """The estimated sensor model of a validated run: None (the paper's ideal model), the scenario's ``nominal``
    or ``true`` sensor, or the run's ``sensor_file`` (named after the file it was read from)."""
    if run.sensor_file is not None:
        return check_reaches_image(Sensor.from_file(run.sensor_file, run.sensor), run.scenario)
    return resolve_sensor(run.sensor or None, run.scenario)


def resolve_sensor(spec: str | None, scenario: Scenario) -> Sensor | None:
    """``--sensor``: None (the paper's ideal model), ``nominal`` or ``true`` (from the scenario) or a YAML file."""
    if spec is None:
        return None
    if spec in SCENARIO_MODELS:
        return Sensor.from_scenario(scenario, spec)
    if Path(spec).suffix not in (".yaml", ".yml"):
        raise ConfigError(f"sensor: {spec!r} is neither {' nor '.join(SCENARIO_MODELS)} nor a .yaml sensor file")
    return check_reaches_image(Sensor.from_file(load_sensor_file(spec), str(spec)), scenario)


def check_reaches_image(sensor: Sensor, scenario: Scenario) -> Sensor:
    """``sensor`` if, for a scenario with image bounds, each of its lines stays in the image over the scenario's
    depth range, Z* to the initial distance (its spots on fronto-parallel planes at 9 depths); ConfigError naming
    the laser and the depth otherwise (the camera cannot see such a line: a wrong model, whatever the loop would
    report)."""
    if not scenario.image_bounds:
        return sensor
    z0, z1 = sorted((float(scenario.depth), float(scenario.initial_distance)))
    Z = np.linspace(z0, z1, 9)
    intr = scenario.intrinsics
    for k in range(sensor.n_lasers):
        if sensor.u_C[k, 2] <= 1e-9:
            raise ConfigError(f"sensor ({sensor.name}): laser {k + 1} does not point forward (u_z <= 0)")
        px = np.array([project(intr, sensor.points_at_depth(z)[k : k + 1])[0] for z in Z])
        inside = (px[:, 0] >= 0) & (px[:, 0] <= intr.width) & (px[:, 1] >= 0) & (px[:, 1] <= intr.height)
        if not inside.all():
            i = int(np.argmin(inside))
            raise ConfigError(
                f"sensor ({sensor.name}): laser {k + 1}'s line leaves the {intr.width}x{intr.height} image within "
                f"the scenario's depths {z0:g}-{z1:g} m (pixel ({px[i, 0]:.0f}, {px[i, 1]:.0f}) at Z = {Z[i]:.3g} m): "
                "not a model of this camera's lasers"
            )
    return sensor


@dc.dataclass(frozen=True, eq=False)
class Sensor:
    """The estimated sensor: intrinsics and laser rays p_CO, u_C (N x 3 each, N >= 3, u_C unit) in the camera frame.

    ``baseline`` is the L of the ideal model (Table 1) used by the interaction matrices; None: half the mean
    distance between opposite lasers at Z_C = 0 (:meth:`ideal_baseline`). ``plane_from_lines``: the feature side
    knows the lines and triangulates the plane from them (:meth:`fit_plane`); False for the paper's ideal model,
    whose plane comes from eq. 52 (features.base.FeatureContext.fit_plane) and whose rays serve the
    identification only. Frozen (its arrays are not to be written either): contexts may share one.
    """

    intrinsics: Intrinsics
    p_CO: np.ndarray
    u_C: np.ndarray
    baseline: float | None = None
    name: str = ""
    plane_from_lines: bool = True

    def __post_init__(self):
        u = np.asarray(self.u_C, float).reshape(-1, 3)
        object.__setattr__(self, "p_CO", np.asarray(self.p_CO, float).reshape(-1, 3))
        object.__setattr__(self, "u_C", u / np.linalg.norm(u, axis=1, keepdims=True))

    @property
    def n_lasers(self) -> int:
        """N, the number of lasers."""
        return len(self.u_C)

    @classmethod
    def from_file(cls, sensor: SensorFile, name: str | None = None) -> Sensor:
        """The model of a sensor file (its lines and intrinsics); ``name`` defaults to ``file (MODEL)``."""
        sensor.validate()
        p_CO, u_C = sensor.rays()
        L = sensor.cross.baseline if sensor.model == "cross" and sensor.cross is not None else None
        return cls(sensor.intrinsics, p_CO, u_C, baseline=L, name=name or f"file ({sensor.model})")

    @classmethod
    def from_cross(cls, cross: LaserCross, intrinsics: Intrinsics, name: str = "") -> Sensor:
        """The model of a laser cross (eqs. 202-203)."""
        p_CO, u_C = cross.rays_C()
        return cls(intrinsics, p_CO, u_C, cross.baseline, name)

    @classmethod
    def from_scenario(cls, scenario: Scenario, which: str) -> Sensor:
        """``nominal``: the ideal cross of baseline L (or the scenario's layout, at the camera centre, unrotated) with
        the estimated intrinsics; ``true``: the scenario's sensor."""
        check_choice(which, SCENARIO_MODELS, "sensor")
        if which == "nominal":
            nominal = LaserCross(baseline=scenario.cross.baseline, layout=scenario.cross.layout)
            return cls.from_cross(nominal, scenario.estimated_intrinsics(), which)
        return cls.from_cross(scenario.cross, scenario.intrinsics, which)

    @classmethod
    def ideal(cls, scenario: Scenario) -> Sensor:
        """The paper's ideal model of a scenario: its estimated intrinsics and nominal baseline L, the plane from
        eq. 52; the rays, the scenario's cross (epipolar lines learnt from its images, Fig. 6), identify the blobs."""
        p_CO, u_C = scenario.cross.rays_C()
        return cls(scenario.estimated_intrinsics(), p_CO, u_C, scenario.cross.baseline, "ideal", False)

    @classmethod
    def ideal_cross(cls, L: float) -> Sensor:
        """The ideal model of a cross of baseline L at the camera centre, parallel to the optical axis (Table 1),
        default intrinsics, the plane from eq. 52: the sensor of a feature context built from L alone (one shared
        instance per L)."""
        return _ideal_cross(float(L))

    def ideal_baseline(self) -> float:
        """L of the ideal model: ``baseline``, or for four lasers half the mean distance of lasers 1-3 and 2-4 on
        Z_C = 0, or for N lasers their RMS distance from their centroid on Z_C = 0."""
        if self.baseline is not None:
            return float(self.baseline)
        X0 = reference_points_X0(self.p_CO, self.u_C)
        if self.n_lasers != 4:
            return float(np.sqrt(np.mean(np.sum((X0 - X0.mean(axis=0)) ** 2, axis=1))))
        return 0.25 * float(np.linalg.norm(X0[0] - X0[2]) + np.linalg.norm(X0[1] - X0[3]))

    def spots(self, n_C: np.ndarray, D) -> np.ndarray:
        """Spots p_CS (N x 3) of the model's lasers on the plane n.X + D = 0 (eq. 20)."""
        return intersect_plane(n_C, D, self.p_CO, self.u_C)

    def points_at_depth(self, Z) -> np.ndarray:
        """The points (N x 3) of the rays at camera depth Z (geometry.points_at_depth)."""
        return points_at_depth(self.p_CO, self.u_C, Z)

    def desired_points(self, Z_star: float) -> np.ndarray:
        """Normalized desired image x* (N x 2) predicted by the model at the plane Z = Z* (no image needed)."""
        return normalized_points(self.spots(np.array([0.0, 0.0, 1.0]), -float(Z_star)))

    def segments(self, depth_range: tuple[float, float]) -> np.ndarray:
        """Pixel end points (N, 2, 2) of each laser's epipolar segment: the projections of its points at the
        camera depths Z_min ([i, 0]) and Z_max ([i, 1]); ConfigError unless 0 < Z_min < Z_max and every u_z > 0."""
        z0, z1 = (float(z) for z in depth_range)
        if not 0 < z0 < z1:
            raise ConfigError(f"depth_range: needs 0 < Z_min < Z_max (m), got {tuple(depth_range)}")
        if np.any(self.u_C[:, 2] <= 1e-9):
            raise ConfigError("laser directions: every laser must point forward (u_C z > 0) to be identified")
        ends = [project(self.intrinsics, self.points_at_depth(z)) for z in (z0, z1)]
        return np.stack(ends, axis=1)

    def vanishing_points(self) -> np.ndarray:
        """Pixels (N x 2) of the lasers' vanishing points (the end of each half-line of positive depth)."""
        return project(self.intrinsics, self.u_C)

    def triangulate(self, x: np.ndarray) -> np.ndarray:
        """Spots p_CS (N x 3) on the laser lines closest to the pixel rays (x, y, 1) of normalized points x (N x 2).

        For each laser the point p + mu u minimizing its distance to the ray t (x, y, 1):
        mu = ((r.u)(r.p) - (r.r)(u.p)) / ((r.r) - (r.u)^2), u unit. Float or AutoDiffXd x.
        """
        x = np.asarray(x).reshape(-1, 2)
        r = np.column_stack([x[:, 0], x[:, 1], 1.0 + 0.0 * x[:, 0]])
        p, u = self.p_CO, self.u_C
        rr, ru = np.sum(r * r, axis=1), np.sum(r * u, axis=1)
        rp, up = np.sum(r * p, axis=1), np.sum(u * p, axis=1)
        den = rr - ru * ru
        for i in range(len(den)):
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
        """The lines (point on Z_C = 0, unit direction with Z > 0)."""
        return lines_from_rays(self.p_CO, self.u_C)


@functools.lru_cache(maxsize=64)
def _ideal_cross(L: float) -> Sensor:
    return Sensor(Intrinsics(), L * LASER_AXES_L, np.tile([0.0, 0.0, 1.0], (4, 1)), L, "ideal", False)


def line_errors(model: Sensor, truth: Sensor, Z: float) -> tuple[np.ndarray, np.ndarray]:
    """Per laser: distance (m) between the two lines' points on the plane Z_C = Z, and angle (rad) between them."""
    out_p = np.linalg.norm(model.points_at_depth(Z) - truth.points_at_depth(Z), axis=1)
    out_a = np.arctan2(np.linalg.norm(np.cross(model.u_C, truth.u_C), axis=1), np.sum(model.u_C * truth.u_C, axis=1))
    return out_p, out_a
