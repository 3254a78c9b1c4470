"""The arm scene as data: where the arm and the panel are, and which joint limits apply."""

import dataclasses as dc
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from ..choices import ON_LIMIT, check_choice
from ..errors import ConfigError
from ..validation import check_fields, show


@dc.dataclass
class ArmConfig:
    """Where the arm and the panel are, and which limits apply.

    ``panel_xyz``/``panel_rpy_deg``: pose X_WP of the panel frame (its surface is
    z_P = 0, the camera side is z_P > 0). ``q_nominal``: IK seed (rad).
    ``position_lower``/``position_upper``/``velocity_limit``: override the URDF
    limits (rad, rad/s), one value per joint. ``limits``: use the limit-aware
    differential IK. ``lookahead``: horizon dt (s) of the position-limit
    constraint q + v dt (defaults to the control period, 1 ms if continuous).
    ``urdf``: the robot description (a URDF or SDFormat file with 6 joints; "" the project's models/ptp_arm.urdf),
    ``base_frame`` welded to the world, ``camera_frame`` the frame C of the camera (z_C its optical axis); the
    joint order is the file's (``ptp-drake servo`` exchanges positions in that order).
    """

    panel_xyz: list[float] = dc.field(default_factory=lambda: [0.40, 0.10, -0.55])
    panel_rpy_deg: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    panel_size: list[float] = dc.field(default_factory=lambda: [0.8, 0.8, 0.02])
    q_nominal: list[float] = dc.field(default_factory=lambda: [0.0, -1.3, 1.6, -1.9, -1.5708, 0.0])
    position_lower: list[float] | None = None
    position_upper: list[float] | None = None
    velocity_limit: list[float] | None = None
    limits: bool = True
    lookahead: float | None = None
    #: What the limit-aware IK does when a limit binds: ``stop`` ends the run with ``joint_limit``;
    #: ``saturate`` applies the limit-respecting velocities of Drake's QP and goes on (the run's
    #: summary reports the fraction of samples with a binding limit and the first time).
    on_limit: str = "stop"
    urdf: str = ""
    base_frame: str = "base_link"
    camera_frame: str = "camera_link"

    def X_WP(self) -> RigidTransform:
        """Pose of the panel in the world, from ``panel_xyz`` and ``panel_rpy_deg``."""
        return RigidTransform(RollPitchYaw(np.radians(self.panel_rpy_deg)), np.asarray(self.panel_xyz, float))

    def validate(self) -> "ArmConfig":
        """ConfigError naming the field: types (validation.check_fields), sizes, limits, the on-limit policy."""
        check_fields(self, "arm.")
        for name in ("panel_xyz", "panel_rpy_deg", "panel_size"):
            v = getattr(self, name)
            if len(v) != 3 or not np.all(np.isfinite(v)):
                raise ConfigError(f"arm.{name}: takes 3 finite numbers, got {show(v)}")
        if len(self.q_nominal) != 6:
            raise ConfigError(f"arm.q_nominal: takes 6 joint angles (rad), got {show(self.q_nominal)}")
        for name in ("position_lower", "position_upper", "velocity_limit"):
            v = getattr(self, name)
            if v is not None and (len(v) != 6 or not np.all(np.isfinite(v))):
                raise ConfigError(f"arm.{name}: takes 6 finite numbers (one per joint), got {show(v)}")
        if self.velocity_limit is not None and min(self.velocity_limit) <= 0:
            raise ConfigError(f"arm.velocity_limit: must be > 0 rad/s, got {show(self.velocity_limit)}")
        check_choice(self.on_limit, ON_LIMIT, "arm.on_limit")
        if self.on_limit == "saturate" and not self.limits:
            raise ConfigError("arm.on_limit: 'saturate' needs the limit-aware IK (limits on, not --no-limits)")
        if self.urdf and not Path(self.urdf).is_file():
            raise ConfigError(f"arm.urdf: robot description {self.urdf} does not exist")
        if self.lookahead is not None and not self.lookahead > 0:
            raise ConfigError(f"arm.lookahead: must be > 0 s, got {show(self.lookahead)}")
        return self
