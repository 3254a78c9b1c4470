"""Area and angles of the image quadrilateral: s = (a_n, alpha13n, alpha24n) (Section 7, eqs. 87-101)."""

from __future__ import annotations

import numpy as np

from ..errors import ServoTermination
from ..scalar import value
from .base import FeatureSet, register_feature_set


def _area(x1, y1, x2, y2, x3, y3, x4, y4):
    """Area of the quadrilateral (eq. 87) from the coordinates (scalars or arrays of a batch)."""
    return 0.5 * ((x3 - x1) * (y4 - y2) + (x2 - x4) * (y3 - y1))


def _angle_terms(u, v):
    """(N, M) = (u x v, u . v) of two segments (last axis: x, y); the angle is arctan2(N, M) (eq. 93)."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0], u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]


def _angle_neighbours(j):
    """(k, i) of vertex j: k = j - 1, i = j + 1 (cyclic), see :func:`_vertex_angle`."""
    return (j - 1) % 4, (j + 1) % 4


def _polygon_area(p):
    """Area a of the quadrilateral of the four points (eq. 87) and da/dx (8)."""
    (x1, y1), (x2, y2), (x3, y3), (x4, y4) = p
    a = _area(x1, y1, x2, y2, x3, y3, x4, y4)
    da = 0.5 * np.array([-(y4 - y2), -(x2 - x4), (y3 - y1), -(x3 - x1), (y4 - y2), (x2 - x4), -(y3 - y1), (x3 - x1)])
    return a, da


def _vertex_angle(p, j):
    """Angle alpha_j between segments l_jk and l_ji (eq. 93) and its gradient (8).

    k = j - 1 and i = j + 1 (cyclic; the points are in counter-clockwise order),
    so every angle is -90 deg when the camera is parallel to the plane. Fig. 14
    does not fix the orientation; this one reproduces the signs of eqs. 100/106
    (the opposite one flips both rows).
    """
    k, i = _angle_neighbours(j)
    u = p[k] - p[j]
    v = p[i] - p[j]
    N, M = _angle_terms(u, v)
    den = N * N + M * M
    d_u = (M * np.array([v[1], -v[0]]) - N * v) / den
    d_v = (M * np.array([-u[1], u[0]]) - N * u) / den
    grad = np.zeros(8, dtype=np.result_type(d_u, d_v))
    grad = grad + 0.0 * den
    grad[2 * k : 2 * k + 2] += d_u
    grad[2 * i : 2 * i + 2] += d_v
    grad[2 * j : 2 * j + 2] -= d_u + d_v
    return np.arctan2(N, M), grad


@register_feature_set
class AreaAnglesFeatures(FeatureSet):
    """s = (a_n, alpha13n, alpha24n) = (1, alpha13, alpha24) / sqrt(a) (eqs. 87-99)."""

    name = "area-angles"
    label = "s = (a_n, α13n, α24n) (eq. 101)"
    symbol = "(a_n, α13n, α24n)"
    layouts = "cross"
    paper_table2 = {"local": "✓", "t": "✓", "rx": "✓", "ry": "✓", "rz": "✓", "K": "✓", "global": "?"}

    def _parts(self, x):
        """Area, its gradient and the four vertex angles; singular_features if the area is not positive."""
        p = x.reshape(4, 2)
        a, da = _polygon_area(p)
        if float(value(a)) <= 0.0:
            raise ServoTermination("singular_features", f"image polygon area {float(value(a)):.3g} is not positive")
        al = [_vertex_angle(p, j) for j in range(4)]
        return a, da, al

    batched = True

    @staticmethod
    def _features(a, alpha):
        """(a_n, alpha13n, alpha24n) from the area and the four vertex angles (eqs. 97-99)."""
        r = 1.0 / np.sqrt(a)
        return [r, (alpha[0] - alpha[2]) * r, (alpha[1] - alpha[3]) * r]

    def value(self, x, ctx):
        """(1, alpha13, alpha24) / sqrt(a) (eq. 101)."""
        a, _, al = self._parts(x)
        return np.array(self._features(a, [angle for angle, _ in al]))

    def value_batch(self, x, ctx):
        """Eq. 101 for N images; singular where the area is not positive."""
        p = np.asarray(x, float).reshape(-1, 4, 2)
        a = _area(*p.reshape(-1, 8).T)
        singular = ~(a > 0.0)
        alpha = []
        for j in range(4):
            k, i = _angle_neighbours(j)
            alpha.append(np.arctan2(*_angle_terms(p[:, k] - p[:, j], p[:, i] - p[:, j])))
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.stack(self._features(np.where(singular, 1.0, a), alpha), axis=-1), singular

    def jacobian(self, x, ctx):
        """Analytic ds/dx from the area and angle gradients."""
        a, da, al = self._parts(x)
        r = 1.0 / np.sqrt(a)
        dr = -0.5 * r / a * da
        a13, a24 = al[0][0] - al[2][0], al[1][0] - al[3][0]
        d13, d24 = al[0][1] - al[2][1], al[1][1] - al[3][1]
        return np.vstack([dr, r * d13 + a13 * dr, r * d24 + a24 * dr])

    def translation_region(self, tx, ty, L):
        """Stable for every offset (eq. 111)."""
        tx, ty = np.broadcast_arrays(np.asarray(tx, float), np.asarray(ty, float))
        return np.ones(tx.shape, bool)
