"""The direct route: M(e*) = C L_s(e*) (C L^)^+ from the interaction matrices (eqs. 18, 61, 69-72)."""

from __future__ import annotations

import numpy as np
from scipy.linalg import block_diag

from ..camera import measurement_jacobian
from ..config import Intrinsics
from ..control import combination_matrix
from ..errors import ServoTermination
from ..geometry import intersect_plane, reference_points_X0
from ..interaction import spots_interaction
from .config import NoEquilibriumError, StabilityConfig, sensor_and_law
from .linearize import N_STRUCTURAL_ZEROS
from .results import StabilityResult


def intrinsic_scaling(KU: float, KV: float, n_lasers: int = 4) -> np.ndarray:
    """diag(K_u, K_v, ..., K_u, K_v) (2N x 2N): L_x~ = K_u L_x, L_y~ = K_v L_y (eq. 71)."""
    return np.diag(np.tile([KU, KV], n_lasers))


def closed_loop_matrix(L_s: np.ndarray, L_hat: np.ndarray, W: np.ndarray) -> np.ndarray:
    """M(e*) = C L_s(e*) (C L^)^+ with C = W L^+ (eqs. 27, 36, 61)."""
    C = combination_matrix(L_hat, W)
    return C @ L_s @ np.linalg.pinv(C @ L_hat)


def direct_M(cfg: StabilityConfig) -> np.ndarray:
    """M(e*) of ``cfg`` from the interaction matrices (eqs. 18, 61, 69-72)."""
    sc, sensor, law = sensor_and_law(cfg)
    n_star = np.array([0.0, 0.0, 1.0])
    p_CS = intersect_plane(n_star, -sc.depth, sensor.p_CO, sensor.u_C)
    L_x = spots_interaction(reference_points_X0(sensor.p_CO, sensor.u_C), p_CS, n_star)
    # K_u = fk_u / fk~_u (eq. 68): the intrinsics_error ratios, or those of a sensor model's intrinsics.
    KU, KV = sc.intrinsics.fku / sensor.intrinsics.fku, sc.intrinsics.fkv / sensor.intrinsics.fkv
    try:
        J = np.asarray(sensor.features.jacobian(sensor.ctx.x_star, sensor.ctx), float)
    except ServoTermination as exc:
        raise NoEquilibriumError(f"no equilibrium at the goal for this configuration: {exc}") from None
    L_s = J @ image_scaling(sc.intrinsics, sensor.intrinsics, p_CS, KU, KV) @ L_x
    return closed_loop_matrix(L_s, goal_interaction_estimate(sensor, law), law.W)


def goal_interaction_estimate(sensor, law) -> np.ndarray:
    """L^ of the law at the goal: L* (the constant law, or the current one when its plane estimate at x* is the
    desired plane by construction: eq. 52, the ideal model); with a sensor model's lines, the current law's
    estimate at x* (the plane triangulated from the model's lines, which a wrong model biases)."""
    if law.law != "current" or not sensor.ctx.sensor.plane_from_lines:
        return law.L_star
    x_star = sensor.ctx.x_star
    try:
        return np.asarray(law.interaction_estimate(x_star, sensor.s_star, np.zeros(len(sensor.s_star)))[0], float)
    except ServoTermination as exc:
        raise NoEquilibriumError(f"no equilibrium at the goal for this configuration: {exc}") from None


def image_scaling(true: Intrinsics, estimated: Intrinsics, p_CS: np.ndarray, KU: float, KV: float) -> np.ndarray:
    """d x~ / d x (2N x 2N) at the goal spots p_CS (N x 3): eq. 71's diag(K_u, K_v, ...) for a pinhole; with a lens,
    the 2x2 blocks of the measurement x~ = normalize(estimated, project(true, x)) (camera.measurement_jacobian)."""
    if not (true.has_distortion() or estimated.has_distortion()):
        return intrinsic_scaling(KU, KV, len(p_CS))
    return block_diag(*measurement_jacobian(true, estimated, p_CS[:, :2] / p_CS[:, 2:3]))


def direct_sigma(cfg: StabilityConfig) -> StabilityResult:
    """sigma = eig(M(e*)) from the interaction matrices; A eigenvalues implied: -lambda sigma and 3 zeros
    (period 0), or with period T > 0 the sampled-loop fields (StabilityResult.sampled)."""
    T = cfg.checked_period()
    sigma = np.linalg.eigvals(direct_M(cfg))
    if T > 0:  # the sampled loop: z = 1 - lambda T sigma, A eigenvalues implied (9 ones, see linearized_sampled)
        A_eig = np.concatenate([1.0 - cfg.gain * T * sigma, np.ones(9)])
        return StabilityResult.sampled(sigma, A_eig, "direct", cfg.gain, T)
    return StabilityResult.continuous(
        sigma, np.concatenate([-cfg.gain * sigma, np.zeros(N_STRUCTURAL_ZEROS)]), "direct"
    )
