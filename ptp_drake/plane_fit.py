"""Reconstruction of the object plane from the four spots (paper Section 5, eqs. 48-53).

The unknowns are xi = (alpha, beta, gamma, u_xz, u_yz): the plane Z = gamma +
beta Y + alpha X (eq. 41, with alpha = -A/C, beta = -B/C, gamma = -D/C) and the
common laser direction. The laser origins are eliminated with the desired image
(eq. 48), so the only sensor calibration needed is Z*.

Solved by Levenberg-Marquardt on the 8 equations of eq. 52. Near the desired
pose the laser direction (u_xz, u_yz) is not observable (its columns of the
Jacobian vanish at x = x*), so a weak prior pulls it towards ``u_prior``, the
direction identified from the first image; without it the plane estimate near
the goal would depend on an arbitrary direction and the loop gain would be
wrong (a measured effect: sigma = 0.18, 0.47, 0.54 instead of 1 under the
misaligned scenario). The float solve
runs in numpy; for AutoDiffXd inputs, a few Gauss-Newton steps are re-run on
the AutoDiffXd residual from the converged float solution, which carries the
derivatives of the solution (implicit function theorem) to the caller.
"""
from __future__ import annotations

import numpy as np

from .errors import ServoTermination
from .scalar import is_symbolic, solve, value


def residuals(xi: np.ndarray, x: np.ndarray, x_star: np.ndarray, Z_star: float,
              u_prior=(0.0, 0.0), w: float = 0.0) -> np.ndarray:
    """The 8 residuals of eq. 52 (two per laser, eq. 51), then 2 prior rows w (u - u_prior)."""
    a, b, g, uxz, uyz = xi
    px, py = x[:, 0], x[:, 1]
    sx, sy = x_star[:, 0] - uxz, x_star[:, 1] - uyz
    plane = a * px * Z_star + b * py * Z_star - Z_star
    rx = sx * plane + g * (px - uxz)
    ry = sy * plane + g * (py - uyz)
    return np.concatenate([rx, ry, [w * (uxz - u_prior[0]), w * (uyz - u_prior[1])]])


def residual_jacobian(xi: np.ndarray, x: np.ndarray, x_star: np.ndarray, Z_star: float,
                      w: float = 0.0) -> np.ndarray:
    """10x5 Jacobian of :func:`residuals` with respect to xi."""
    a, b, g, uxz, uyz = xi
    px, py = x[:, 0], x[:, 1]
    sx, sy = x_star[:, 0] - uxz, x_star[:, 1] - uyz
    dplane_du = -(a * px * Z_star + b * py * Z_star + g - Z_star)
    zero = 0.0 * px
    Jx = np.column_stack([sx * px * Z_star, sx * py * Z_star, px - uxz, dplane_du, zero])
    Jy = np.column_stack([sy * px * Z_star, sy * py * Z_star, py - uyz, zero, dplane_du])
    prior = np.array([[0, 0, 0, w, 0], [0, 0, 0, 0, w]], dtype=float) + 0.0 * px[0]
    return np.vstack([Jx, Jy, prior])


def _initial_guess(x, x_star, Z_star, u_prior):
    """Linear least squares for (alpha, beta, gamma) with u = u_prior (eq. 52 is linear in them)."""
    xi0 = np.array([0.0, 0.0, 0.0, u_prior[0], u_prior[1]])
    J = residual_jacobian(xi0, x, x_star, Z_star)[:8, :3]
    r0 = residuals(xi0, x, x_star, Z_star)[:8]
    abg = np.linalg.lstsq(J, -r0, rcond=None)[0]
    return np.concatenate([abg, u_prior])


def fit_plane_float(x: np.ndarray, x_star: np.ndarray, Z_star: float, u_prior=(0.0, 0.0),
                    w: float = 0.0, max_iter: int = 50, tol: float = 1e-13) -> np.ndarray:
    """Levenberg-Marquardt solution xi of eq. 52 for float image points."""
    u_prior = np.asarray(u_prior, float)
    xi = _initial_guess(x, x_star, Z_star, u_prior)
    r = residuals(xi, x, x_star, Z_star, u_prior, w)
    cost = r @ r
    mu = 1e-6
    for _ in range(max_iter):
        J = residual_jacobian(xi, x, x_star, Z_star, w)
        JtJ, g = J.T @ J, J.T @ r
        scale = np.maximum(np.diag(JtJ), 1e-12 * max(np.trace(JtJ), 1e-300))
        while True:
            step = np.linalg.solve(JtJ + mu * np.diag(scale), -g)
            xi_new = xi + step
            r_new = residuals(xi_new, x, x_star, Z_star, u_prior, w)
            cost_new = r_new @ r_new
            if cost_new <= cost or mu > 1e12:
                break
            mu *= 10.0
        if cost_new > cost:
            break
        xi, r, improvement, cost = xi_new, r_new, cost - cost_new, cost_new
        mu = max(mu / 10.0, 1e-12)
        if improvement <= tol * max(cost, 1e-30) or cost < 1e-28 or np.max(np.abs(step)) < 1e-14:
            break
    if not np.all(np.isfinite(xi)) or xi[2] <= 0.0:
        raise ServoTermination("singular_features",
                               f"plane reconstruction (eq. 52) failed: xi = {xi}")
    return xi


def fit_plane(x: np.ndarray, x_star: np.ndarray, Z_star: float, u_prior=(0.0, 0.0),
              w: float = 0.0, refine_steps: int = 3) -> np.ndarray:
    """Solution xi = (alpha, beta, gamma, u_xz, u_yz) of eq. 52, float or AutoDiffXd.

    Args:
        u_prior, w: prior direction and its weight (0: the plain eq. 52).
    """
    xi0 = fit_plane_float(value(x), value(x_star), Z_star, u_prior, w)
    if not (is_symbolic(x) or is_symbolic(x_star)):
        return xi0
    xi = xi0.astype(object)
    for _ in range(refine_steps):
        J = residual_jacobian(xi, x, x_star, Z_star, w)
        r = residuals(xi, x, x_star, Z_star, u_prior, w)
        JtJ = J.T @ J
        damping = 1e-13 * float(np.trace(value(JtJ)))
        xi = xi - solve(JtJ + damping * np.eye(5), J.T @ r)
    return xi


def fit_plane_global(x: np.ndarray, x_star: np.ndarray, Z_star: float, u_max: float = 1.5,
                     n_grid: int = 21) -> np.ndarray:
    """Eq. 52 without a prior, robust to local minima (used once, on the first image).

    The residuals are linear in (alpha, beta, gamma) for a fixed direction, so the
    reduced cost is scanned on a grid of (u_xz, u_yz) in [-u_max, u_max]^2 and the
    best point seeds Levenberg-Marquardt.
    """
    best_cost, best_u = np.inf, np.zeros(2)
    for ux in np.linspace(-u_max, u_max, n_grid):
        for uy in np.linspace(-u_max, u_max, n_grid):
            xi = _initial_guess(x, x_star, Z_star, np.array([ux, uy]))
            r = residuals(xi, x, x_star, Z_star)[:8]
            cost = r @ r
            if cost < best_cost:
                best_cost, best_u = cost, np.array([ux, uy])
    return fit_plane_float(x, x_star, Z_star, u_prior=best_u, w=0.0)
