"""Decoupled features s (Section 8, eq. 115) and the corrected features s' (eqs. 169-176)."""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..scalar import value
from .base import SINGULAR_EPS, FeatureSet, check_nonzero, register_feature_set


@register_feature_set
class DecoupledFeatures(FeatureSet):
    """s = (1/y1 - 1/y3, 1/y1 + 1/y3, 1/x2 + 1/x4), eq. 115."""

    name = "decoupled"
    label = "s (eq. 115)"
    symbol = "s"
    layouts = "cross"
    paper_table2 = {"local": "✓", "t": "|tx,y|<L", "rx": "restricted", "ry": "✓", "rz": "✓", "K": "?", "global": "✓"}

    @staticmethod
    def _from_points(p):
        """(y1, x2, y3, x4); singular_features if one is 0."""
        y1, x2, y3, x4 = p[0, 1], p[1, 0], p[2, 1], p[3, 0]
        check_nonzero([y1, x2, y3, x4], "(y1, x2, y3, x4)")
        return y1, x2, y3, x4

    batched = True
    batched_current = True

    @staticmethod
    def _inverses(y1, x2, y3, x4):
        """The three features of eq. 115 from the four coordinates (scalars or arrays of a batch)."""
        return [1.0 / y1 - 1.0 / y3, 1.0 / y1 + 1.0 / y3, 1.0 / x2 + 1.0 / x4]

    def value(self, x, ctx):
        """Eq. 115 of the (corrected) points."""
        return np.array(self._inverses(*self._from_points(self.corrected_points(x, ctx))))

    def value_batch(self, x, ctx):
        """Eq. 115 for N images; singular where a coordinate is within SINGULAR_EPS of 0."""
        p = self.corrected_points(np.asarray(x, float).reshape(-1, 4, 2), ctx)
        c = [p[:, 0, 1], p[:, 1, 0], p[:, 2, 1], p[:, 3, 0]]
        singular = np.any(np.abs(np.stack(c)) < SINGULAR_EPS, axis=0)
        c = [np.where(singular, 1.0, ci) for ci in c]
        return np.stack(self._inverses(*c), axis=-1), singular

    def corrected_points(self, x, ctx):
        """The points the inverses are taken of (identity here); x (4, 2) or a batch (N, 4, 2)."""
        return x if x.ndim == 3 else x.reshape(4, 2)

    def corrected_points_jacobian(self, ctx):
        """d x' / d x (8x8); identity here."""
        return np.eye(8)

    def jacobian(self, x, ctx):
        """Analytic ds/dx (chain rule through the corrected points)."""
        y1, x2, y3, x4 = self._from_points(self.corrected_points(x, ctx))
        zero = 0.0 * y1
        d1, d2, d3, d4 = -1.0 / (y1 * y1), -1.0 / (x2 * x2), -1.0 / (y3 * y3), -1.0 / (x4 * x4)
        J = np.array(
            [
                [zero, d1, zero, zero, zero, -d3, zero, zero],
                [zero, d1, zero, zero, zero, d3, zero, zero],
                [zero, zero, d2, zero, zero, zero, d4, zero],
            ]
        )
        return J @ self.corrected_points_jacobian(ctx)

    def interaction_model(self, n_C, D, ctx):
        """Eq. 116 (ideal sensor, any plane)."""
        A, B, C = n_C
        L = ctx.L
        z = 0.0 * A
        return np.array(
            [
                [-2 * A / (L * C), -2 * B / (L * C), z - 2.0 / L, -2 * B * D / (L * C * C), 2 * A * D / (L * C * C), z],
                [z, z, z, -2 * (1 - A * A) / (C * C), 2 * A * B / (C * C), 2 * A / C],
                [z, z, z, -2 * A * B / (C * C), 2 * (1 - B * B) / (C * C), -2 * B / C],
            ]
        )

    def interaction_from_error(self, e, ctx):
        """Eq. 125: L_s(e), the ideal-model interaction matrix written in e = s - s*."""
        e1, e2, e3 = e
        L, Zs = ctx.L, ctx.Z_star
        z = 0.0 * e1
        return np.array(
            [
                [e3 / L, e2 / L, z - 2.0 / L, -e2 * (e1 * L + 2 * Zs) / (2 * L), e3 * (e1 * L + 2 * Zs) / (2 * L), z],
                [z, z, z, -0.5 * e2 * e2 - 2.0, 0.5 * e2 * e3, -e3],
                [z, z, z, -0.5 * e2 * e3, 2.0 + 0.5 * e3 * e3, e2],
            ]
        )

    def interaction_current(self, x, s, e, ctx):
        """(L_s(e) of eq. 125, n^ of eqs. 122-124): the `current` law written in e."""
        return self.interaction_from_error(e, ctx), self.estimate_plane(x, s, e, ctx)[0]

    def translation_region(self, tx, ty, L):
        """Square |t_x|, |t_y| < L (eqs. 161, 167, Fig. 17)."""
        tx, ty = np.broadcast_arrays(np.asarray(tx, float), np.asarray(ty, float))
        return (np.abs(tx) < L) & (np.abs(ty) < L)

    def region_radius(self, angle, L):
        """Distance to the square's edge along ``angle``."""
        angle = np.asarray(angle, float)
        return L / np.maximum(np.abs(np.cos(angle)), np.abs(np.sin(angle)))

    def estimate_plane(self, x, s, e, ctx):
        """Eqs. 122-124: the plane from the task error e = s - s*."""
        e1, e2, e3 = e
        h = np.sqrt(e2 * e2 + e3 * e3 + 4.0)
        return np.array([-e3 / h, -e2 / h, 2.0 / h]), -(e1 * ctx.L + 2.0 * ctx.Z_star) / h


def correction_transform(x_star: np.ndarray) -> np.ndarray:
    """T of eq. 170 from the desired points (unit vectors of eq. 169); (4, 2) -> (2, 2), (N, 4, 2) -> (N, 2, 2)."""
    d42 = x_star[..., 3, :] - x_star[..., 1, :]
    d13 = x_star[..., 0, :] - x_star[..., 2, :]
    x42 = d42 / np.linalg.norm(d42, axis=-1, keepdims=True)
    x13 = d13 / np.linalg.norm(d13, axis=-1, keepdims=True)
    return np.linalg.inv(np.stack([x42, x13], axis=-1))


@register_feature_set
class CorrectedFeatures(DecoupledFeatures):
    """s' of eqs. 169-176: decoupled features of x'_i = T x_i - x_g."""

    name = "corrected"
    label = "s' (eqs. 170-172)"
    symbol = "s'"
    model_depends_on_desired = True
    paper_table2 = {"local": "✓", "t": "✓", "rx": "(✓)", "ry": "✓", "rz": "(✓)", "K": "✓", "global": "✓"}

    def prepare(self, ctx):
        """T of eq. 170 from x* (constant during a run) into ``ctx.constants["T"]``."""
        ctx.constants["T"] = correction_transform(value(ctx.x_star))
        return ctx

    @staticmethod
    def _T(ctx):
        """T of eq. 170 prepared by :meth:`prepare`."""
        try:
            return ctx.constants["T"]
        except KeyError:
            raise ConfigError("features: corrected needs CorrectedFeatures().prepare(ctx) once x* is known") from None

    def translation_region(self, tx, ty, L):
        """Stable for every offset (eq. 179)."""
        tx, ty = np.broadcast_arrays(np.asarray(tx, float), np.asarray(ty, float))
        return np.ones(tx.shape, bool)

    def region_radius(self, angle, L):
        """Unbounded region."""
        return np.full(np.shape(angle), np.inf)

    def corrected_points(self, x, ctx):
        """x'_i = T x_i - x_g (eqs. 170-171)."""
        T = self._T(ctx)
        if x.ndim == 3:  # a batch (N, 4, 2); T (2, 2) or one per image (N, 2, 2), prepared on x* (N, 4, 2)
            pp = x @ np.swapaxes(T, -1, -2)
            return pp - 0.5 * (pp[:, [0, 1], [0, 1]] + pp[:, [2, 3], [0, 1]])[:, None, :]
        pp = x.reshape(4, 2) @ T.T
        x_g = 0.5 * np.array([pp[0, 0] + pp[2, 0], pp[1, 1] + pp[3, 1]])
        return pp - x_g

    def corrected_points_jacobian(self, ctx):
        """d x' / d x (8x8)."""
        T = self._T(ctx)
        big_T = np.kron(np.eye(4), T)
        G = np.zeros((2, 8))
        G[0, 0] = G[0, 4] = 0.5
        G[1, 3] = G[1, 7] = 0.5
        return big_T - np.tile(np.eye(2), (4, 1)) @ G @ big_T
