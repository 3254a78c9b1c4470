"""The configuration whose goal equilibrium is analysed, and its sensor model and law."""

from __future__ import annotations

import dataclasses as dc
from collections.abc import Sequence

import numpy as np

from ..camera import check_undistortion
from ..choices import LAWS, check_choice
from ..config import Intrinsics, LaserCross, LaserLayout, load_scenario
from ..config.camera import check_distortion
from ..config.surface import SurfaceConfig
from ..control import ServoLaw
from ..diagrams import make_sensor_model
from ..errors import ConfigError, ServoTermination
from ..features import make_feature_set
from ..sensor import Sensor, resolve_sensor
from ..validation import check_fields, check_number, show

#: Largest lateral cross offset |t_x|, |t_y| analysed, in units of the baseline L (the maps reach 10 L too);
#: far beyond it the spots leave any image and the routes' sigmas lose digits (1e9 m: opposite verdicts).
MAX_CROSS_OFFSET_L = 10.0
#: Desired depths Z* and baselines L analysed (m): far outside, Drake's equilibrium check of the goal
#: fails numerically (Z* = 1e300 m, L = 1e-300 m).
MAX_DEPTH, MIN_BASELINE, MAX_BASELINE = 100.0, 1e-4, 10.0

#: Smallest lambda T of the sampled-loop linearization (z = 1 - lambda T sigma keeps ~8 digits of sigma).
MIN_GAIN_PERIOD = 1e-8

#: First image of the ``plane`` features on a curved part (their direction prior): this tilt (deg) at Z* +
#: CURVED_FIRST_OFFSET m, near the goal (the default first pose, 30 deg at 1.05 m, looks beside a part of radius
#: < 1 m); the curvature table's runs start there (stability/curvature.py).
CURVED_FIRST_TILT_DEG, CURVED_FIRST_OFFSET = (2.0, -1.5), 0.02


class NoEquilibriumError(ConfigError):
    """The configuration has no usable equilibrium at the goal (laser misses, singular features)."""


@dc.dataclass
class StabilityConfig:
    """One sensor/controller configuration whose goal equilibrium is analysed.

    ``rotation_deg`` is the laser-cross (roll, pitch, yaw) in the camera frame
    (Drake RollPitchYaw): Rot(X, psi) of the paper is roll = psi.
    ``intrinsics_error`` is (K_u, K_v, U_0, V_0) of eq. 68.
    """

    features: str = "corrected"
    law: str = "constant"
    depth: float = 0.60
    baseline: float = 0.15
    translation: Sequence[float] = (0.0, 0.0, 0.0)
    rotation_deg: Sequence[float] = (0.0, 0.0, 0.0)
    intrinsics_error: Sequence[float] = (1.0, 1.0, 0.0, 0.0)
    gain: float = 0.12
    #: The camera's lens (OpenCV's coefficients, Intrinsics.distortion; empty: the pinhole) and the error of its
    #: estimate (Scenario.distortion_error): a distortion error is a calibration error like ``intrinsics_error``.
    distortion: Sequence[float] = ()
    distortion_error: Sequence[float] = ()
    #: First camera pose (Appendix A tilt, distance), defaults of the ``ideal`` scenario.
    #: Only the ``plane`` features depend on it: their laser-direction prior is
    #: identified from the first image (plane_fit). For every other feature set
    #: the first image is irrelevant to the goal equilibrium (at x = x* the plane
    #: fit returns the desired plane whatever the prior), so a parallel first
    #: image is used, which keeps that identification from failing spuriously.
    initial_tilt_deg: Sequence[float] = (-30.0, 15.0)
    initial_distance: float = 1.05
    #: Control period T (s): 0 analyses the continuous loop; T > 0 the sampled (zero-order-hold) loop.
    period: float = 0.0
    #: Estimated sensor of the feature side (None: the paper's ideal model, Sensor.ideal; ``--sensor`` is resolved
    #: once where the configuration is read, :meth:`with_sensor`); the world keeps the cross above. Its intrinsics
    #: replace ``intrinsics_error``.
    sensor: Sensor | None = None
    #: The part the lasers hit (config.surface.SurfaceConfig; None: the paper's plane). A curved one is analysed
    #: at its own equilibrium (stability.linearize.curved_goal_state), in the continuous loop, by Linearize.
    surface: SurfaceConfig | None = None
    #: The lasers in the sensor frame (config.layout.LaserLayout; None: the paper's cross of ``baseline``), mounted
    #: at ``translation`` and ``rotation_deg``.
    layout: LaserLayout | None = None

    def is_curved(self) -> bool:
        """True when ``surface`` is given and is not the plane."""
        return self.surface is not None and self.surface.kind != "plane"

    def validate(self) -> StabilityConfig:
        """ConfigError naming the field and its range: types, choices, Z* and L > 0, the cross offset
        |t_x|, |t_y| <= MAX_CROSS_OFFSET_L L and t_z < Z* (beyond, the two routes lose their agreement)."""
        check_fields(self)
        make_feature_set(self.features)  # raises ConfigError listing the names
        check_choice(self.law, LAWS, "law")
        for name, hi in (
            ("depth", MAX_DEPTH),
            ("baseline", MAX_BASELINE),
            ("gain", np.inf),
            ("initial_distance", np.inf),
        ):
            check_number(getattr(self, name), name, 0.0, hi, lo_open=True)
        if self.baseline < MIN_BASELINE:
            raise ConfigError(f"baseline: must be in [{MIN_BASELINE:g}, {MAX_BASELINE:g}] m, got {show(self.baseline)}")
        if len(self.translation) != 3:
            raise ConfigError(f"translation: takes 3 numbers TX TY TZ (m), got {show(list(self.translation))}")
        lim = MAX_CROSS_OFFSET_L * self.baseline
        for i, axis in enumerate("xy"):
            check_number(self.translation[i], f"translation t_{axis}", -lim, lim)
        check_number(self.translation[2], "translation t_z", -lim, self.depth, hi_open=True)
        if self.surface is not None:
            if not isinstance(self.surface, SurfaceConfig):
                raise ConfigError(f"surface: expected a config.surface.SurfaceConfig, got {self.surface!r}")
            if not self.surface.validate().is_default_pose():
                raise ConfigError("surface: the stability analysis takes a still surface at the default pose")
        self._check_lens()
        return self

    def _check_lens(self) -> None:
        """The lens and its estimate: 0, 5 or 8 finite coefficients each, both invertible over the image
        (camera.check_undistortion: the features undistort with the estimate, the world's pixels are the lens's)."""
        check_distortion(self.distortion, "distortion")
        check_distortion(self.distortion_error, "distortion_error")
        lens = Intrinsics(distortion=[float(v) for v in self.distortion])
        check_undistortion(lens, "distortion")
        check_undistortion(lens.with_distortion_error([float(v) for v in self.distortion_error]), "distortion_error")

    def checked_period(self) -> float:
        """``period`` as a float; ConfigError unless it is finite and >= 0 (and the whole config valid)."""
        self.validate()
        try:
            T = float(self.period)
        except (TypeError, ValueError):
            raise ConfigError(f"period: must be a number of seconds >= 0, got {show(self.period)}") from None
        if not (np.isfinite(T) and T >= 0.0):
            raise ConfigError(f"period: must be finite and >= 0 s (0 = continuous loop), got {show(self.period)}")
        if 0.0 < T * self.gain < MIN_GAIN_PERIOD:
            # z = 1 - lambda T sigma is rounded at 1: sigma = (1 - z)/(lambda T) would be meaningless.
            raise ConfigError(
                f"period: lambda T = {T * self.gain:.3g} is below {MIN_GAIN_PERIOD:g}, where the "
                f"sampled linearization cannot resolve sigma; use period 0 (continuous loop)"
            )
        return T

    def with_sensor(self, spec: str | None) -> StabilityConfig:
        """A copy whose ``sensor`` is ``spec`` resolved (sensor.resolve_sensor: None, ``nominal`` or ``true`` of
        :meth:`scenario`, or a sensor YAML file)."""
        return dc.replace(self, sensor=resolve_sensor(spec, self.scenario()))

    def scenario(self):
        """The continuous, noise-free ``ideal`` scenario with this sensor (validated; period 0 whatever
        ``period``: :func:`linearized_sigma` sets the sampled period itself).

        Image bounds are not enforced: local stability is a property of the
        equilibrium, whatever the image size.
        """
        self.validate()
        fs = make_feature_set(self.features)
        sc = load_scenario("ideal")
        sc.period, sc.pixel_noise_std, sc.image_bounds = 0.0, 0.0, False
        sc.depth, sc.gain = float(self.depth), float(self.gain)
        sc.initial_distance = float(self.initial_distance)
        sc.initial_tilt_deg = [float(v) for v in self.initial_tilt_deg] if fs.needs_first_image else [0.0, 0.0]
        if self.surface is not None:
            sc.surface = self.surface
        if self.is_curved() and fs.needs_first_image:  # the first image must see the part: near the goal
            sc.initial_tilt_deg, sc.initial_distance = list(CURVED_FIRST_TILT_DEG), self.depth + CURVED_FIRST_OFFSET
        sc.intrinsics_error = [float(v) for v in self.intrinsics_error]
        sc.intrinsics.distortion = [float(v) for v in self.distortion]
        sc.distortion_error = [float(v) for v in self.distortion_error]
        sc.cross = LaserCross(
            baseline=float(self.baseline),
            translation=[float(v) for v in self.translation],
            rpy_deg=[float(v) for v in self.rotation_deg],
            layout=self.layout,
        )
        return sc.validate()


def sensor_and_law(cfg: StabilityConfig):
    """Sensor model and law of ``cfg``; NoEquilibriumError if the goal is not a valid equilibrium."""
    sc = cfg.scenario()
    if cfg.sensor is not None and [float(v) for v in cfg.intrinsics_error] != [1.0, 1.0, 0.0, 0.0]:
        raise ConfigError("intrinsics_error: with a sensor model the estimated intrinsics are the model's; drop one")
    if cfg.sensor is not None and any(float(v) != 0.0 for v in cfg.distortion_error):
        raise ConfigError("distortion_error: with a sensor model the estimated camera is the model's; drop one")
    try:
        sensor = make_sensor_model(sc, cfg.features, cfg.sensor)
    except ServoTermination as exc:
        raise NoEquilibriumError(f"no equilibrium at the goal for this configuration: {exc}") from None
    return sc, sensor, ServoLaw(sensor.features, sensor.ctx, cfg.law, sc.gain)
