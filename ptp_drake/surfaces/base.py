"""The surface interface, its pose type and the registry (the extension point for the object the lasers hit).

A surface knows its pose X_WS(t) (the pose at t = 0 composed with its motion: a constant twist or keyframes),
where rays meet it, its normal at a point, and whether it is planar; a planar surface also gives its plane (n, d) in any frame, which the
paper's plane features and the stability analysis use. The systems and builders ask the surface, never which
kind it is. A new surface is one subclass registered with :func:`register_surface` (and its kind listed in
config.surface.IMPLEMENTED_KINDS). Every method is generic over float and AutoDiffXd arrays (the plane also over
symbolic Expression where the plane formulas are) and over a leading batch axis.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pydrake.math import RigidTransform

from ..camera import pose_to_vector, vector_to_pose
from ..config.surface import IMPLEMENTED_KINDS, SurfaceConfig
from ..errors import ConfigError, ServoTermination
from .motion import SurfaceMotionModel


class Pose(NamedTuple):
    """A pose X_AB as arrays: R_AB (3, 3) or (N, 3, 3) and p_AB (3,) or (N, 3), of any scalar type."""

    R: np.ndarray
    p: np.ndarray

    @staticmethod
    def identity() -> Pose:
        """The identity pose (float)."""
        return Pose(np.eye(3), np.zeros(3))

    @staticmethod
    def from_rigid(X: RigidTransform) -> Pose:
        """The pose of a float RigidTransform."""
        return Pose(X.rotation().matrix(), X.translation())

    @staticmethod
    def from_vector(v: np.ndarray) -> Pose:
        """The pose of a 12-vector port (R column-major, then p)."""
        return Pose(*vector_to_pose(np.asarray(v)))

    def to_vector(self) -> np.ndarray:
        """The 12-vector of a pose port (X_WC, X_WS)."""
        return pose_to_vector(self.R, self.p)


class Surface:
    """Interface of a surface: shape in its frame S, pose X_WS(t), ray intersection, normal, capabilities.

    Class attributes: ``kind`` (config.surface.SurfaceConfig.kind) and the capability ``is_planar`` (:meth:`plane`
    is implemented: the plane features, the interaction matrices at a plane and the stability analysis apply).
    Instance attributes: ``config``, ``X_WS0`` (the pose at t = 0), ``motion`` (surfaces.motion.SurfaceMotionModel),
    ``twist`` ((w, v) in S, rad/s and m/s; zeros with keyframes) and ``moving`` (the pose depends on time).
    """

    kind: str = ""
    is_planar: bool = False

    def __init__(self, config: SurfaceConfig, X_WR: RigidTransform | None = None):
        """The surface of ``config``, whose pose is given in the frame R at X_WR (None: the world)."""
        if config.kind != self.kind:
            raise ConfigError(f"surface.kind: {config.kind!r} given to the {self.kind!r} surface")
        self.config = config.validate()
        X_WS0 = config.X_RS() if X_WR is None else X_WR @ config.X_RS()
        self.X_WS0 = Pose.from_rigid(X_WS0)
        self.motion = SurfaceMotionModel(config.motion, self.X_WS0.R, self.X_WS0.p)
        self.twist, self.moving = self.motion.twist, self.motion.moving

    def is_reference_plane(self) -> bool:
        """True for the still plane z = 0 of the scene's reference frame (what the rendered scene draws and the
        batched routes assume)."""
        return self.is_planar and self.config.is_default_pose()

    def pose(self, t) -> Pose:
        """X_WS(t) = X_WS(0) X_S0S(t) (surfaces.motion: exp(t [twist]^) or the keyframes); t a float, AutoDiffXd
        or a float array (N,)."""
        if not self.moving:
            return self.X_WS0
        return Pose(*self.motion.pose(t))

    def intersect(self, X_WS: Pose, X_WF: Pose, p_FO: np.ndarray, u_F: np.ndarray) -> np.ndarray:
        """Points p_FS (..., k, 3) where the rays p_FO + mu u_F (mu > 0; (..., k, 3) each, in frame F) meet the surface.

        Raises:
            ServoTermination('laser_missed_plane') where a ray misses the surface or meets it behind the frame F
            (z_F <= 0, the camera's image side).

        The default raises where :meth:`intersect_reach` says a ray does not reach (the curved surfaces); the plane
        overrides it.
        """
        p, reach = self.intersect_reach(X_WS, X_WF, p_FO, u_F)
        if not np.all(reach):
            where = "" if np.ndim(reach) == 0 else f"batch row {int(np.flatnonzero(~np.asarray(reach))[0])}: "
            raise ServoTermination("laser_missed_plane", f"{where}{self.miss_message()}")
        return p

    def miss_message(self) -> str:
        """What :meth:`intersect` says when a ray does not reach the surface."""
        return f"a ray does not reach the {self.kind}"

    def intersect_reach(self, X_WS: Pose, X_WF: Pose, p_FO, u_F) -> tuple[np.ndarray, np.ndarray]:
        """(p_FS (..., k, 3), reach (...)): :meth:`intersect` without raising; ``reach`` is False on the rows where
        it would raise (their points are meaningless). Curved surfaces; the plane has ``Plane.intersect_batch``."""
        raise NotImplementedError

    def normal(self, X_WS: Pose, X_WF: Pose, p_F: np.ndarray) -> np.ndarray:
        """Unit normal n_F (..., 3) at the surface points p_F (..., 3), pointing away from the side the camera sees."""
        raise NotImplementedError

    def plane(self, X_WS: Pose, X_WF: Pose | None = None):
        """(n_F, d_F) of the plane n_F . p_F + d_F = 0 in frame F (None: the world); planar surfaces only."""
        raise ConfigError(f"surface.kind: {self.kind!r} is not planar (the plane features need a planar surface)")

    def on_axis(self, X_WS: Pose, X_WC: Pose) -> tuple[float, np.ndarray] | None:
        """(Z, n_C): the distance along the optical axis z_C to the surface and the surface normal there, in C
        (float poses); None when the axis misses the surface."""
        try:
            p = self.intersect(X_WS, X_WC, np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]))
        except ServoTermination:
            return None
        p = np.asarray(p, float)[0]
        return float(p[2]), np.asarray(self.normal(X_WS, X_WC, p), float)


#: The registered surfaces by kind.
SURFACES: dict[str, type[Surface]] = {}


def register_surface(cls: type[Surface]) -> type[Surface]:
    """Class decorator: make ``cls`` the surface of ``cls.kind`` (which config.surface must list as implemented)."""
    if cls.kind not in IMPLEMENTED_KINDS:
        raise ConfigError(f"surface {cls.__name__}: kind {cls.kind!r} is not in config.surface.IMPLEMENTED_KINDS")
    SURFACES[cls.kind] = cls
    return cls


def make_surface(config: SurfaceConfig | None = None, X_WR: RigidTransform | None = None) -> Surface:
    """The surface of ``config`` (validated; None: the default plane), its pose given in the frame at X_WR."""
    config = SurfaceConfig() if config is None else config.validate()
    try:
        cls = SURFACES[config.kind]
    except KeyError:
        raise ConfigError(
            f"surface.kind: no surface class for {config.kind!r}; registered: {', '.join(SURFACES)}"
        ) from None
    return cls(config, X_WR)
