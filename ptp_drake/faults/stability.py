"""The sampled loop with N frames of latency: Drake's discrete Linearize on the loop with the delay line.

With the command of t_k computed from the image of t_(k-N), the task error obeys to first order
e_(k+1) = e_k - lambda T M e_(k-N) (M = M(e*), eq. 61), so each sigma_i of M gives the N + 1 roots z of

    z^N (z - 1) + lambda T sigma_i = 0,

and the loop is stable iff every |z| < 1. For a real sigma the bound is closed-form:
lambda T sigma < 2 sin(pi / (2 (2N + 1))) (N = 0: 2, N = 1: 1, N = 2: 0.618, N = 3: 0.445).

Two routes, as for the loop without latency (stability.py):

* :func:`delayed_roots` / :func:`max_stable_gain_delayed`: the polynomial above from given sigmas.
* :func:`linearized_sampled_latency`: Drake's ``Linearize`` of the purely discrete diagram
  (DiscreteFreeCameraPlant, feedthrough controller, CommandDelay): A_d on the 12 pose states and the
  6N delay states. Projected on the tangent space of the pose (stability.tangent_basis) and with the
  three structural directions V_x, V_y, Omega_z removed (eigenvalue 1, eq. 25), it has 3N zeros (the
  delayed structural twist components, which drive nothing else) and the 3 (N + 1) task roots. A_d is
  affine in lambda at the goal (xi = 0 there, and the twist is lambda times a function of the image),
  so two linearizations give A_d(lambda) for every lambda and the largest stable gain is bisected on it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ConfigError, ServoTermination
from ..servo import MakeFreeCameraServoDiagram

#: Largest latency the linearization analyses (frames): AutoDiffXd carries 12 + 6N derivatives through every
#: block (N = 10: about 1 s; N = 50: about 2 min). Simulation accepts up to MAX_LATENCY_FRAMES.
MAX_ANALYSED_LATENCY = 10
#: Relative accuracy of the bisected largest stable gain.
GAIN_RTOL = 1e-9


def check_latency(latency: Any) -> int:
    """``latency`` as an int in [0, MAX_ANALYSED_LATENCY] (frames), else ConfigError."""
    from ..validation import is_integer, show

    if not is_integer(latency) or not 0 <= int(latency) <= MAX_ANALYSED_LATENCY:
        raise ConfigError(f"latency: must be an integer in [0, {MAX_ANALYSED_LATENCY}] frames, got {show(latency)}")
    return int(latency)


def delayed_roots(sigma, gain: float, period: float, latency: int) -> np.ndarray:
    """The 3 (N + 1) roots z of z^N (z - 1) + lambda T sigma_i = 0 (sorted by modulus, then angle)."""
    roots = []
    for s in np.atleast_1d(np.asarray(sigma, complex)):
        coef = np.zeros(latency + 2, complex)  # z^(N+1) - z^N + lambda T sigma, highest power first
        coef[0] += 1.0
        coef[1] -= 1.0
        coef[-1] += gain * period * s
        roots.append(np.roots(coef))
    z = np.concatenate(roots) if roots else np.zeros(0, complex)
    return _sorted(z)


def _sorted(z: np.ndarray) -> np.ndarray:
    """Sorted by modulus (to 1e-12), then angle."""
    return z[np.lexsort((np.angle(z), np.round(np.abs(z), 12)))]


def closed_form_gain_bound(latency: int) -> float:
    """The largest stable lambda T sigma for a real sigma: 2 sin(pi / (2 (2N + 1)))."""
    return float(2.0 * np.sin(np.pi / (2.0 * (2 * latency + 1))))


def _first_unstable(radius, g_hi: float) -> float:
    """Smallest g in (0, g_hi] with radius(g) >= 1 (scan on a geometric grid, then bisection); inf if none."""
    grid = g_hi * np.geomspace(1e-6, 1.0, 400)
    prev = 0.0
    for g in grid:
        if radius(g) >= 1.0:
            lo, hi = prev, g
            while hi - lo > GAIN_RTOL * hi:
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if radius(mid) >= 1.0 else (mid, hi)
            return 0.5 * (lo + hi)
        prev = g
    return float("inf")


def max_stable_gain_delayed(sigma, period: float, latency: int) -> float:
    """Largest lambda keeping every root of z^N (z - 1) + lambda T sigma_i inside the unit circle (1/s).

    0.0 if some Re(sigma_i) <= 0 (unstable at every gain).
    """
    sigma = np.asarray(sigma, complex)
    if np.any(sigma.real <= 0):
        return 0.0
    g_hi = 2.02 / float(np.min(np.abs(sigma)))  # some |z| >= 1 once lambda T |sigma| >= 2 (product of the roots)
    g = _first_unstable(lambda g: float(np.max(np.abs(delayed_roots(sigma, g, 1.0, latency)))), g_hi)
    return g / period


def _discrete_loop(cfg, latency: int, gain: float):
    """The purely discrete free-camera loop of ``cfg`` with ``latency`` frames at ``gain``: (diagram, context
    at the goal, indices of the camera pose in the stacked discrete state, scenario)."""
    from ..stability import goal_pose_vector, sensor_and_law

    sc, sensor, _ = sensor_and_law(cfg)
    sc.period, sc.gain = cfg.checked_period(), float(gain)
    sc.duration = sc.period  # one period: the run-length bounds of a simulation do not apply
    sc.faults.latency_frames = latency
    sd = MakeFreeCameraServoDiagram(
        sc, cfg.features, cfg.law, log_period=None, with_noise=False, discrete_camera=True, model=sensor.estimate
    )
    ctx = sd.diagram.CreateDefaultContext()
    plant: Any = sd.plant
    cam = plant.GetMyMutableContextFromRoot(ctx).get_mutable_discrete_state_vector()
    cam.SetFromVector(np.arange(1.0, 13.0) * 1e3)  # marks the camera's slots in the stacked state
    full = stacked_discrete_state(ctx)
    idx = np.array([int(np.flatnonzero(full == 1e3 * (i + 1))[0]) for i in range(12)])
    cam.SetFromVector(goal_pose_vector(sc.depth))
    return sd.diagram, ctx, idx, sc


def stacked_discrete_state(context) -> np.ndarray:
    """Every discrete state group of ``context``, concatenated in group order."""
    return np.concatenate(
        [context.get_discrete_state(i).get_value() for i in range(context.num_discrete_state_groups())]
    )


def discrete_linearization(diagram, context, equilibrium_tolerance: float = 1e-9) -> tuple[np.ndarray, float]:
    """(A_d, T): the Jacobian of the unique periodic discrete update of ``diagram`` at ``context``.

    What Drake's ``Linearize`` computes for a discrete system, for a diagram whose state is split in
    several discrete groups (the camera and the delay line): ``Linearize`` accepts one group only and
    aborts the process otherwise, so the diagram is converted to AutoDiffXd and Drake's
    ``EvalUniquePeriodicDiscreteUpdate`` is differentiated with respect to the stacked state.
    ConfigError unless the diagram is purely discrete with one periodic update; NoEquilibriumError
    when a block cannot evaluate the goal or the state is not a fixed point.
    """
    from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

    from ..stability import NoEquilibriumError

    if context.num_continuous_states() or context.num_abstract_states():
        raise ConfigError("linearization of the sampled loop needs a purely discrete diagram")
    attr = diagram.GetUniquePeriodicDiscreteUpdateAttribute()
    if attr is None:
        raise ConfigError("linearization of the sampled loop needs one periodic discrete update")
    x = stacked_discrete_state(context)
    ad = diagram.ToAutoDiffXd()
    ctx = ad.CreateDefaultContext()
    ctx.SetTimeStateAndParametersFrom(context)
    x_ad = InitializeAutoDiff(x).reshape(-1)
    start = 0
    for i in range(ctx.num_discrete_state_groups()):
        n = ctx.get_discrete_state(i).size()
        ctx.get_mutable_discrete_state(i).SetFromVector(x_ad[start : start + n])
        start += n
    try:
        upd = ad.EvalUniquePeriodicDiscreteUpdate(ctx)
    except ServoTermination as exc:
        raise NoEquilibriumError(f"no equilibrium at the goal for this configuration: {exc}") from None
    x_next = np.concatenate([upd.get_vector(i).CopyToVector() for i in range(upd.num_groups())])
    if np.abs(ExtractValue(x_next).reshape(-1) - x).max() > equilibrium_tolerance:
        raise NoEquilibriumError("no equilibrium at the goal for this configuration: the state is not a fixed point")
    return ExtractGradient(x_next).reshape(len(x), len(x)), float(attr.period_sec())


def reduced_loop_matrices(cfg, latency: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R0, R1, A_d): the loop matrix in the tangent chart without the structural directions, R(lambda) =
    R0 + lambda R1 ((3 + 6N) square), and Drake's A_d at ``cfg.gain``."""
    from ..stability import STRUCTURAL_TWIST, goal_pose_vector, tangent_basis

    T = cfg.checked_period()
    mats = []
    for gain in (cfg.gain, 2.0 * cfg.gain):
        diagram, ctx, idx, sc = _discrete_loop(cfg, latency, gain)
        A, period = discrete_linearization(diagram, ctx)
        if abs(period - T) > 1e-15:
            raise ConfigError(f"period: the linearization has period {period}, expected {T}")
        mats.append(A)
    A1 = (mats[1] - mats[0]) / cfg.gain
    A0 = mats[0] - cfg.gain * A1
    n = A0.shape[0]
    other = np.setdiff1d(np.arange(n), idx)
    B = np.zeros((n, 6 + len(other)))
    B[idx, :6] = tangent_basis(goal_pose_vector(sc.depth))
    B[other, 6:] = np.eye(len(other))
    Bp = np.linalg.pinv(B)
    keep = np.setdiff1d(np.arange(B.shape[1]), STRUCTURAL_TWIST)
    Rs = []
    for A in (A0, A1):
        At = Bp @ A @ B
        scale = max(1.0, np.abs(A).max())
        if np.abs(A @ B - B @ At).max() > 1e-9 * scale:
            raise ConfigError("linearization: the tangent space of the pose is not invariant at the goal")
        Rs.append(At[np.ix_(keep, keep)])
    return Rs[0], Rs[1], mats[0]


def _result(sigma, z, A_eig, route: str, max_gain: float, T: float, latency: int):
    """StabilityResult of the loop with latency: z the 3 (N + 1) task roots, stable iff all |z| < 1."""
    from ..stability import StabilityResult, sort_eigenvalues

    return StabilityResult(
        sort_eigenvalues(sigma),
        bool(np.all(np.abs(z) < 1.0)),
        sort_eigenvalues(A_eig),
        route,
        z,
        float(max_gain),
        float(T),
        {"latency_frames": latency, "spectral_radius": float(np.max(np.abs(z)))},
    )


def _checked(cfg, latency) -> tuple[int, float]:
    latency = check_latency(latency)
    T = cfg.validate().checked_period()
    if not T > 0:
        raise ConfigError("latency: the latency analysis needs a sampled loop (--period T > 0)")
    return latency, T


def linearized_sampled_latency(cfg, latency: int):
    """The sampled loop with ``latency`` frames linearized at the goal through Drake (module docstring).

    Returns:
        StabilityResult: ``sigma`` (from the loop without latency, stability.linearized_sampled), ``z``
        the 3 (N + 1) task roots of A_d, ``stable`` (all |z| < 1), ``max_stable_gain`` (1/s, bisected on
        A_d(lambda)), the eigenvalues of A_d, ``extra``: ``latency_frames``, ``spectral_radius``.
    """
    from ..stability import linearized_sampled

    latency, T = _checked(cfg, latency)
    R0, R1, A_d = reduced_loop_matrices(cfg, latency)
    ev = np.linalg.eigvals(R0 + cfg.gain * R1)
    z = _sorted(ev[np.argsort(np.abs(ev))][3 * latency :])  # drop the 3N zeros of the delayed structural twists
    sigma_z = z**latency * (1.0 - z) / (cfg.gain * T)  # each root gives back its sigma (module docstring)
    lam_hi = 2.02 / (T * max(float(np.min(np.abs(sigma_z))), 1e-12))

    def radius(lam: float) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(R0 + lam * R1))))

    sigma = linearized_sampled(cfg).sigma
    return _result(sigma, z, np.linalg.eigvals(A_d), "linearize-discrete", _first_unstable(radius, lam_hi), T, latency)


def direct_sampled_latency(cfg, latency: int):
    """The same result from the direct sigma = eig M(e*) and the polynomial z^N (z - 1) + lambda T sigma."""
    from ..stability import direct_M

    latency, T = _checked(cfg, latency)
    sigma = np.linalg.eigvals(direct_M(cfg))
    z = delayed_roots(sigma, cfg.gain, T, latency)
    A_eig = np.concatenate([z, np.zeros(3 * latency), np.ones(3 + 6)])  # the implied spectrum (module docstring)
    return _result(sigma, z, A_eig, "direct", max_stable_gain_delayed(sigma, T, latency), T, latency)
