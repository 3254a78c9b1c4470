"""Image-point features: s = (y1, x2, y3, x4) (eq. 55) and their combination f (eq. 74)."""

from __future__ import annotations

import numpy as np

from .base import FeatureSet, register_feature_set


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

    def value(self, x, ctx):
        """The four selected coordinates."""
        xf = x.reshape(8)
        return np.array([xf[i] for i in self._idx])

    def value_batch(self, x, ctx):
        """The selected coordinates of N images (never singular)."""
        x = np.asarray(x, float)
        return x.reshape(-1, 8)[:, list(self._idx)], np.zeros(len(x), bool)

    def jacobian(self, x, ctx):
        """Constant selection matrix."""
        J = np.zeros((4, 8))
        for r, i in enumerate(self._idx):
            J[r, i] = 1.0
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
    paper_table2 = None
    Q_EQ74 = np.array([[0, -1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1]], dtype=float)

    def __init__(self, Q: np.ndarray | None = None):
        Q = self.Q_EQ74 if Q is None else np.asarray(Q, float)
        self.Q_x = Q @ PointsFeatures.jacobian(self, None, None)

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
