"""Drake's ``Linearize`` of the servo loop at the goal: the continuous loop and the sampled one."""

from __future__ import annotations

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.primitives import Linearize

from ..camera import pose_to_vector, vector_to_pose
from ..errors import ConfigError, ServoTermination
from ..geometry import skew
from ..servo import MakeFreeCameraServoDiagram
from .config import NoEquilibriumError, StabilityConfig, sensor_and_law
from .results import StabilityResult

#: Task eigenvalues are those of A with the 3 smallest moduli removed.
N_STRUCTURAL_ZEROS = 3


def goal_state(depth: float) -> np.ndarray:
    """Camera state q = (p_WC, rpy_WC) parallel to the plane z_W = 0 at distance Z*."""
    return np.array([0.0, 0.0, depth, np.pi, 0.0, 0.0])


def linearized_sigma(cfg: StabilityConfig) -> StabilityResult:
    """sigma from Drake's Linearize of the servo diagram at the goal.

    ``cfg.period == 0``: the continuous loop; ``cfg.period > 0``: the sampled loop
    (:func:`linearized_sampled`, other keys documented there).
    Returns:
        StabilityResult (A_eigenvalues: 6 for the continuous loop).
    Raises:
        NoEquilibriumError (a ConfigError) when the goal is not an equilibrium.
    """
    if cfg.checked_period() > 0:
        if cfg.is_curved():
            raise ConfigError("period: a curved surface is analysed in the continuous loop only (period 0)")
        return linearized_sampled(cfg)
    sc, sensor, _ = sensor_and_law(cfg)
    sd = MakeFreeCameraServoDiagram(sc, cfg.features, cfg.law, log_period=None, with_noise=False, model=sensor.estimate)
    ctx = sd.diagram.CreateDefaultContext()
    q_star = curved_goal_state(sd, ctx, sc.depth) if cfg.is_curved() else goal_state(sc.depth)
    sd.plant.GetMyMutableContextFromRoot(ctx).get_mutable_continuous_state_vector().SetFromVector(q_star)
    out = linearize_continuous_goal(sd.diagram, ctx, sc.gain, "linearize")
    if cfg.is_curved():  # the equilibrium found on the part (on a plane it is the closed-form goal_state)
        out.extra["goal_state"] = [float(v) for v in q_star]
    return out


#: The state components the equilibrium search moves: z, roll and pitch (the task dof of the camera looking down);
#: x, y and yaw stay those of the plane's goal (the law leaves them free, eq. 25).
EQUILIBRIUM_DOF = (2, 3, 4)


def curved_goal_state(sd, ctx, depth: float) -> np.ndarray:
    """The equilibrium q* (p_WC, rpy_WC) of the continuous loop on a curved surface near the plane's goal.

    scipy.optimize.least_squares drives the camera's rates q_dot (the diagram's time derivatives) to zero over
    (z, roll, pitch), from the plane's goal shifted by the mean depth offset of its spots (a sphere's sagitta);
    if no such pose zeroes them, over all six components from there (an equilibrium off the plane's x, y, yaw).
    NoEquilibriumError when no pose zeroes them (|q_dot| > 1e-10 at the solution) or a block cannot evaluate.
    """
    from scipy.optimize import least_squares

    plant_ctx = sd.plant.GetMyMutableContextFromRoot(ctx)
    q0 = goal_state(depth)
    lasers = sd.diagram.GetSubsystemByName("laser_cross")

    def rates(u):
        q = q0.copy()
        q[list(EQUILIBRIUM_DOF)] = u
        return np.minimum(rates_at(sd, ctx, q), 1e3)

    plant_ctx.get_mutable_continuous_state_vector().SetFromVector(q0)
    try:
        offset = float(np.mean(lasers.GetOutputPort("p_CS").Eval(lasers.GetMyContextFromRoot(ctx))[2::3]) - depth)
    except ServoTermination as exc:
        raise NoEquilibriumError(f"no equilibrium near the goal: {exc}") from None
    tol = dict(xtol=1e-15, ftol=1e-15, gtol=1e-15)
    sol = least_squares(rates, q0[list(EQUILIBRIUM_DOF)] - [offset, 0.0, 0.0], **tol)
    q = q0.copy()
    q[list(EQUILIBRIUM_DOF)] = sol.x
    if not np.all(np.abs(sol.fun) < 1e-10):  # none with x, y, yaw at the plane's goal: let all six move
        sol = least_squares(lambda u: np.minimum(rates_at(sd, ctx, u), 1e3), q, method="trf", **tol)
        q = sol.x
    if not np.all(np.abs(rates_at(sd, ctx, q)) < 1e-10):
        raise NoEquilibriumError(f"no equilibrium near the goal: |q_dot| = {np.abs(sol.fun).max():.3g} at best")
    return q


def rates_at(sd, ctx, q: np.ndarray) -> np.ndarray:
    """The camera's state derivative q_dot at the state q (the context's plant state is set to q)."""
    sd.plant.GetMyMutableContextFromRoot(ctx).get_mutable_continuous_state_vector().SetFromVector(q)
    try:
        return sd.diagram.EvalTimeDerivatives(ctx).CopyToVector()
    except ServoTermination:
        return np.full(6, np.inf)


def linearize_continuous_goal(diagram, context, gain: float, route: str) -> StabilityResult:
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
    return StabilityResult.continuous(-task / gain, A_eig, route)


#: Body-twist components (V, Omega) left free by the plane-to-plane link at the parallel goal
#: (eq. 25): V_x, V_y, Omega_z; the task ones are V_z, Omega_x, Omega_y.
STRUCTURAL_TWIST = (0, 1, 5)
TASK_TWIST = (2, 3, 4)


def goal_pose_vector(depth: float) -> np.ndarray:
    """The 12-vector X_WC (R_WC column-major, p_WC) of :func:`goal_state`."""
    q = goal_state(depth)
    return pose_to_vector(RotationMatrix(RollPitchYaw(q[3:])).matrix(), q[:3])


def tangent_basis(X_WC: np.ndarray) -> np.ndarray:
    """E (12x6): the variation of the 12-vector X_WC under a body twist xi = (v, w) at X_WC.

    d/ds [X_WC exp(s xi^)] at s = 0 = (vec(R_WC [w]x), R_WC v) (column-major vec, as the port).
    """
    R, _ = vector_to_pose(X_WC)
    E = np.zeros((12, 6))
    for i in range(3):
        E[:, i] = pose_to_vector(np.zeros((3, 3)), R[:, i])
        E[:, 3 + i] = pose_to_vector(R @ skew(np.eye(3)[i]), np.zeros(3))
    return E


def linearized_sampled(cfg: StabilityConfig) -> StabilityResult:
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
        StabilityResult with z, sigma = (1 - z)/(lambda T), stable = all |z| < 1, the 12 eigenvalues
        of A_d, max_stable_gain, period and route ``linearize-discrete``.
    Raises:
        NoEquilibriumError (a ConfigError) when the goal is not an equilibrium.
    """
    T = cfg.checked_period()
    sc, sensor, _ = sensor_and_law(cfg)
    sc.period = sc.duration = T  # one period: the run-length bounds of a simulation do not apply
    sd = MakeFreeCameraServoDiagram(
        sc, cfg.features, cfg.law, log_period=None, with_noise=False, discrete_camera=True, model=sensor.estimate
    )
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
    return StabilityResult.sampled(sigma, np.linalg.eigvals(A_d), "linearize-discrete", sc.gain, T)
