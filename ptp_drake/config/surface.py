"""The object surface as data: its kind, its shape parameters, its pose and its motion (surfaces/ builds it).

The surface frame S: a plane is z_S = 0 with its normal -z_S pointing away from the camera, which sees it from
+z_S (the paper's convention n = (A, B, C) with C > 0 in the camera frame at the goal). The default pose is the
identity: the world plane z_W = 0 with normal -z_W of every built-in scenario. A curved surface (sphere, cylinder)
touches that plane at the origin of S with the same normal there: its centre (or axis) is at z_S = -radius (convex)
or +radius (concave, the camera sees the inside). A mesh is given in S, in metres.
"""

import dataclasses as dc
import functools
import math
import os

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from ..errors import ConfigError
from ..validation import check_fields

#: Every kind the configuration knows; only IMPLEMENTED_KINDS have a class in surfaces/.
KINDS = ("plane", "sphere", "cylinder", "mesh")
#: The kinds a run accepts (surfaces.SURFACES registers one class for each).
IMPLEMENTED_KINDS = ("plane", "sphere", "cylinder", "mesh")
#: The cylinder's axis letters: the axis of S it runs along (``y``: the arm of lasers 1 and 3 at the start pose,
#: ``x``: the arm of lasers 2 and 4).
CYLINDER_AXES = ("x", "y")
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
        kind: the surface class (surfaces.make_surface).
        radius: sphere and cylinder radius (m).
        concave: sphere and cylinder seen from inside.
        axis: the cylinder's axis, ``x`` or ``y`` of S (CYLINDER_AXES).
        file: mesh file (any format trimesh reads: STL, OBJ, PLY, ...), in S, metres; relative to the working
            directory.
        xyz, rpy_deg: pose of S in the reference frame of the scene (the world of the free camera, the panel frame
            P of the arm), rpy as Drake's RollPitchYaw (deg).
        motion: the motion of S (SurfaceMotion: a constant twist or keyframes).
    """

    kind: str = "plane"
    radius: float = 0.0
    concave: bool = False
    axis: str = "y"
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
        """The shape fields of the kind: radius > 0 (finite), axis x or y, the mesh file given and present."""
        used = KIND_FIELDS[self.kind]
        if "radius" in used and not (isinstance(self.radius, (int, float)) and 0 < self.radius < math.inf):
            raise ConfigError(
                f"{prefix}radius: must be a finite number > 0 m for kind {self.kind!r}, got {self.radius}"
            )
        if "axis" in used and self.axis not in CYLINDER_AXES:
            raise ConfigError(
                f"{prefix}axis: must be x or y (the axis of S the cylinder runs along), got {self.axis!r}"
            )
        if "file" in used and not self.file:
            raise ConfigError(f"{prefix}file: a mesh file is required for kind {self.kind!r}")
        if "file" in used and not os.path.isfile(self.file):
            raise ConfigError(f"{prefix}file: mesh file {self.file!r} does not exist")
        if "file" in used:
            load_mesh(self.file, prefix)


def load_mesh(path: str, prefix: str = "surface."):
    """The trimesh.Trimesh of the mesh file ``path`` (ConfigError naming the field if it does not parse, has no
    triangle or a non-finite vertex); read once per file version (path, size, modification time)."""
    st = os.stat(path)
    return _load_mesh(os.path.abspath(path), st.st_size, st.st_mtime_ns, prefix)


@functools.lru_cache(maxsize=8)
def _load_mesh(path: str, size: int, mtime_ns: int, prefix: str):
    try:
        import trimesh
    except ImportError:
        raise ConfigError(f"{prefix}file: mesh surfaces need trimesh (pip install 'ptp_drake[meshes]')") from None
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises ValueError, KeyError, IndexError, ... on a file it cannot read
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{prefix}file: cannot read the mesh {path!r}: {text}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ConfigError(f"{prefix}file: {path!r} holds no triangle (not a mesh trimesh can read)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ConfigError(f"{prefix}file: {path!r} has non-finite vertices")
    return mesh


def load_surface(path) -> SurfaceConfig:
    """The SurfaceConfig of a YAML file (``--surface FILE.yaml``): its fields, or one ``surface:`` mapping holding
    them (a scenario's block copied as is); validated. ConfigError naming the file on a bad one."""
    from pydrake.common.yaml import yaml_dump, yaml_load, yaml_load_typed

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ConfigError(f"surface: file {path!r} does not exist")
    try:
        data = yaml_load(filename=path)
        if isinstance(data, dict) and set(data) == {"surface"}:
            data = data["surface"]
        cfg = yaml_load_typed(schema=SurfaceConfig, data=yaml_dump(data), defaults=SurfaceConfig())
    except Exception as exc:  # Drake raises RuntimeError naming the YAML key
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"surface: cannot read {path}: {text}") from None
    return cfg.validate()


def sphere_depth_offset(radius, baseline):
    """Where a sphere's surface on the optical axis ends with respect to Z* at the goal: -(R - sqrt(R^2 - L^2))
    for a convex sphere (``radius`` > 0), +(|R| - sqrt(R^2 - L^2)) for a concave one (``radius`` < 0).

    Four parallel lasers at L from the axis meet a sphere on a circle: at the desired image that circle is at
    Z*, and the surface on the axis is the sagitta nearer (convex) or farther (concave). Needs |R| >= L.
    """
    R = abs(radius)
    s = R - math.sqrt(R * R - baseline * baseline)
    return -s if radius > 0 else s
