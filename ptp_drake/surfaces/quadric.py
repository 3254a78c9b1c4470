"""Sphere and cylinder: one closed-form ray intersection for both (a sphere is a cylinder with no axis).

Both touch the plane z_S = 0 at the origin of S with its normal -z_S there. Convex (the camera sees the outside):
the centre (a point of the axis) is c_S = (0, 0, -R); concave (the camera sees the inside): c_S = (0, 0, +R).
A cylinder's axis a_S is x_S or y_S (SurfaceConfig.axis).

The ray p + mu u meets the surface where |P (p + mu u - c)|^2 = R^2, P = I (sphere) or I - a a^T (cylinder):
A mu^2 + 2 B mu + C = 0 with A = |P u|^2, B = (P u) . (P d), C = |P d|^2 - R^2, d = p - c. The camera sees the
near root mu = (-B - sqrt(B^2 - A C)) / A on a convex surface and the far one (+ sqrt) on a concave one (the near
wall of a concave part is not there: a bowl, a pipe's inside). The normal pointing away from the camera's side is
(c - p)_perp / R (convex) or (p - c)_perp / R (concave), -z_S at the origin of S in both cases.

Every formula is written once, generic over float and AutoDiffXd arrays and over a leading batch axis.
"""

from __future__ import annotations

import numpy as np

from ..scalar import value
from .base import Pose, Surface, register_surface


def _rot(R, v):
    """R v for R (..., 3, 3) and v (..., 3) (object arrays too)."""
    return (np.asarray(R) @ np.asarray(v)[..., None])[..., 0]


def _rot_T(R, v):
    """R^T v for R (..., 3, 3) and v (..., 3)."""
    return _rot(np.swapaxes(np.asarray(R), -1, -2), v)


def _dot(a, b):
    """a . b over the last axis (object arrays too)."""
    return np.sum(np.asarray(a) * np.asarray(b), axis=-1)


def _perp(v, a_F):
    """The part of v (..., k, 3) orthogonal to the axis a_F (..., 3); v itself when there is no axis (sphere)."""
    if a_F is None:
        return v
    a = np.asarray(a_F)[..., None, :]
    return v - _dot(v, a)[..., None] * a


class Quadric(Surface):
    """A sphere (``axis_S`` None) or a cylinder of radius R, convex or concave (see the module docstring)."""

    def __init__(self, config, X_WR=None):
        super().__init__(config, X_WR)
        self.R = float(config.radius)
        self.sign = 1.0 if config.concave else -1.0  # + sqrt: the far root (concave)
        self.c_S = np.array([0.0, 0.0, self.R if config.concave else -self.R])

    def axis_S(self) -> np.ndarray | None:
        """The unit axis in S (cylinder) or None (sphere)."""
        return None

    def in_frame(self, X_WS: Pose, X_WF: Pose):
        """(c_F, a_F): the centre (a point of the axis) and the axis (None: sphere) in the frame F."""
        p_WC = np.asarray(X_WS.p) + _rot(X_WS.R, self.c_S)
        c_F = _rot_T(X_WF.R, p_WC - np.asarray(X_WF.p))
        a_S = self.axis_S()
        a_F = None if a_S is None else _rot_T(X_WF.R, _rot(X_WS.R, a_S))
        return c_F, a_F

    def roots(self, X_WS: Pose, X_WF: Pose, p_FO, u_F):
        """(mu, disc, A): the root the camera sees, the discriminant B^2 - A C and A, each (..., k)."""
        c_F, a_F = self.in_frame(X_WS, X_WF)
        d = np.asarray(p_FO) - np.asarray(c_F)[..., None, :]
        Pu, Pd = _perp(np.asarray(u_F), a_F), _perp(d, a_F)
        A, B, C = _dot(Pu, Pu), _dot(Pu, Pd), _dot(Pd, Pd) - self.R * self.R
        disc = B * B - A * C
        good = (value(disc) >= 0.0) & (value(A) > 1e-300)
        safe_disc = np.where(good, disc, 1.0) if disc.dtype != object else disc
        safe_A = np.where(good, A, 1.0) if A.dtype != object else A
        if disc.dtype == object and not np.all(good):
            return None, disc, A
        mu = (-B + self.sign * np.sqrt(safe_disc)) / safe_A
        return np.where(good, mu, -1.0) if mu.dtype != object else mu, disc, A

    def intersect_reach(self, X_WS: Pose, X_WF: Pose, p_FO, u_F) -> tuple[np.ndarray, np.ndarray]:
        """(p_FS (..., k, 3), reach (...)): the spots and whether every ray of a row meets the surface in front
        of F (z_F > 0) at mu > 0 (rows that do not reach hold meaningless points)."""
        mu, disc, A = self.roots(X_WS, X_WF, p_FO, u_F)
        if mu is None:
            shape = np.shape(disc)[:-1]
            return np.zeros(np.shape(disc) + (3,)), np.zeros(shape, bool)
        p = np.asarray(p_FO) + mu[..., None] * np.asarray(u_F)
        ok = (value(mu) > 0.0) & (value(p[..., 2]) > 0.0)
        return p, np.all(ok, axis=-1)

    def normal(self, X_WS: Pose, X_WF: Pose, p_F: np.ndarray) -> np.ndarray:
        """(p - c)_perp / R times -1 (convex) or +1 (concave): away from the side the camera sees."""
        c_F, a_F = self.in_frame(X_WS, X_WF)
        p_F = np.asarray(p_F)
        extra = p_F.ndim - np.ndim(c_F)
        c = np.reshape(c_F, np.shape(c_F)[:-1] + (1,) * extra + (3,))
        d = p_F - c
        if a_F is not None:
            a = np.reshape(a_F, np.shape(a_F)[:-1] + (1,) * extra + (3,))
            d = d - _dot(d, a)[..., None] * a
        return (self.sign / self.R) * d


@register_surface
class Sphere(Quadric):
    """The sphere of radius R touching the plane z_S = 0 at the origin of S (see the module docstring)."""

    kind = "sphere"


@register_surface
class Cylinder(Quadric):
    """The cylinder of radius R along x_S or y_S, touching the plane z_S = 0 along that axis."""

    kind = "cylinder"

    def axis_S(self) -> np.ndarray:
        """x_S or y_S (SurfaceConfig.axis)."""
        return np.eye(3)[{"x": 0, "y": 1}[self.config.axis]]
