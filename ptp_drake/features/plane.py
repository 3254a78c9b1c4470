"""s = (gamma, beta, alpha): the plane reconstructed from the four spots (Section 5, eqs. 41-44, 52).

For any other layout the plane is triangulated from the context sensor's lines (Sensor.fit_plane; make_sensor_model
gives the nominal layout as the ideal model): eq. 52 is the cross's.
"""

from __future__ import annotations

import numpy as np

from ..plane_fit import fit_plane_global_batch, residual_jacobian
from ..scalar import jacobian as ad_jacobian
from ..scalar import value
from .base import FeatureSet, GoalBatch, plane_from_gba, register_feature_set


def plane_features_jacobian(x_star: np.ndarray, Z_star: float, u_prior, w: float) -> np.ndarray:
    """d(gamma, beta, alpha)/dx at x = x* by the implicit function theorem on eq. 52.

    At x = x* the fit is xi* = (0, 0, Z*, u_prior) with zero residual, and the
    residual Jacobian in x is Z* times a permutation (rx_i depends on x_i, ry_i
    on y_i), so dxi/dx = -Z* (J^T J)^-1 J_r^T P.
    One problem or a batch: x_star (4, 2) or (N, 4, 2), u_prior (2,) or (N, 2) -> (3, 8) or (N, 3, 8).
    """
    u_prior = np.asarray(u_prior, float)
    xi = np.concatenate(
        [np.zeros(u_prior.shape[:-1] + (2,)), np.full(u_prior.shape[:-1] + (1,), Z_star), u_prior], axis=-1
    )
    J = residual_jacobian(xi, x_star, x_star, Z_star, w)
    P = np.zeros((10, 8))
    for i in range(4):
        P[i, 2 * i] = P[4 + i, 2 * i + 1] = 1.0
    Jt = np.swapaxes(J, -1, -2)
    dxi = -Z_star * np.linalg.solve(Jt @ J, Jt @ P)
    return dxi[..., [2, 1, 0], :]


@register_feature_set
class PlaneFeatures(FeatureSet):
    """s = (gamma, beta, alpha), the reconstructed plane (eqs. 41-44, 52)."""

    name = "plane"
    label = "s = (γ, β, α) (eq. 53)"
    symbol = "(γ, β, α)"
    needs_first_image = True
    layouts = "any"
    paper_table2 = {"local": "✓", "t": "?", "rx": "?", "ry": "?", "rz": "?", "K": "?", "global": "✓"}

    def value(self, x, ctx):
        """(gamma, beta, alpha) of the eq. 52 fit."""
        a, b, g = ctx.fit_plane(x)[:3]
        return np.array([g, b, a])

    def jacobian(self, x, ctx):
        """ds/dx by AutoDiffXd through the Levenberg-Marquardt fit."""
        return ad_jacobian(lambda z: self.value(z.reshape(-1, 2), ctx), value(x))

    def interaction_model(self, n_C, D, ctx):
        """Eq. 42 written in (gamma, beta, alpha)."""
        g, b, a = -D / n_C[2], -n_C[1] / n_C[2], -n_C[0] / n_C[2]
        z = 0.0 * g
        return np.array(
            [
                [a, b, z - 1.0, -g * b, g * a, z],
                [z, z, z, -1.0 - b * b, b * a, -a],
                [z, z, z, -b * a, 1.0 + a * a, b],
            ]
        )

    def estimate_plane(self, x, s, e, ctx):
        """The plane is the feature vector itself (eq. 41)."""
        return plane_from_gba(s[0], s[1], s[2])

    def jacobians_at_goal(self, batch: GoalBatch, prior_weight: float = 1e-3) -> tuple[np.ndarray, dict]:
        """Batched: direction prior from the first image (vectorized global scan), then the implicit Jacobian."""
        J = np.full((len(batch.x_star), 3, 8), np.nan)
        idx = np.flatnonzero(batch.ok)
        fit_ok = np.zeros(0, bool)
        if idx.size:
            xi, fit_ok = fit_plane_global_batch(batch.first_image[idx], batch.x_star[idx], batch.depth)
            J[idx[fit_ok]] = plane_features_jacobian(
                batch.x_star[idx[fit_ok]], batch.depth, xi[fit_ok, 3:], prior_weight
            )
        msg = "singular_features: plane reconstruction (eq. 52) of the first image failed"
        return J, {int(i): msg for i in idx[~fit_ok]}
