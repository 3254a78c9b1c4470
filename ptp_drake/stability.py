"""Local asymptotic stability at the goal (paper Sections 4.3, 6.2-6.3, 7.2-7.3, 8.3-8.6).

The closed loop e_dot = -lambda M(e) e (eqs. 36-37) is locally asymptotically
stable iff every eigenvalue sigma of M(e*) = C L_s(e*) (C L^)^+ has a positive
real part. Two independent routes give the sigmas:

* :func:`linearized_sigma`: Drake's ``Linearize`` of the continuous free-camera
  servo diagram at the goal pose. The camera state has 6 components, so A has
  the 3 task eigenvalues -lambda sigma_i and 3 structural zeros (the motions
  the plane-to-plane link leaves free, eq. 25). With ``period`` T > 0 it
  linearizes the purely discrete sampled loop instead (DiscreteFreeCameraPlant,
  docs/sampled.md): task eigenvalues z_i = 1 - lambda T sigma_i, stable iff |z_i| < 1.
* :func:`direct_sigma`: M(e*) built from the interaction matrices: L_s(e*) =
  ds/dx~ (x~*) diag(K_u, K_v, ...) L_x(e*) with L_x the stacked eq. 18 matrices
  of the *actual* sensor at n = (0, 0, 1), D = -Z*, and the intrinsic-error
  scaling of eqs. 69-71.

:func:`direct_sigma_batch` is the vectorized form of the direct route for maps.
"""

from __future__ import annotations

import dataclasses as dc
from collections.abc import Sequence

import numpy as np
from pydrake.math import RollPitchYaw
from pydrake.systems.primitives import Linearize

from .choices import LAWS, check_choice
from .control import ServoLaw, combination_matrix
from .diagrams import D_W, N_W, MakeFreeCameraServoDiagram, initial_camera_pose, make_sensor_model
from .errors import ConfigError, ServoTermination
from .features import FEATURE_SETS, CorrectedFeatures, FeatureContext, PlaneFeatures, make_feature_set
from .geometry import LASER_AXES_L, intersect_plane, laser_directions_L, plane_in_camera, reference_points_X0
from .interaction import spots_interaction
from .plane_fit import fit_plane_global_batch, residual_jacobian
from .scenarios import LaserCross, load_scenario

#: Task eigenvalues are those of A with the 3 smallest moduli removed.
N_STRUCTURAL_ZEROS = 3


#: Smallest lambda T of the sampled-loop linearization (z = 1 - lambda T sigma keeps ~8 digits of sigma).
MIN_GAIN_PERIOD = 1e-8


class NoEquilibriumError(ConfigError):
    """The configuration has no usable equilibrium at the goal (laser misses, singular features)."""


@dc.dataclass
class StabilityConfig:
    """One sensor/controller configuration whose goal equilibrium is analysed.

    ``rotation_deg`` is the laser-cross (roll, pitch, yaw) in the camera frame
    (Drake RollPitchYaw): Rot(X, psi) of the paper is roll = psi.
    ``intrinsics_error`` is (K_u, K_v, U_0, V_0) of eq. 68.
    """

    features: str = "corrected"
    law: str = "constant"
    depth: float = 0.60
    baseline: float = 0.15
    translation: Sequence[float] = (0.0, 0.0, 0.0)
    rotation_deg: Sequence[float] = (0.0, 0.0, 0.0)
    intrinsics_error: Sequence[float] = (1.0, 1.0, 0.0, 0.0)
    gain: float = 0.12
    #: First camera pose (Appendix A tilt, distance), defaults of the ``ideal`` scenario.
    #: Only the ``plane`` features depend on it: their laser-direction prior is
    #: identified from the first image (plane_fit). For every other feature set
    #: the first image is irrelevant to the goal equilibrium (at x = x* the plane
    #: fit returns the desired plane whatever the prior), so a parallel first
    #: image is used, which keeps that identification from failing spuriously.
    initial_tilt_deg: Sequence[float] = (-30.0, 15.0)
    initial_distance: float = 1.05
    #: Control period T (s): 0 analyses the continuous loop; T > 0 the sampled (zero-order-hold) loop.
    period: float = 0.0

    def checked_period(self) -> float:
        """``period`` as a float; ConfigError unless it is finite and >= 0."""
        try:
            T = float(self.period)
        except (TypeError, ValueError):
            raise ConfigError(f"period: must be a number of seconds >= 0, got {self.period!r}") from None
        if not (np.isfinite(T) and T >= 0.0):
            raise ConfigError(f"period: must be finite and >= 0 s (0 = continuous loop), got {self.period}")
        if 0.0 < T * self.gain < MIN_GAIN_PERIOD:
            # z = 1 - lambda T sigma is rounded at 1: sigma = (1 - z)/(lambda T) would be meaningless.
            raise ConfigError(
                f"period: lambda T = {T * self.gain:.3g} is below {MIN_GAIN_PERIOD:g}, where the "
                f"sampled linearization cannot resolve sigma; use period 0 (continuous loop)"
            )
        return T

    def scenario(self):
        """The continuous, noise-free ``ideal`` scenario with this sensor (validated; period 0 whatever
        ``period``: :func:`linearized_sigma` sets the sampled period itself).

        Image bounds are not enforced: local stability is a property of the
        equilibrium, whatever the image size.
        """
        if self.features not in FEATURE_SETS:
            make_feature_set(self.features)  # raises ConfigError listing the names
        check_choice(self.law, LAWS, "law")
        sc = load_scenario("ideal")
        sc.period, sc.pixel_noise_std, sc.image_bounds = 0.0, 0.0, False
        sc.depth, sc.gain = float(self.depth), float(self.gain)
        sc.initial_distance = float(self.initial_distance)
        sc.initial_tilt_deg = [float(v) for v in self.initial_tilt_deg] if self.features == "plane" else [0.0, 0.0]
        sc.intrinsics_error = [float(v) for v in self.intrinsics_error]
        sc.cross = LaserCross(
            baseline=float(self.baseline),
            translation=[float(v) for v in self.translation],
            rpy_deg=[float(v) for v in self.rotation_deg],
        )
        return sc.validate()


def _sensor_and_law(cfg: StabilityConfig):
    """Sensor model and law of ``cfg``; NoEquilibriumError if the goal is not a valid equilibrium."""
    sc = cfg.scenario()
    try:
        sensor = make_sensor_model(sc, cfg.features)
    except ServoTermination as exc:
        raise NoEquilibriumError(f"no equilibrium at the goal for this configuration: {exc}") from None
    return sc, sensor, ServoLaw(sensor.features, sensor.ctx, cfg.law, sc.gain)


def sort_eigenvalues(ev) -> np.ndarray:
    """Eigenvalues sorted by real part (to 1e-9), then imaginary part."""
    ev = np.asarray(ev, complex)
    return np.array(sorted(ev, key=lambda z: (round(z.real, 9), z.imag)))


def _pairs(ev) -> list:
    """[[re, im], ...] for JSON (+ 0.0 turns -0.0 into 0.0)."""
    return [[float(z.real) + 0.0, float(z.imag) + 0.0] for z in ev]


def _result(sigma, A_eig, route: str) -> dict:
    sigma = sort_eigenvalues(sigma)
    return {
        "sigma": _pairs(sigma),
        "stable": bool(np.all(sigma.real > 0)),
        "A_eigenvalues": _pairs(sort_eigenvalues(A_eig)),
        "route": route,
    }


def goal_state(depth: float) -> np.ndarray:
    """Camera state q = (p_WC, rpy_WC) parallel to the plane z_W = 0 at distance Z*."""
    return np.array([0.0, 0.0, depth, np.pi, 0.0, 0.0])


def linearized_sigma(cfg: StabilityConfig) -> dict:
    """sigma from Drake's Linearize of the servo diagram at the goal.

    ``cfg.period == 0``: the continuous loop; ``cfg.period > 0``: the sampled loop
    (:func:`linearized_sampled`, other keys documented there).
    Returns:
        {"sigma": [[re, im]] x 3, "stable": bool, "A_eigenvalues": [[re, im]] x 6, "route"}.
    Raises:
        NoEquilibriumError (a ConfigError) when the goal is not an equilibrium.
    """
    if cfg.checked_period() > 0:
        return linearized_sampled(cfg)
    sc, _, _ = _sensor_and_law(cfg)
    sd = MakeFreeCameraServoDiagram(sc, cfg.features, cfg.law, log_period=None, with_noise=False)
    ctx = sd.diagram.CreateDefaultContext()
    sd.plant.GetMyMutableContextFromRoot(ctx).get_mutable_continuous_state_vector().SetFromVector(goal_state(sc.depth))
    return linearize_continuous_goal(sd.diagram, ctx, sc.gain, "linearize")


def linearize_continuous_goal(diagram, context, gain: float, route: str) -> dict:
    """Drake ``Linearize`` of a purely continuous servo diagram whose context holds the goal state.

    A has the task eigenvalues -lambda sigma and N_STRUCTURAL_ZEROS zeros (eq. 25); the zeros are the
    smallest in modulus. Used by the free camera (q = (p_WC, rpy)) and the kinematic arm (q = joints).
    Raises:
        ConfigError if the diagram has discrete or abstract state (Linearize would abort the process);
        NoEquilibriumError if a block cannot evaluate the goal (laser off the plane, singular features).
    """
    if context.num_discrete_state_groups() or context.num_abstract_states():
        raise ConfigError("linearization needs a purely continuous diagram (period = 0)")
    try:
        lin = Linearize(diagram, context, equilibrium_check_tolerance=1e-6)
    except ServoTermination as exc:
        raise NoEquilibriumError(f"no equilibrium at the goal for this configuration: {exc}") from None
    A_eig = np.linalg.eigvals(lin.A())
    task = A_eig[np.argsort(np.abs(A_eig))[N_STRUCTURAL_ZEROS:]]
    return _result(-task / gain, A_eig, route)


#: Body-twist components (V, Omega) left free by the plane-to-plane link at the parallel goal
#: (eq. 25): V_x, V_y, Omega_z; the task ones are V_z, Omega_x, Omega_y.
STRUCTURAL_TWIST = (0, 1, 5)
TASK_TWIST = (2, 3, 4)


def goal_pose_vector(depth: float) -> np.ndarray:
    """The 12-vector X_WC (R_WC column-major, p_WC) of :func:`goal_state`."""
    from pydrake.math import RotationMatrix

    from .systems import pose_to_vector

    q = goal_state(depth)
    return pose_to_vector(RotationMatrix(RollPitchYaw(q[3:])).matrix(), q[:3])


def tangent_basis(X_WC: np.ndarray) -> np.ndarray:
    """E (12x6): the variation of the 12-vector X_WC under a body twist xi = (v, w) at X_WC.

    d/ds [X_WC exp(s xi^)] at s = 0 = (vec(R_WC [w]x), R_WC v) (column-major vec, as the port).
    """
    from .geometry import skew
    from .systems import pose_to_vector, vector_to_pose

    R, _ = vector_to_pose(X_WC)
    E = np.zeros((12, 6))
    for i in range(3):
        E[:, i] = pose_to_vector(np.zeros((3, 3)), R[:, i])
        E[:, 3 + i] = pose_to_vector(R @ skew(np.eye(3)[i]), np.zeros(3))
    return E


def max_stable_gain(sigma, period: float) -> float:
    """Largest lambda keeping |1 - lambda T sigma_i| < 1 for all i: min 2 Re(sigma_i) / (T |sigma_i|^2).

    |1 - lambda T sigma|^2 < 1 <=> lambda T |sigma|^2 < 2 Re(sigma) for lambda > 0; 0.0 if some
    Re(sigma_i) <= 0 (then the sampled loop is unstable at every gain, like the continuous one).
    """
    sigma = np.asarray(sigma, complex)
    if np.any(sigma.real <= 0):
        return 0.0
    return float(np.min(2.0 * sigma.real / (period * np.abs(sigma) ** 2)))


def sampled_fields(sigma, gain: float, period: float) -> dict:
    """z = 1 - lambda T sigma (sorted), stable = all |z| < 1, max_stable_gain, period."""
    z = sort_eigenvalues(1.0 - gain * period * np.asarray(sigma, complex))
    return {
        "z": _pairs(z),
        "stable": bool(np.all(np.abs(z) < 1.0)),
        "max_stable_gain": max_stable_gain(sigma, period),
        "period": float(period),
    }


def linearized_sampled(cfg: StabilityConfig) -> dict:
    """The sampled loop (period T > 0) linearized by Drake at the goal.

    The purely discrete diagram (DiscreteFreeCameraPlant + feedthrough controller, no
    noise) has the 12-vector state X = (vec R_WC, p_WC) and the update
    X+ = F(X) = X exp(T xi(X)^), xi the twist of eq. 33. ``Linearize`` gives
    A_d = dF/dX (12x12) at the goal X* (parallel to the plane at Z*), where xi = 0.

    Separating the eigenvalues. Write E (12x6, :func:`tangent_basis`) for the
    variation of X under a body twist at X*. Since xi(X*) = 0,
    A_d = I + T E K with K = dxi/dX (6x12), hence A_d E = E (I + T K E): range(E),
    the tangent space of SE(3), is invariant and A_t = E^+ A_d E = I + T K E (6x6) is
    the map in the body-twist chart. The other 6 eigenvalues of A_d equal 1: they
    belong to the directions leaving SO(3) (R^T dR symmetric), the redundancy of the
    rotation-matrix parametrization, never reached by the loop. In A_t the
    columns of V_x, V_y, Omega_z are unit vectors (eq. 25: those motions leave the
    features unchanged, K E e_i = 0), so A_t is block triangular: 3 structural
    eigenvalues 1 and the 3 task eigenvalues z = eig of A_t restricted to
    (V_z, Omega_x, Omega_y). With K E = -lambda (C L^)^+ C L_s (eq. 33 linearized,
    ds = L_s xi dt), z_i = 1 - lambda T sigma_i, sigma_i = eig M(e*) (eq. 61):
    e_k+1 = (I - lambda T M) e_k to first order. Both properties are checked.

    Returns:
        {"z": [[re, im]] x 3, "sigma": (1 - z)/(lambda T), "stable": all |z| < 1,
         "A_eigenvalues": 12 eigenvalues of A_d, "max_stable_gain", "period", "route": "linearize-discrete"}.
    Raises:
        NoEquilibriumError (a ConfigError) when the goal is not an equilibrium.
    """
    T = cfg.checked_period()
    sc, _, _ = _sensor_and_law(cfg)
    sc.period = T
    sd = MakeFreeCameraServoDiagram(sc, cfg.features, cfg.law, log_period=None, with_noise=False, discrete_camera=True)
    ctx = sd.diagram.CreateDefaultContext()
    # Linearize on a mixed continuous/discrete diagram aborts the process: refuse it here.
    if ctx.num_continuous_states() or ctx.num_abstract_states() or ctx.num_discrete_state_groups() != 1:
        raise ConfigError("linearization of the sampled loop needs a purely discrete diagram with one state group")
    X_star = goal_pose_vector(sc.depth)
    sd.plant.GetMyMutableContextFromRoot(ctx).get_mutable_discrete_state_vector().SetFromVector(X_star)
    try:
        lin = Linearize(sd.diagram, ctx, equilibrium_check_tolerance=1e-9)
    except ServoTermination as exc:
        raise NoEquilibriumError(f"no equilibrium at the goal for this configuration: {exc}") from None
    A_d = lin.A()
    if abs(lin.time_period() - T) > 1e-15:
        raise ConfigError(f"period: the linearization has period {lin.time_period()}, expected {T}")
    E = tangent_basis(X_star)
    A_t = np.linalg.pinv(E) @ A_d @ E
    scale = max(1.0, np.abs(A_d).max())
    if (
        np.abs(A_d @ E - E @ A_t).max() > 1e-9 * scale
        or np.abs(A_t[:, STRUCTURAL_TWIST] - np.eye(6)[:, STRUCTURAL_TWIST]).max() > 1e-9 * scale
    ):
        raise ConfigError(
            "linearization: the tangent space or the structural directions (eq. 25) are not invariant at the goal"
        )
    z = np.linalg.eigvals(A_t[np.ix_(TASK_TWIST, TASK_TWIST)])
    sigma = (1.0 - z) / (sc.gain * T)
    out = _result(sigma, np.linalg.eigvals(A_d), "linearize-discrete")
    out.update(sampled_fields(sigma, sc.gain, T))
    return out


def intrinsic_scaling(KU: float, KV: float) -> np.ndarray:
    """diag(K_u, K_v, ..., K_u, K_v) (8x8): L_x~ = K_u L_x, L_y~ = K_v L_y (eq. 71)."""
    return np.diag(np.tile([KU, KV], 4))


def closed_loop_matrix(L_s: np.ndarray, L_hat: np.ndarray, W: np.ndarray) -> np.ndarray:
    """M(e*) = C L_s(e*) (C L^)^+ with C = W L^+ (eqs. 27, 36, 61)."""
    C = combination_matrix(L_hat, W)
    return C @ L_s @ np.linalg.pinv(C @ L_hat)


def direct_M(cfg: StabilityConfig) -> np.ndarray:
    """M(e*) of ``cfg`` from the interaction matrices (eqs. 18, 61, 69-72)."""
    sc, sensor, law = _sensor_and_law(cfg)
    n_star = np.array([0.0, 0.0, 1.0])
    p_CS = intersect_plane(n_star, -sc.depth, sensor.p_CO, sensor.u_C)
    L_x = spots_interaction(reference_points_X0(sensor.p_CO, sensor.u_C), p_CS, n_star)
    KU, KV = sc.intrinsics_error[:2]
    try:
        J = np.asarray(sensor.features.jacobian(sensor.ctx.x_star, sensor.ctx), float)
    except ServoTermination as exc:
        raise NoEquilibriumError(f"no equilibrium at the goal for this configuration: {exc}") from None
    L_s = J @ intrinsic_scaling(KU, KV) @ L_x
    return closed_loop_matrix(L_s, law.L_star, law.W)


def direct_sigma(cfg: StabilityConfig) -> dict:
    """sigma = eig(M(e*)) from the interaction matrices; A eigenvalues implied: -lambda sigma and 3 zeros
    (period 0), or with period T > 0 the sampled-loop fields of :func:`sampled_fields`."""
    T = cfg.checked_period()
    sigma = np.linalg.eigvals(direct_M(cfg))
    if T > 0:  # the sampled loop: z = 1 - lambda T sigma, A eigenvalues implied (9 ones, see linearized_sampled)
        out = _result(sigma, np.concatenate([1.0 - cfg.gain * T * sigma, np.ones(9)]), "direct")
        out.update(sampled_fields(sigma, cfg.gain, T))
        return out
    return _result(sigma, np.concatenate([-cfg.gain * sigma, np.zeros(N_STRUCTURAL_ZEROS)]), "direct")


# ----------------------------------------------------------------------------
# Vectorized direct route for stability maps.
# ----------------------------------------------------------------------------


def spots_interaction_batch(X0: np.ndarray, x: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """(N, 8, 6) stacked eq. 18 matrices at the plane n = (0, 0, 1) for N sensors.

    With n = (0, 0, 1): Pi0 = -Z, eps = n x (x, y, 1) = (-y, x, 0), so row i of
    spot (X0, Y0) is X0 / Pi0 (0, 0, -1/Z, -y, x, 0), likewise for Y0.
    Args: X0 (N, 4, 3), x (N, 4, 2) true normalized points, Z (N, 4) depths.
    """
    row = np.zeros(x.shape[:2] + (6,))
    row[..., 2] = -1.0 / Z
    row[..., 3] = -x[..., 1]
    row[..., 4] = x[..., 0]
    pi0 = -Z
    out = np.stack([X0[..., 0:1] * row, X0[..., 1:2] * row], axis=2) / pi0[..., None, None]
    return out.reshape(x.shape[0], 8, 6)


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


def rpy_matrices(rotations_deg: np.ndarray) -> np.ndarray:
    """(N, 3, 3) R = Rz(yaw) Ry(pitch) Rx(roll), Drake's RollPitchYaw convention (vectorized)."""
    r, p, y = np.radians(np.asarray(rotations_deg, float).reshape(-1, 3)).T
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            np.stack([-sp, cp * sr, cp * cr], -1),
        ],
        axis=1,
    )


def _rays_batch(baseline, rotations_deg, translations, direction_errors=None):
    """Laser origins and directions (N, 4, 3) of eqs. 202-203 for N crosses (laser_rays_C, vectorized).

    ``direction_errors``: None (parallel lasers) or (N, 4, 2) rotations (rad) of each laser about X and Y of L.
    """
    R = rpy_matrices(rotations_deg)
    p_CO = np.einsum("nij,kj->nki", R, baseline * LASER_AXES_L) + np.asarray(translations, float)[:, None, :]
    if direction_errors is None:
        u_C = np.repeat(R[:, None, :, 2], 4, axis=1)
    else:
        u_C = np.einsum("nij,nkj->nki", R, laser_directions_L(direction_errors))
    return p_CO, u_C


def _plane_jacobians(sc, p_CO, u_C, K, x_t, depth, w, ok):
    """Jacobians (N, 3, 8) of the plane features at x*, direction prior from the first image; updates ok."""
    N = len(p_CO)
    X_WC0 = initial_camera_pose(sc)
    n0, D0 = plane_in_camera(X_WC0.rotation().matrix(), X_WC0.translation(), N_W, D_W)
    n_u = u_C @ n0
    dist = p_CO @ n0 + D0
    with np.errstate(divide="ignore", invalid="ignore"):
        p0 = p_CO - (dist / n_u)[..., None] * u_C
        x0 = p0[..., :2] / p0[..., 2:3] * K[:, None, :2] + K[:, None, 2:]
    hit = np.all((n_u > 1e-9) & (dist < 0.0), axis=1) & np.all(p0[..., 2] > 1e-9, axis=1) & ok
    J = np.full((N, 3, 8), np.nan)
    idx = np.flatnonzero(hit)
    if idx.size:
        xi, fit_ok = fit_plane_global_batch(x0[idx], x_t[idx], depth)
        J[idx[fit_ok]] = plane_features_jacobian(x_t[idx[fit_ok]], depth, xi[fit_ok, 3:], w)
        hit[idx[~fit_ok]] = False
    msgs = {}
    for i in np.flatnonzero(ok & ~hit):
        msgs[int(i)] = (
            "singular_features: plane reconstruction (eq. 52) of the first image failed or "
            "a laser misses the plane at the first pose"
        )
    return J, msgs


def direct_sigma_batch(
    features: str,
    translations,
    rotations_deg,
    intrinsics_errors=None,
    depth: float = 0.60,
    baseline: float = 0.15,
    law: str = "constant",
) -> dict:
    """Vectorized direct route over N sensors sharing features, Z*, L.

    Args:
        translations, rotations_deg: (N, 3) cross poses; intrinsics_errors: (N, 4) or None.
    Returns:
        {"sigma": (N, 3) complex (NaN where there is no equilibrium), "stable": (N,) bool,
         "errors": {index: message}}. Same numbers as :func:`direct_sigma` (tested).
    """
    base = StabilityConfig(features=features, law=law, depth=depth, baseline=baseline)
    sc = base.scenario()
    t = np.asarray(translations, float).reshape(-1, 3)
    r = np.asarray(rotations_deg, float).reshape(-1, 3)
    N = len(t)
    K = (
        np.tile([1.0, 1.0, 0.0, 0.0], (N, 1))
        if intrinsics_errors is None
        else np.asarray(intrinsics_errors, float).reshape(N, 4)
    )
    fs = make_feature_set(features)
    p_CO, u_C = _rays_batch(baseline, r, t)
    errors = {}
    # Lasers hit Z = Z* (n = (0, 0, 1)) iff u_z > 0 and the origin is in front of the plane.
    bad_k = np.any(K[:, :2] <= 0.0, axis=1)
    bad = np.any((u_C[..., 2] <= 1e-9) | (p_CO[..., 2] >= depth), axis=1) | np.any(np.abs(r[:, :2]) >= 90.0, axis=1)
    for i in np.flatnonzero(bad | bad_k):
        errors[int(i)] = (
            "intrinsics_error: KU and KV must be > 0"
            if bad_k[i]
            else "laser_missed_plane: a laser does not reach the desired plane"
        )
    ok = ~(bad | bad_k)
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = (depth - p_CO[..., 2]) / u_C[..., 2]
        p_CS = p_CO + mu[..., None] * u_C
        x = p_CS[..., :2] / p_CS[..., 2:3]
        X0 = p_CO - (p_CO[..., 2] / u_C[..., 2])[..., None] * u_C
        x_t = x * K[:, None, :2] + K[:, None, 2:]  # eq. 69
        L_x = spots_interaction_batch(X0, x, p_CS[..., 2])
    L_x = L_x * np.tile(K[:, :2], 4)[:, :, None]  # eq. 71
    ctx0 = FeatureContext(L=baseline, Z_star=depth)
    corrected = isinstance(fs, CorrectedFeatures)
    ideal = None if corrected else ServoLaw(fs, ctx0, law, sc.gain)
    J = np.full((N, fs.k, 8), np.nan)
    if isinstance(fs, PlaneFeatures):
        J, msgs = _plane_jacobians(sc, p_CO, u_C, K, x_t, depth, ctx0.prior_weight, ok)
        errors.update(msgs)
        ok &= np.all(np.isfinite(J), axis=(1, 2))
    else:
        for i in np.flatnonzero(ok):
            ctx = FeatureContext(L=baseline, Z_star=depth, x_star=x_t[i])
            try:
                fs.value(x_t[i], ctx)  # raises on singular features, as make_sensor_model does
                J[i] = fs.jacobian(x_t[i], ctx)
            except ServoTermination as exc:
                errors[int(i)] = str(exc)
                ok[i] = False
    M = np.full((N, 3, 3), np.nan)
    idx = np.flatnonzero(ok)
    if ideal is not None:
        C = combination_matrix(ideal.L_star, ideal.W)
        right = np.linalg.pinv(C @ ideal.L_star)
        M[idx] = np.einsum("ij,njk,nkl,lm->nim", C, J[idx], L_x[idx], right)
    else:
        for i in idx:
            law_i = ServoLaw(fs, FeatureContext(L=baseline, Z_star=depth, x_star=x_t[i]), law, sc.gain)
            M[i] = closed_loop_matrix(J[i] @ L_x[i], law_i.L_star, law_i.W)
    sigma = np.full((N, 3), np.nan, complex)
    if idx.size:
        ev = np.linalg.eigvals(M[idx])
        sigma[idx] = np.array([sort_eigenvalues(s) for s in ev])
    stable = np.all(sigma.real > 0, axis=1) & np.all(np.isfinite(sigma), axis=1)
    return {"sigma": sigma, "stable": stable, "errors": errors, "M": M}
