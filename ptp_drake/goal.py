"""The goal of N sensors at once: :func:`ptp_drake.diagrams.make_sensor_model` over a batch axis (float).

make_sensor_model measures the desired image with the actual sensor at the desired pose (the spots of
eqs. 8 and 20 on n = (0, 0, 1), D = -Z*, their pixels by eq. 64, the image bounds checked), normalizes it
with the estimated intrinsics (eq. 66) into x*, takes the first image at the first camera pose the same
way and evaluates s* = s(x*). Here the same for N sensors, with the same functions
(geometry.laser_rays_C / rpy_matrices / intersect_plane_batch, camera.project / in_image / normalize):

* :class:`SensorBatch`: N actual sensors (the rays of N crosses, the camera, N estimated intrinsics) and
  their measurement, normalized points from the spots (:meth:`SensorBatch.spots`, :meth:`~SensorBatch.pixels`,
  :meth:`~SensorBatch.points`);
* :func:`prepare_goals`: their desired images, x*, first images and which sensors have no valid goal and why
  (:class:`GoalImages`); :meth:`GoalImages.values` gives s*.

The batched direct route (stability.batch) and the batched campaign route (campaign.batched) build their
runs here; tests/test_goal.py checks every slice against make_sensor_model.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from .camera import in_image, normalize, project
from .config import Intrinsics, LaserCross, LaserLayout
from .errors import ServoTermination
from .features import FeatureContext, FeatureSet, GoalBatch
from .features.base import is_paper_cross
from .geometry import intersect_plane_batch, laser_rays_C, rpy_matrices
from .sensor import Sensor

#: (K_u, K_v, U_0, V_0) of eq. 68 of a camera whose intrinsics are known exactly.
IDEAL_K = (1.0, 1.0, 0.0, 0.0)

#: Why a sensor has no valid goal. Each message starts with the field or end reason make_sensor_model's
#: route gives (Scenario.validate's ConfigError, the ServoTermination reason), then ": ".
BAD_INTRINSICS = "intrinsics_error: KU and KV must be > 0"
BAD_CROSS_ROTATION = "cross.rpy_deg: roll and pitch must be in (-90, 90) deg"
MISSED_DESIRED_PLANE = "laser_missed_plane: a laser does not reach the desired plane"
LEFT_DESIRED_IMAGE = "spot_left_image: a spot of the desired image is outside the image"
MISSED_FIRST_PLANE = "laser_missed_plane: at the initial pose, a laser does not reach the plane"
SINGULAR_DESIRED = "singular_features: at the desired image"


def feature_context(
    fs: FeatureSet,
    baseline: float,
    depth: float,
    x_star: np.ndarray,
    first_image: np.ndarray | None = None,
    sensor: Sensor | None = None,
) -> FeatureContext:
    """The prepared FeatureContext of make_sensor_model (ideal model of baseline L, Z*) for x* (N, 2) or a batch;
    ``sensor``: the nominal sensor of a layout other than the paper's cross (None: the cross)."""
    if sensor is None:
        return fs.prepare(FeatureContext(L=baseline, Z_star=depth, x_star=x_star, first_image=first_image))
    ctx = FeatureContext(
        L=sensor.ideal_baseline(),
        Z_star=depth,
        x_star=x_star,
        first_image=first_image,
        sensor=sensor,
        paper_cross=False,
    )
    return fs.prepare(ctx)


@dc.dataclass
class SensorBatch:
    """M actual sensors of N lasers each: their laser rays, the camera and the estimated intrinsics of each.

    Attributes:
        baseline: nominal L of the crosses (the ideal model's, m).
        p_CO, u_C: (M, N, 3) laser origins and unit directions in the camera frame (eqs. 202-203).
        intrinsics: the actual camera, one for all.
        K: (M, 4) intrinsic errors (K_u, K_v, U_0, V_0) of eq. 68.
        estimated: the estimated intrinsics (Intrinsics.with_errors of K), fields (M, 1); the camera's
            where K_u or K_v <= 0.
        invalid: (M,) why the configuration is out of range (BAD_INTRINSICS, BAD_CROSS_ROTATION), "" if it is not.
        layout: the lasers in L (None: the paper's cross of ``baseline``), the same for all.
    """

    baseline: float
    p_CO: np.ndarray
    u_C: np.ndarray
    intrinsics: Intrinsics
    K: np.ndarray
    estimated: Intrinsics
    invalid: np.ndarray
    layout: LaserLayout | None = None

    @classmethod
    def from_crosses(
        cls,
        intrinsics: Intrinsics,
        baseline: float,
        translation,
        rpy_deg,
        direction_errors_deg=None,
        K=None,
        estimated: Intrinsics | None = None,
        layout: LaserLayout | None = None,
    ) -> SensorBatch:
        """M sensors from M cross poses (LaserCross.rays_C over a batch axis).

        Args:
            intrinsics: the actual camera. baseline: L (m).
            translation, rpy_deg: (M, 3) cross poses in the camera frame (m, deg: LaserCross.translation, rpy_deg).
            direction_errors_deg: None (parallel lasers) or (M, N, 2) deg (LaserCross.direction_errors_deg).
            K: (M, 4) intrinsic errors of eq. 68, or None (IDEAL_K for all).
            estimated: the estimate the errors K apply to (Scenario.estimated_base: its distortion is the
                estimated lens's); None: ``intrinsics``.
            layout: the N lasers in L (LaserCross.layout; None: the paper's cross of ``baseline``).
        """
        t = np.asarray(translation, float).reshape(-1, 3)
        rpy = np.asarray(rpy_deg, float).reshape(-1, 3)
        N = len(t)
        n = 4 if layout is None else layout.n_lasers
        K = np.tile(IDEAL_K, (N, 1)) if K is None else np.asarray(K, float).reshape(N, 4)
        dirs = None if direction_errors_deg is None else np.radians(np.asarray(direction_errors_deg, float))
        arrays = None if layout is None else (layout.p_LO(), layout.u_L())
        dirs = None if dirs is None else dirs.reshape(N, n, 2)
        p_CO, u_C = laser_rays_C(baseline, rpy_matrices(rpy), t, dirs, layout=arrays)
        invalid = np.full(N, "", dtype=object)
        invalid[~np.all(np.abs(rpy[:, :2]) < 90.0, axis=1)] = BAD_CROSS_ROTATION
        k_ok = np.all(K[:, :2] > 0.0, axis=1)
        invalid[~k_ok] = BAD_INTRINSICS  # Scenario.validate checks the intrinsic errors first
        Kc = np.where(k_ok[:, None], K, IDEAL_K)
        base = intrinsics if estimated is None else estimated
        est = base.with_errors(*(Kc[:, i : i + 1] for i in range(4)))  # type: ignore[arg-type]
        return cls(float(baseline), p_CO, u_C, intrinsics, K, est, invalid, layout)

    def __len__(self) -> int:
        return len(self.p_CO)

    def subset(self, idx) -> SensorBatch:
        """The sensors ``idx`` (indices or a bool mask)."""
        e = self.estimated
        est = dc.replace(e, **{f: np.asarray(getattr(e, f))[idx] for f in ("fku", "fkv", "u0", "v0")})
        est.distortion = [
            np.asarray(c)[idx] if np.ndim(c) else c for c in e.distortion
        ]  # per-sensor coefficients: (N, 1)
        return SensorBatch(
            self.baseline, self.p_CO[idx], self.u_C[idx], self.intrinsics, self.K[idx], est, self.invalid[idx],
            self.layout,
        )  # fmt: skip

    def nominal(self) -> Sensor | None:
        """The ideal model of a layout other than the paper's cross: its lasers at the camera centre, unrotated
        (Sensor.from_scenario ``nominal``, its rays only); None for the cross (the ideal model of baseline L)."""
        cross = LaserCross(baseline=self.baseline, layout=self.layout)
        if is_paper_cross(cross):
            return None
        return Sensor.from_cross(cross, self.intrinsics, "nominal")

    def spots(self, n_C, D) -> tuple[np.ndarray, np.ndarray]:
        """(p_CS (M, N, 3), reach (M,)) on the plane n_C . X + D = 0 of each camera frame (one (3,), scalar or N).

        The LaserCrossSystem's intersect_plane: ``reach`` is False where it would raise laser_missed_plane.
        """
        D = np.asarray(D, float)
        return intersect_plane_batch(
            np.asarray(n_C, float), np.full(len(self), D) if D.ndim == 0 else D, self.p_CO, self.u_C
        )

    def pixels(self, p_CS: np.ndarray) -> np.ndarray:
        """(M, N, 2) pixels of the spots by the actual camera (CameraProjection, eq. 64, noise-free)."""
        return project(self.intrinsics, p_CS)

    def in_image(self, pixels: np.ndarray) -> np.ndarray:
        """(M,) every spot inside the image, borders included (check_in_image)."""
        return np.all(in_image(self.intrinsics, pixels), axis=-1)

    def points(self, pixels: np.ndarray) -> np.ndarray:
        """(M, N, 2) normalized points with each sensor's estimated intrinsics (FeatureExtractor, eq. 66)."""
        return normalize(self.estimated, pixels)


@dc.dataclass
class GoalImages:
    """The goals of N sensors: make_sensor_model's desired image, x*, first image (float).

    Attributes:
        sensors: the N sensors. depth: Z* (m).
        p_CS: (M, N, 3) the desired spots (at n = (0, 0, 1), D = -Z*).
        pixels: (M, N, 2) the desired image (SensorModel.x_star_pixels).
        x_star: (M, N, 2) x* (SensorModel.ctx.x_star).
        first_image: (M, N, 2) the normalized first image at the first camera pose (SensorModel.ctx.first_image).
        goal_ok: (N,) the configuration is in range and has a valid desired image (the lasers reach Z*; the
            spots are inside the image when its bounds are enforced).
        ok: (N,) goal_ok, the first image exists and, after :meth:`values`, s* is regular.
        why: (N,) why not ``ok`` (one of the messages of this module), "" where ok.
    """

    sensors: SensorBatch
    depth: float
    p_CS: np.ndarray
    pixels: np.ndarray
    x_star: np.ndarray
    first_image: np.ndarray
    goal_ok: np.ndarray
    ok: np.ndarray
    why: np.ndarray

    def reject(self, rows, message: str) -> None:
        """Mark the valid rows among ``rows`` (indices or a bool mask) invalid with ``message``."""
        bad = np.zeros(len(self.ok), bool)
        bad[rows] = True
        bad &= self.ok
        self.why[bad] = message
        self.ok &= ~bad

    def errors(self) -> dict[int, str]:
        """{row: why} of the sensors without a valid goal."""
        return {int(i): str(self.why[i]) for i in np.flatnonzero(~self.ok)}

    def reasons(self) -> np.ndarray:
        """(N,) the end reason or field of ``why`` (the text before its first ':'), "" where ok."""
        return np.array([w.split(":", 1)[0] for w in self.why], dtype=object)

    def context(self, fs: FeatureSet, rows) -> FeatureContext:
        """The prepared FeatureContext of the sensors ``rows`` (x* (n, N, 2)): the batch form of make_sensor_model's."""
        return feature_context(fs, self.sensors.baseline, self.depth, self.x_star[rows], sensor=self.sensors.nominal())

    def values(self, fs: FeatureSet) -> np.ndarray:
        """s* (N, k) = s(x*) of make_sensor_model (zeros where not ``ok``); rows with singular features rejected.

        FeatureSet.value_batch when the set has one; otherwise FeatureSet.value sensor by sensor, with its
        first image (the direction prior of the plane features).
        """
        idx = np.flatnonzero(self.ok)
        nominal = self.sensors.nominal()
        if nominal is not None:
            feature_context(fs, 0.0, self.depth, self.x_star[idx[:1]], sensor=nominal)  # k of the layout (prepare)
        s_star = np.zeros((len(self.ok), fs.k))
        if not idx.size:
            return s_star
        if fs.batched:
            s_star[idx], singular = fs.value_batch(self.x_star[idx], self.context(fs, idx))
            self.reject(idx[singular], SINGULAR_DESIRED)
            return s_star
        L, Z = self.sensors.baseline, self.depth
        for i in idx:
            try:
                ctx = feature_context(fs, L, Z, self.x_star[i], self.first_image[i], nominal)
                s_star[i] = np.asarray(fs.value(self.x_star[i], ctx), float)
            except ServoTermination as exc:
                self.reject([i], f"{exc.reason}: at the desired image: {exc.detail}")
        return s_star

    def goal_batch(self) -> GoalBatch:
        """The GoalBatch of FeatureSet.jacobians_at_goal (a copy of ``ok``)."""
        s = self.sensors
        nominal = s.nominal()
        return GoalBatch(
            self.x_star, self.depth, s.baseline, s.p_CO, s.u_C, s.K, self.first_image, self.ok.copy(), nominal,
            nominal is None,
        )  # fmt: skip


def prepare_goals(
    sensors: SensorBatch, depth: float, first_plane, image_bounds: bool = False, first_spots=None
) -> GoalImages:
    """make_sensor_model's desired image, x* and first image for N sensors (checks in its order).

    Args:
        sensors: the N sensors. depth: Z* (m).
        first_plane: (n_C, D) of the object plane in the camera frame at the first camera pose, one plane
            ((3,), scalar) or one per sensor ((N, 3), (N,)); None with ``first_spots``.
        image_bounds: a desired spot outside the image invalidates the goal (Scenario.image_bounds).
        first_spots: (p_CS0 (M, N, 3), reach0 (M,)) at the first pose on any surface (Surface.intersect_reach),
            in place of ``first_plane``.
    """
    why = sensors.invalid.copy()
    p_CS, reach = sensors.spots(np.array([0.0, 0.0, 1.0]), -depth)
    p_CS0, reach0 = sensors.spots(*first_plane) if first_spots is None else first_spots
    with np.errstate(divide="ignore", invalid="ignore"):  # the rows of the lasers that miss are meaningless
        pixels, pixels0 = sensors.pixels(p_CS), sensors.pixels(p_CS0)
    why[(why == "") & ~reach] = MISSED_DESIRED_PLANE
    if image_bounds:
        why[(why == "") & ~sensors.in_image(pixels)] = LEFT_DESIRED_IMAGE
    goal_ok = why == ""
    first_image = sensors.points(pixels0)
    why[goal_ok & ~reach0] = MISSED_FIRST_PLANE
    x_star = sensors.points(pixels)
    return GoalImages(sensors, float(depth), p_CS, pixels, x_star, first_image, goal_ok, why == "", why)
