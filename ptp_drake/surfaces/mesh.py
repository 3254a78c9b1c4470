"""A triangle mesh read from a file (trimesh, the ``meshes`` extra), given in S in metres.

The ray intersection is trimesh's (the first triangle each ray meets, float). The spot itself is then computed on
the plane of that triangle with the plane's formula, which is generic over float and AutoDiffXd: the mesh is
piecewise planar, so this is exact at the spot and its derivative is the hit triangle's (what Drake's Linearize and
the AutoDiffXd systems get). A ray that crosses to another triangle under a perturbation is seen at the next
evaluation, as for any piecewise surface.
"""

from __future__ import annotations

import numpy as np

from ..config.surface import load_mesh
from ..scalar import value
from .base import Pose, Surface, register_surface
from .quadric import _dot, _rot, _rot_T


@register_surface
class Mesh(Surface):
    """The triangles of ``config.file`` in S; the camera sees the first one each ray meets."""

    kind = "mesh"

    def __init__(self, config, X_WR=None):
        super().__init__(config, X_WR)
        self.mesh = load_mesh(config.file)
        from trimesh.ray.ray_triangle import RayMeshIntersector

        self._rays = RayMeshIntersector(self.mesh)
        self.n_S = np.asarray(self.mesh.face_normals, float)
        self.v_S = np.asarray(self.mesh.vertices, float)[np.asarray(self.mesh.faces)[:, 0]]  # a vertex per face

    def faces_hit(self, X_WS: Pose, X_WF: Pose, p_FO, u_F) -> np.ndarray:
        """(..., k) index of the first triangle each ray meets (-1: none), from the float values."""
        R_WS, p_WS, R_WF, p_WF = (value(a) for a in (X_WS.R, X_WS.p, X_WF.R, X_WF.p))
        p_FO, u_F = value(p_FO), value(u_F)
        shape = np.broadcast_shapes(p_FO.shape[:-1], u_F.shape[:-1], R_WS.shape[:-2] + (1,), R_WF.shape[:-2] + (1,))
        R_SF = np.swapaxes(R_WS, -1, -2) @ R_WF
        p_SF = _rot_T(R_WS, p_WF - p_WS)
        o_S = np.broadcast_to(_rot(R_SF[..., None, :, :], p_FO) + p_SF[..., None, :], shape + (3,)).reshape(-1, 3)
        d_S = np.broadcast_to(_rot(R_SF[..., None, :, :], u_F), shape + (3,)).reshape(-1, 3)
        tri = self._rays.intersects_first(o_S, d_S)
        return np.asarray(tri, int).reshape(shape)

    def face_planes(self, X_WS: Pose, X_WF: Pose, faces: np.ndarray):
        """(n_F, d_F) (..., k, 3), (..., k) of the planes n . p + d = 0 of ``faces`` in F (generic)."""
        n_S, v_S = self.n_S[faces], self.v_S[faces]
        R_W = np.asarray(X_WS.R)[..., None, :, :] if np.ndim(X_WS.R) > 2 else X_WS.R
        n_W = _rot(R_W, n_S)
        v_W = _rot(R_W, v_S) + (np.asarray(X_WS.p)[..., None, :] if np.ndim(X_WS.p) > 1 else X_WS.p)
        R_F = np.asarray(X_WF.R)[..., None, :, :] if np.ndim(X_WF.R) > 2 else X_WF.R
        p_F = np.asarray(X_WF.p)[..., None, :] if np.ndim(X_WF.p) > 1 else X_WF.p
        n_F = _rot_T(R_F, n_W)
        v_F = _rot_T(R_F, v_W - p_F)
        return n_F, -_dot(n_F, v_F)

    def intersect_reach(self, X_WS: Pose, X_WF: Pose, p_FO, u_F) -> tuple[np.ndarray, np.ndarray]:
        """(p_FS (..., k, 3), reach (...)): the spots on the hit triangles' planes; reach: every ray of the row hits
        a triangle in front of F (z_F > 0)."""
        faces = self.faces_hit(X_WS, X_WF, p_FO, u_F)
        n_F, d_F = self.face_planes(X_WS, X_WF, np.maximum(faces, 0))
        den = _dot(n_F, u_F)
        hit = (faces >= 0) & (np.abs(value(den)) > 1e-300)
        den = np.where(hit, den, 1.0) if np.asarray(den).dtype != object else den
        mu = -(_dot(n_F, p_FO) + d_F) / den
        p = np.asarray(p_FO) + mu[..., None] * np.asarray(u_F)
        ok = hit & (value(mu) > 0.0) & (value(p[..., 2]) > 0.0)
        return p, np.all(ok, axis=-1)

    def miss_message(self) -> str:
        """A ray misses the mesh (named by its file)."""
        return f"a ray misses the mesh {self.config.file!r}"

    def normal(self, X_WS: Pose, X_WF: Pose, p_F: np.ndarray) -> np.ndarray:
        """The hit triangle's normal at the points p_F, pointing away from the origin of F (the camera's side).

        The triangle is the first one met by the ray from the origin of F through p_F."""
        p_F = np.asarray(p_F)
        p = p_F[..., None, :]  # one ray per point
        u = p / np.sqrt(_dot(p, p))[..., None]
        faces = self.faces_hit(X_WS, X_WF, np.zeros(np.shape(u)), u)
        n_F, _ = self.face_planes(X_WS, X_WF, np.maximum(faces, 0))
        flip = np.where(value(_dot(n_F, p)) < 0.0, -1.0, 1.0)
        return (n_F * flip[..., None])[..., 0, :]
