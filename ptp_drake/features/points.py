"""Image-point features: s = (y1, x2, y3, x4) (eq. 55) and their combination f (eq. 74).

For any other layout, ``points`` takes of each laser's spot its coordinate along the laser's epipolar line (the
direction its spot moves with depth, from the context sensor's rays), which is y1, x2, y3, x4 for the cross.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from .base import FeatureContext, FeatureSet, epipolar_directions, register_feature_set


@register_feature_set
class PointsFeatures(FeatureSet):
    """s = (y1, x2, y3, x4), eq. 55; k = 4 > m = 3 with W of eq. 56."""

    name = "points"
    label = "s = (y1, x2, y3, x4) (eq. 55)"
    symbol = "(y1, x2, y3, x4)"
    k = 4
    paper_table2: dict | None = {
        "local": "✓",
        "t": "tx²+ty²<2L²",
        "rx": "✓",
        "ry": "✓",
        "rz": "✓",
        "K": "✓",
        "global": "?",
    }
    _idx = (1, 2, 5, 6)
    batched = True
    layouts = "any"

    def prepare(self, ctx: FeatureContext) -> FeatureContext:
        """For a layout other than the paper's cross: each used laser's epipolar direction (:func:`epipolar_directions`
        of ``ctx.sensor``) into ``ctx.constants["epipolar"]`` = (d, used), and k = the number of lasers used."""
        self.k = type(self).k  # the cross's, unless this context's layout sizes it
        if not ctx.paper_cross:
            d, used = epipolar_directions(ctx.sensor.p_CO, ctx.sensor.u_C)
            if len(used) < self.m:
                raise ConfigError(
                    f"features {self.name}: needs {self.m} lasers whose spot moves with depth; the sensor model "
                    f"({ctx.sensor.name}) has {len(used)} of its {ctx.sensor.n_lasers} (the others meet the camera centre)"
                )
            ctx.constants["epipolar"] = (d, used)
            self.k = len(used)
        return ctx

    @staticmethod
    def _epipolar(ctx):
        """(d, used) prepared by :meth:`prepare`, or None (the cross: the coordinates y1, x2, y3, x4)."""
        return None if ctx is None or ctx.paper_cross else ctx.constants["epipolar"]

    def value(self, x, ctx):
        """The four selected coordinates (the cross); each used laser's coordinate along its epipolar line."""
        ep = self._epipolar(ctx)
        if ep is None:
            xf = x.reshape(8)
            return np.array([xf[i] for i in self._idx])
        d, used = ep
        p = x.reshape(-1, 2)
        return np.array([d[r, 0] * p[i, 0] + d[r, 1] * p[i, 1] for r, i in enumerate(used)])

    def value_batch(self, x, ctx):
        """The coordinates of :meth:`value` for M images (never singular)."""
        x = np.asarray(x, float)
        ep = self._epipolar(ctx)
        if ep is None:
            return x.reshape(-1, 8)[:, list(self._idx)], np.zeros(len(x), bool)
        d, used = ep
        return np.einsum("mkj,kj->mk", x[:, used, :], d), np.zeros(len(x), bool)

    def jacobian(self, x, ctx):
        """Constant selection (the cross) or projection matrix onto the epipolar directions."""
        ep = self._epipolar(ctx)
        if ep is None:
            J = np.zeros((4, 8))
            for r, i in enumerate(self._idx):
                J[r, i] = 1.0
            return J
        d, used = ep
        J = np.zeros((len(used), 2 * ctx.sensor.n_lasers))
        for r, i in enumerate(used):
            J[r, 2 * i : 2 * i + 2] = d[r]
        return J

    def translation_region(self, tx, ty, L):
        """Disc t_x^2 + t_y^2 < 2 L^2 (eq. 63)."""
        tx, ty = np.broadcast_arrays(np.asarray(tx, float), np.asarray(ty, float))
        return tx * tx + ty * ty < 2.0 * L * L

    def region_radius(self, angle, L):
        """sqrt(2) L on every ray (eq. 63)."""
        return np.full(np.shape(angle), np.sqrt(2.0) * L)


@register_feature_set
class PointsCombinationFeatures(PointsFeatures):
    """f = Q (y1, x2, y3, x4): by default (x4 - x2, y1 + y3, x2 + x4) of eq. 74.

    ``Q`` may be any constant 3x4 combination, e.g. Q = D W L_s*^+ of eq. 83,
    which is NOT the f of eq. 74 (their first rows differ, see the README).
    The paper claims for f the stability region of ``points`` (eq. 86); docs/paper_differences.md item 10 shows otherwise.
    """

    name = "points-combination"
    label = "f (eq. 74)"
    symbol = "f"
    k = 3
    layouts = "cross"
    paper_table2 = None
    Q_EQ74 = np.array([[0, -1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1]], dtype=float)

    def __init__(self, Q: np.ndarray | None = None):
        Q = self.Q_EQ74 if Q is None else np.asarray(Q, float)
        self.Q_x = Q @ PointsFeatures.jacobian(self, None, None)

    def prepare(self, ctx: FeatureContext) -> FeatureContext:
        """Nothing to derive (the combination is of the cross's coordinates)."""
        return ctx

    def value(self, x, ctx):
        """f = Q_x x."""
        return self.Q_x @ x.reshape(8)

    def value_batch(self, x, ctx):
        """f = Q_x x of N images (never singular)."""
        x = np.asarray(x, float)
        return x.reshape(-1, 8) @ self.Q_x.T, np.zeros(len(x), bool)

    def jacobian(self, x, ctx):
        """Constant Q_x."""
        return self.Q_x.copy()
