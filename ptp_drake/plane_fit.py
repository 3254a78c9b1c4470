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
runs in numpy and leaves a saddle of the cost (four spots that are not coplanar,
seen from a symmetric pose: centred on a cylinder, u = 0 is a saddle between two
minima) for the lower minimum; for AutoDiffXd inputs, Newton steps with the full
Hessian are re-run on the AutoDiffXd gradient from the converged float solution,
which carries the derivatives of the solution (implicit function theorem) to the
caller, whether or not the spots are coplanar.

Eq. 52 and its Jacobian are written once and broadcast over a batch axis; the
Levenberg-Marquardt iteration is the per-frame one (called every control step),
which the batched first-image fit of the stability maps
(:func:`fit_plane_global_batch`, vectorized grid scan) runs per problem.
"""

from __future__ import annotations

import numpy as np

from .errors import ServoTermination
from .scalar import is_symbolic, solve, value

#: d(prior rows)/dxi / w: the prior w (u - u_prior) acts on xi[3:5].
_PRIOR_ROWS = np.array([[0, 0, 0, 1, 0], [0, 0, 0, 0, 1]], dtype=float)


def residuals(
    xi: np.ndarray, x: np.ndarray, x_star: np.ndarray, Z_star: float, u_prior=(0.0, 0.0), w: float = 0.0
) -> np.ndarray:
    """The 8 residuals of eq. 52 (two per laser, eq. 51: 4 r_x then 4 r_y), then 2 prior rows w (u - u_prior).

    One problem or a batch: xi (5,) or (N, 5), x and x_star (4, 2) or (N, 4, 2), u_prior (2,) or (N, 2)
    -> (10,) or (N, 10). Float or AutoDiffXd entries.
    """
    a, b, g, uxz, uyz = xi.T[..., None]
    up = np.asarray(u_prior, float)
    px, py = x[..., 0], x[..., 1]
    sx, sy = x_star[..., 0] - uxz, x_star[..., 1] - uyz
    plane = a * px * Z_star + b * py * Z_star - Z_star
    rx = sx * plane + g * (px - uxz)
    ry = sy * plane + g * (py - uyz)
    return np.concatenate([rx, ry, w * (uxz - up[..., 0:1]), w * (uyz - up[..., 1:2])], axis=-1)


def residual_jacobian(xi: np.ndarray, x: np.ndarray, x_star: np.ndarray, Z_star: float, w: float = 0.0) -> np.ndarray:
    """(10, 5) or (N, 10, 5) Jacobian of :func:`residuals` (eq. 52) with respect to xi."""
    a, b, g, uxz, uyz = xi.T[..., None]
    px, py = x[..., 0], x[..., 1]
    sx, sy = x_star[..., 0] - uxz, x_star[..., 1] - uyz
    dplane_du = -(a * px * Z_star + b * py * Z_star + g - Z_star)
    J = np.zeros(dplane_du.shape[:-1] + (10, 5), dtype=np.result_type(xi, x, x_star))
    J[..., :4, 0], J[..., :4, 1], J[..., :4, 2] = sx * px * Z_star, sx * py * Z_star, px - uxz
    J[..., 4:8, 0], J[..., 4:8, 1], J[..., 4:8, 2] = sy * px * Z_star, sy * py * Z_star, py - uyz
    J[..., :4, 3] = J[..., 4:8, 4] = dplane_du
    J[..., 8, 3] = J[..., 9, 4] = w
    return J


def residual_curvature(
    xi: np.ndarray, x: np.ndarray, x_star: np.ndarray, Z_star: float, u_prior=(0.0, 0.0)
) -> np.ndarray:
    """(5, 5) or (N, 5, 5) second-order term sum_i r_i d^2 r_i / dxi^2 of the Hessian of |r|^2 / 2 (J^T J + it).

    Eq. 52 is bilinear in (alpha, beta, gamma) and (u_xz, u_yz): d^2 r_x / (d(alpha, beta, gamma) d u_xz) =
    -(p_x Z*, p_y Z*, 1), the same for r_y with u_yz, every other second derivative zero (the prior rows are linear).
    Zero where the spots are coplanar (r = 0); a negative eigenvalue of the Hessian marks a saddle of the fit.
    """
    r = residuals(xi, x, x_star, Z_star, u_prior)
    rx, ry, px, py = r[..., 0:4], r[..., 4:8], x[..., 0], x[..., 1]
    S = np.zeros(r.shape[:-1] + (5, 5), dtype=np.result_type(xi, x, x_star))
    for k, rk in ((3, rx), (4, ry)):
        S[..., 0, k] = S[..., k, 0] = -Z_star * (rk * px).sum(-1)
        S[..., 1, k] = S[..., k, 1] = -Z_star * (rk * py).sum(-1)
        S[..., 2, k] = S[..., k, 2] = -rk.sum(-1)
    return S


def _initial_guess(x: np.ndarray, x_star: np.ndarray, Z_star: float, u_prior) -> tuple[np.ndarray, float]:
    """(alpha, beta, gamma) by linear least squares at u = u_prior (eq. 52 is linear in them): xi (5,), |r|^2."""
    xi0 = np.array([0.0, 0.0, 0.0, u_prior[0], u_prior[1]])
    J = residual_jacobian(xi0, x, x_star, Z_star)[:8, :3]
    r0 = residuals(xi0, x, x_star, Z_star)[:8]
    abg = np.linalg.lstsq(J, -r0, rcond=None)[0]
    r = r0 + J @ abg
    return np.concatenate([abg, xi0[3:]]), float(r @ r)


def _levenberg_marquardt(
    xi: np.ndarray, x: np.ndarray, x_star: np.ndarray, Z_star: float, u_prior, w: float, max_iter: int, tol: float
) -> np.ndarray:
    """Levenberg-Marquardt on eq. 52 (+ prior) from xi, float; the result is not checked.

    Marquardt scaling diag(J^T J); mu x10 until the cost does not increase, /10 after an accepted step;
    stops on a relative improvement <= tol, a cost < 1e-28, a step < 1e-14 or a rejected step.
    """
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
    return xi


def _escape_saddle(
    xi: np.ndarray, x: np.ndarray, x_star: np.ndarray, Z_star: float, u_prior, w: float, max_iter: int, tol: float
) -> np.ndarray:
    """The LM solution xi, or, where the Hessian of |r|^2 / 2 has a negative eigenvalue there (a saddle: the four
    spots are not coplanar and the pose is symmetric, e.g. centred on a cylinder), the lower of the two minima LM
    reaches from xi +- 1e-3 along its eigenvector (sign fixed: largest component > 0; the + one on a tie)."""
    for _ in range(3):
        J = residual_jacobian(xi, x, x_star, Z_star, w)
        H = J.T @ J + residual_curvature(xi, x, x_star, Z_star, u_prior)
        lam, V = np.linalg.eigh(H)
        if not lam[0] < -1e-9 * max(abs(lam[-1]), 1e-300):
            return xi
        v = V[:, 0] * np.sign(V[np.argmax(np.abs(V[:, 0])), 0])
        ends = [_levenberg_marquardt(xi + t * v, x, x_star, Z_star, u_prior, w, max_iter, tol) for t in (1e-3, -1e-3)]
        costs = [float(np.sum(residuals(e, x, x_star, Z_star, u_prior, w) ** 2)) for e in ends]
        xi = ends[1] if costs[1] < costs[0] else ends[0]
    return xi


def _ok(xi: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(xi)) and xi[2] > 0.0)


def fit_plane_float(
    x: np.ndarray,
    x_star: np.ndarray,
    Z_star: float,
    u_prior=(0.0, 0.0),
    w: float = 0.0,
    max_iter: int = 50,
    tol: float = 1e-13,
) -> np.ndarray:
    """Levenberg-Marquardt solution xi of eq. 52 for float image points (4, 2), from the linear fit at u_prior."""
    u_prior = np.asarray(u_prior, float)
    xi = _levenberg_marquardt(
        _initial_guess(x, x_star, Z_star, u_prior)[0], x, x_star, Z_star, u_prior, w, max_iter, tol
    )
    xi = _escape_saddle(xi, x, x_star, Z_star, u_prior, w, max_iter, tol)
    if not _ok(xi):
        raise ServoTermination("singular_features", f"plane reconstruction (eq. 52) failed: xi = {xi}")
    return xi


def fit_plane(
    x: np.ndarray, x_star: np.ndarray, Z_star: float, u_prior=(0.0, 0.0), w: float = 0.0, refine_steps: int = 3
) -> np.ndarray:
    """Solution xi = (alpha, beta, gamma, u_xz, u_yz) of eq. 52, float or AutoDiffXd.

    For AutoDiffXd inputs, Newton steps on the AutoDiffXd gradient J^T r from the float solution, with the full
    Hessian J^T J + sum_i r_i H_i (:func:`residual_curvature`, float values): after one step the derivative is
    the implicit function theorem's, d xi = -H^-1 d(J^T r), also where the spots are not coplanar (r != 0).
    Args:
        u_prior, w: prior direction and its weight (0: the plain eq. 52).
    """
    xi0 = fit_plane_float(value(x), value(x_star), Z_star, u_prior, w)
    if not (is_symbolic(x) or is_symbolic(x_star)):
        return xi0
    xi = xi0.astype(object)
    S = residual_curvature(xi0, value(x), value(x_star), Z_star, u_prior)
    for _ in range(refine_steps):
        J = residual_jacobian(xi, x, x_star, Z_star, w)
        r = residuals(xi, x, x_star, Z_star, u_prior, w)
        JtJ = J.T @ J
        damping = 1e-13 * float(np.trace(value(JtJ)))
        xi = xi - solve(JtJ + (S + damping * np.eye(5)), J.T @ r)
    return xi


def _scan_costs(x: np.ndarray, x_star: np.ndarray, Z_star: float, U: np.ndarray) -> np.ndarray:
    """Reduced cost of eq. 52 (best (alpha, beta, gamma) for each direction u), (n, G).

    The 3x3 normal equations of :func:`_initial_guess` written out (|r|^2 = |r0|^2 - rhs . abg);
    near-singular ones fall back to :func:`_initial_guess` (lstsq). Args: x, x_star (n, 4, 2), U (G, 2).
    """
    px, py = x[:, None, :, 0], x[:, None, :, 1]
    sx = x_star[:, None, :, 0] - U[None, :, None, 0]
    sy = x_star[:, None, :, 1] - U[None, :, None, 1]
    dx, dy = px - U[None, :, None, 0], py - U[None, :, None, 1]
    s2, q = sx * sx + sy * sy, sx * dx + sy * dy
    Z, Z2 = Z_star, Z_star * Z_star
    a00, a01, a11 = Z2 * (s2 * px * px).sum(-1), Z2 * (s2 * px * py).sum(-1), Z2 * (s2 * py * py).sum(-1)
    a02, a12, a22 = Z * (px * q).sum(-1), Z * (py * q).sum(-1), (dx * dx + dy * dy).sum(-1)
    b0, b1, b2 = Z2 * (s2 * px).sum(-1), Z2 * (s2 * py).sum(-1), Z * q.sum(-1)
    c00, c01, c02 = a11 * a22 - a12 * a12, a02 * a12 - a01 * a22, a01 * a12 - a02 * a11
    c11, c12, c22 = a00 * a22 - a02 * a02, a01 * a02 - a00 * a12, a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02
    with np.errstate(divide="ignore", invalid="ignore"):
        quad = (
            b0 * (c00 * b0 + c01 * b1 + c02 * b2)
            + b1 * (c01 * b0 + c11 * b1 + c12 * b2)
            + b2 * (c02 * b0 + c12 * b1 + c22 * b2)
        ) / det
    cost = Z2 * s2.sum(-1) - quad
    sing = ~(np.abs(det) > 1e-10 * (a00 + a11 + a22) ** 3)
    if np.any(sing):
        for i, j in zip(*np.nonzero(sing)):
            cost[i, j] = _initial_guess(x[i], x_star[i], Z_star, U[j])[1]
    return cost


def fit_plane_global_batch(
    x: np.ndarray,
    x_star: np.ndarray,
    Z_star: float,
    u_max: float = 1.5,
    n_grid: int = 21,
    max_iter: int = 50,
    tol: float = 1e-13,
):
    """Eq. 52 without a prior for N images, robust to local minima (used on the first image).

    The residuals are linear in (alpha, beta, gamma) for a fixed direction, so the
    reduced cost is scanned on a grid of (u_xz, u_yz) in [-u_max, u_max]^2 and the
    best point seeds Levenberg-Marquardt.
    Args:
        x, x_star: (N, 4, 2) first and desired images.
    Returns:
        (xi (N, 5), ok (N,) bool): ok is False where the fit failed (xi not finite, gamma <= 0).
    """
    x, x_star = np.asarray(x, float), np.asarray(x_star, float)
    N = len(x)
    grid = np.linspace(-u_max, u_max, n_grid)
    U = np.stack(np.meshgrid(grid, grid, indexing="ij"), -1).reshape(-1, 2)  # ux outer, uy inner
    best = np.empty((N, 2))
    for lo in range(0, N, 256):  # (chunk, grid, 8, 3) arrays
        sl = slice(lo, min(N, lo + 256))
        best[sl] = U[np.argmin(_scan_costs(x[sl], x_star[sl], Z_star, U), axis=1)]
    xi = np.empty((N, 5))
    for k in range(N):  # the per-frame solver: a vectorized one costs the simulation loop more than it saves here
        xi[k] = _levenberg_marquardt(
            _initial_guess(x[k], x_star[k], Z_star, best[k])[0], x[k], x_star[k], Z_star, (0.0, 0.0), 0.0, max_iter, tol
        )
    ok = np.all(np.isfinite(xi), axis=1) & (xi[:, 2] > 0.0)
    return xi, ok


def fit_plane_global(
    x: np.ndarray, x_star: np.ndarray, Z_star: float, u_max: float = 1.5, n_grid: int = 21
) -> np.ndarray:
    """:func:`fit_plane_global_batch` (eq. 52) for one image (4, 2); raises ServoTermination if the fit fails."""
    xi = fit_plane_global_batch(np.asarray(x, float)[None], np.asarray(x_star, float)[None], Z_star, u_max, n_grid)[0][
        0
    ]
    if not _ok(xi):
        raise ServoTermination("singular_features", f"plane reconstruction (eq. 52) failed: xi = {xi}")
    return xi
