"""The plane z_S = 0 with normal n_S = -z_S (the paper's object plane, eqs. 3, 8, 20)."""

from __future__ import annotations

import numpy as np

from ..config.layout import MIN_LASERS
from ..errors import ServoTermination
from ..geometry import intersect_plane, intersect_plane_batch, plane_in_camera
from .base import Pose, Surface, register_surface


@register_surface
class Plane(Surface):
    """The plane n_S . p_S + d_S = 0, n_S = (0, 0, -1), d_S = 0: z_S = 0 seen from +z_S.

    The formulas are geometry.plane_in_camera (eq. 3) and geometry.intersect_plane (eqs. 8, 20).
    """

    kind = "plane"
    is_planar = True
    n_S = np.array([0.0, 0.0, -1.0])
    d_S = 0.0

    def plane(self, X_WS: Pose, X_WF: Pose | None = None):
        """(n_F, d_F): n_W = R_WS n_S, d_W = d_S - n_W . p_WS, then eq. 3 in F (geometry.plane_in_camera)."""
        n_W = X_WS.R @ self.n_S
        d_W = self.d_S - (n_W @ X_WS.p if np.ndim(n_W) == 1 and np.ndim(X_WS.p) == 1 else np.sum(n_W * X_WS.p, axis=-1))
        if X_WF is None:
            return n_W, d_W
        return plane_in_camera(np.asarray(X_WF.R), np.asarray(X_WF.p), n_W, d_W)

    def intersect(self, X_WS: Pose, X_WF: Pose, p_FO: np.ndarray, u_F: np.ndarray) -> np.ndarray:
        """The spots of eq. 20 of N rays (geometry.intersect_plane; over a batch, or for fewer rays than a sensor has,
        geometry.intersect_plane_batch)."""
        n_F, d_F = self.plane(X_WS, X_WF)
        if np.ndim(n_F) == 1 and np.ndim(p_FO) == 2 and np.ndim(u_F) == 2 and len(p_FO) >= MIN_LASERS:
            return intersect_plane(n_F, d_F, p_FO, u_F)  # a sensor's N rays: each laser checked and named
        p_FS, reach = self.intersect_batch(n_F, d_F, p_FO, u_F)
        if not np.all(reach):
            i = int(np.flatnonzero(~reach)[0])
            raise ServoTermination("laser_missed_plane", f"batch row {i}: a ray does not reach the plane")
        batched = np.ndim(n_F) > 1 or np.ndim(p_FO) > 2 or np.ndim(u_F) > 2
        return p_FS if batched else p_FS[0]

    @staticmethod
    def intersect_batch(n_F, d_F, p_FO, u_F) -> tuple[np.ndarray, np.ndarray]:
        """(p_FS (N, k, 3), reach (N,)) for planes (n_F, d_F) and rays broadcast to one leading batch axis N."""
        n_F, d_F, p_FO, u_F = (np.asarray(a) for a in (n_F, d_F, p_FO, u_F))
        N = int(np.prod(np.broadcast_shapes(n_F.shape[:-1], d_F.shape, p_FO.shape[:-2], u_F.shape[:-2]) or (1,)))
        k = np.shape(p_FO)[-2]
        n_F, d_F = np.broadcast_to(n_F, (N, 3)), np.broadcast_to(d_F, (N,))
        p_FO, u_F = np.broadcast_to(p_FO, (N, k, 3)), np.broadcast_to(u_F, (N, k, 3))
        return intersect_plane_batch(n_F, d_F, p_FO, u_F)

    def normal(self, X_WS: Pose, X_WF: Pose, p_F: np.ndarray) -> np.ndarray:
        """n_F of :meth:`plane`, the same at every point."""
        n_F = self.plane(X_WS, X_WF)[0]
        p_F = np.asarray(p_F)
        extra = p_F.ndim - np.ndim(n_F)
        return np.broadcast_to(np.reshape(n_F, np.shape(n_F)[:-1] + (1,) * extra + (3,)), p_F.shape)
