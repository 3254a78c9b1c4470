"""The object surface as data: its kind, its shape parameters, its pose and its motion (surfaces/ builds it).

The surface frame S: a plane is z_S = 0 with its normal -z_S pointing away from the camera, which sees it from
+z_S (the paper's convention n = (A, B, C) with C > 0 in the camera frame at the goal). The default pose is the
identity: the world plane z_W = 0 with normal -z_W of every built-in scenario.
"""

import dataclasses as dc
import math

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from ..errors import ConfigError
from ..validation import check_fields

#: Every kind the configuration knows; only IMPLEMENTED_KINDS have a class in surfaces/.
KINDS = ("plane", "sphere", "cylinder", "mesh")
#: The kinds a run accepts (surfaces.SURFACES registers one class for each).
IMPLEMENTED_KINDS = ("plane",)
#: The shape fields each kind uses; the others must keep their defaults.
KIND_FIELDS = {
    "plane": (),
    "sphere": ("radius", "concave"),
    "cylinder": ("radius", "concave", "axis"),
    "mesh": ("file",),
}


@dc.dataclass
class MotionKeyframes:
    """Keyframes of the surface motion: X_S0S(t) interpolated by Drake's ``PiecewisePose.MakeLinear``.

    ``times`` (s, strictly increasing, >= 0, at least 2), ``xyz`` (m) and ``rpy_deg`` (RollPitchYaw, deg): one
    row of 3 numbers per time, the pose of S relative to its pose at t = 0 (``SurfaceConfig.xyz``/``rpy_deg``),
    like the twist: X_WS(t) = X_WS(0) X_S0S(t). Position linear, rotation slerped between keyframes; the first
    keyframe is held before ``times[0]``, the last after ``times[-1]``.
    """

    times: list[float] = dc.field(default_factory=list)
    xyz: list[list[float]] = dc.field(default_factory=list)
    rpy_deg: list[list[float]] = dc.field(default_factory=list)

    def validate(self, prefix: str = "surface.motion.keyframes.") -> "MotionKeyframes":
        """ConfigError naming the field: >= 2 finite, strictly increasing times >= 0; one finite 3-row each."""
        t = self.times
        if len(t) < 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in t):
            raise ConfigError(f"{prefix}times: takes at least 2 finite times (s), got {t}")
        if t[0] < 0 or any(b <= a for a, b in zip(t, t[1:])):
            raise ConfigError(f"{prefix}times: must be >= 0 s and strictly increasing, got {t}")
        for name in ("xyz", "rpy_deg"):
            rows = getattr(self, name)
            if len(rows) != len(t):
                raise ConfigError(f"{prefix}{name}: takes one row per time ({len(t)}), got {len(rows)}")
            for i, row in enumerate(rows):
                if len(row) != 3 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in row):
                    raise ConfigError(f"{prefix}{name}[{i}]: takes 3 finite numbers, got {row}")
        return self

    def is_still(self) -> bool:
        """True when every keyframe is the identity (no displacement)."""
        return not any(any(r) for r in self.xyz) and not any(any(r) for r in self.rpy_deg)


@dc.dataclass
class SurfaceMotion:
    """Motion of the surface frame S in the world: a constant twist, or keyframes (one of them).

    ``twist`` = (w_x, w_y, w_z, v_x, v_y, v_z): angular (rad/s) then translational (m/s) velocity of S,
    expressed in S (Drake's SpatialVelocity order, body frame): X_WS(t) = X_WS(0) exp(t [twist]^). Zeros: a
    still surface. ``keyframes`` (MotionKeyframes): X_WS(t) = X_WS(0) X_S0S(t), interpolated between poses.
    """

    twist: list[float] = dc.field(default_factory=lambda: [0.0] * 6)
    keyframes: MotionKeyframes | None = None

    def is_still(self) -> bool:
        """True when every twist component is zero and there are no keyframes that move."""
        return not any(self.twist) and (self.keyframes is None or self.keyframes.is_still())

    def validate(self, prefix: str = "surface.motion.") -> "SurfaceMotion":
        """ConfigError unless ``twist`` is 6 finite numbers and ``keyframes`` (if given) are valid, not both."""
        if len(self.twist) != 6 or not all(math.isfinite(v) for v in self.twist):
            raise ConfigError(f"{prefix}twist: takes 6 finite numbers (w_x, w_y, w_z rad/s, v_x, v_y, v_z m/s)")
        if self.keyframes is not None:
            if any(self.twist):
                raise ConfigError(f"{prefix}keyframes: give either a twist or keyframes, not both")
            self.keyframes.validate(prefix + "keyframes.")
        return self


@dc.dataclass
class SurfaceConfig:
    """The surface the lasers hit: ``kind`` (plane | sphere | cylinder | mesh), shape, pose X_WS and motion.

    Attributes:
        kind: the surface class (surfaces.make_surface); only ``plane`` is implemented.
        radius: sphere and cylinder radius (m).
        concave: sphere and cylinder seen from inside.
        axis: cylinder axis in S (unit vector after normalization).
        file: mesh file.
        xyz, rpy_deg: pose of S in the reference frame of the scene (the world of the free camera, the panel frame
            P of the arm), rpy as Drake's RollPitchYaw (deg).
        motion: the motion of S (SurfaceMotion: a constant twist or keyframes).
    """

    kind: str = "plane"
    radius: float = 0.0
    concave: bool = False
    axis: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 1.0])
    file: str = ""
    xyz: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    rpy_deg: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    motion: SurfaceMotion = dc.field(default_factory=SurfaceMotion)

    def X_RS(self) -> RigidTransform:
        """Pose of S in the reference frame R of the scene (world or panel) at t = 0."""
        return RigidTransform(RollPitchYaw(np.radians(self.rpy_deg)), np.asarray(self.xyz, float))

    def is_default_pose(self) -> bool:
        """True for the identity pose and no motion (the scene's reference plane itself)."""
        return not any(self.xyz) and not any(self.rpy_deg) and self.motion.is_still()

    def validate(self, prefix: str = "surface.") -> "SurfaceConfig":
        """ConfigError naming the field: kind known and implemented, shape fields of that kind, pose, motion."""
        check_fields(self, prefix)
        if self.kind not in KINDS:
            raise ConfigError(f"{prefix}kind: unknown kind {self.kind!r}; choose one of {', '.join(KINDS)}")
        if self.kind not in IMPLEMENTED_KINDS:
            raise ConfigError(
                f"{prefix}kind: {self.kind!r} is not implemented; implemented: {', '.join(IMPLEMENTED_KINDS)}"
            )
        defaults = SurfaceConfig()
        for name in ("radius", "concave", "axis", "file"):
            if name not in KIND_FIELDS[self.kind] and getattr(self, name) != getattr(defaults, name):
                users = ", ".join(k for k, used in KIND_FIELDS.items() if name in used)
                raise ConfigError(f"{prefix}{name}: not used by kind {self.kind!r} (only by {users})")
        self._check_shape(prefix)
        for name in ("xyz", "rpy_deg"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(a) for a in v):
                raise ConfigError(f"{prefix}{name}: takes 3 finite numbers, got {v}")
        self.motion.validate(prefix + "motion.")
        return self

    def _check_shape(self, prefix: str) -> None:
        """The shape fields of the kind: radius > 0, axis nonzero, file given."""
        used = KIND_FIELDS[self.kind]
        if "radius" in used and not (math.isfinite(self.radius) and self.radius > 0):
            raise ConfigError(f"{prefix}radius: must be > 0 m for kind {self.kind!r}, got {self.radius}")
        if "axis" in used and (len(self.axis) != 3 or not np.all(np.isfinite(self.axis)) or not any(self.axis)):
            raise ConfigError(f"{prefix}axis: takes 3 finite numbers, not all zero, got {self.axis}")
        if "file" in used and not self.file:
            raise ConfigError(f"{prefix}file: a mesh file is required for kind {self.kind!r}")
