"""Tracking a moving surface: the steady lag of the sampled loop, its compensation and their stability.

The loop, to first order about the goal, in one task mode (an eigenvalue sigma of M = L K*, eq. 61) with a target
whose error drifts at the constant rate r, period T and N frames of latency (docs/tracking.md derives it):

    e_k+1 = e_k + T r - T sigma a_k,   a_k = c_k-N,   c_k = lambda e_k + f r^_k,

with r^ the feedforward's estimate of the drift (feedforward.py; f = 0 for the proportional law). Its fixed point
is the steady lag: e = r / (lambda sigma) for the proportional law, whatever T and N (the loop is type 1), and
0 with either estimate. :func:`mode_matrices` writes the mode as x_k+1 = A x_k + B r; :func:`mode_roots` and
:func:`max_stable_gain_mode` are the polynomial route (det(zI - A) = 0, as faults/stability.py for the plain law),
:func:`linearized_tracking` Drake's route: the Jacobian of the diagram's discrete update (camera, delay line and
feedforward are three discrete groups, so Drake's ``Linearize`` would abort: faults.stability.discrete_linearization).

The measured lags: :func:`steady_depth` solves the exact steady state of a plane receding along its normal
(the camera parallel at the depth where the law's V_z equals the plane's speed), :func:`measured_lag` simulates a
run and reads its depth and angular lag, :func:`lag_table` is the table of docs/tracking.md.
"""

from __future__ import annotations

import copy
import dataclasses as dc

import numpy as np

from .config import Scenario, load_scenario
from .config.run import RunConfig
from .config.surface import SurfaceConfig, SurfaceMotion
from .errors import ConfigError
from .faults.stability import _first_unstable, discrete_linearization, stacked_discrete_state
from .feedforward import integral_gain, kalman_gains
from .geometry import intersect_plane, plane_in_camera
from .servo import MakeServoDiagram
from .simulate import simulate
from .systems import normalize, project, vector_to_pose

#: How much farther than Z* a tracking run starts (m), parallel to the surface.
START_OFFSET = 0.02
#: Rows of the table: (label, twist in S) at 1, 2 and 5 mm/s receding along the normal and 0.5 deg/s about x_S.
TABLE_MOTIONS = (
    ("1 mm/s along n", (0.0, 0.0, 0.0, 0.0, 0.0, -0.001)),
    ("2 mm/s along n", (0.0, 0.0, 0.0, 0.0, 0.0, -0.002)),
    ("5 mm/s along n", (0.0, 0.0, 0.0, 0.0, 0.0, -0.005)),
    ("0.5 deg/s about x_S", (float(np.radians(0.5)), 0.0, 0.0, 0.0, 0.0, 0.0)),
)


def mode_matrices(sigma, gain: float, period: float, latency: int, feedforward: str = "none"):
    """(A, B) of one task mode: x_k+1 = A x_k + B r (module docstring), x = (e, filter states, c_k-1..c_k-N).

    Filter states: ``kalman`` (e^-, r^-) with the gains of feedforward.kalman_gains (its model of the camera's
    rate is the applied command a, L* K* = I); ``integral`` r^_k-1 (gain feedforward.integral_gain); none for
    ``none``. Complex sigma is accepted.
    """
    nf = {"none": 0, "kalman": 2, "integral": 1}[feedforward]
    n = 1 + nf + latency
    T, lam = float(period), float(gain)
    E = np.eye(n + 1, dtype=complex)  # rows: the state coordinates and the input r (last)
    e, hist, r_in = E[0], [E[1 + nf + j] for j in range(latency)], E[n]
    if feedforward == "kalman":
        m1, m2 = kalman_gains(T)
        y = e - E[1]
        e_hat, r_hat = E[1] + m1 * y, E[2] + m2 * y
    elif feedforward == "integral":
        r_hat = E[1] + integral_gain(lam) * T * e
    c = lam * e + (r_hat if nf else 0.0)
    a = hist[-1] if latency else c
    rows = [e + T * r_in - T * sigma * a]
    if feedforward == "kalman":
        rows += [e_hat + T * r_hat - T * a, r_hat]
    elif feedforward == "integral":
        rows += [r_hat]
    rows += [c] + hist[:-1] if latency else []
    M = np.array(rows)
    return M[:, :n], M[:, n]


def mode_roots(sigma, gain: float, period: float, latency: int, feedforward: str = "none") -> np.ndarray:
    """The roots of det(zI - A) of each mode sigma (sorted by modulus)."""
    z = np.concatenate(
        [np.linalg.eigvals(mode_matrices(s, gain, period, latency, feedforward)[0]) for s in np.atleast_1d(sigma)]
    )
    return z[np.argsort(np.abs(z), kind="stable")]


def steady_error(sigma, gain: float, period: float, latency: int, feedforward: str, rate: float) -> complex:
    """The fixed point of the mode's e for the drift rate r: (I - A)^-1 B r (r / (lambda sigma) without estimate)."""
    A, B = mode_matrices(sigma, gain, period, latency, feedforward)
    return complex(np.linalg.solve(np.eye(len(A)) - A, B * rate)[0])


def max_stable_gain_mode(sigma, period: float, latency: int, feedforward: str = "none") -> float:
    """The largest lambda (1/s) keeping every root of every mode sigma inside the unit circle (bisected)."""
    sigma = np.atleast_1d(np.asarray(sigma, complex))

    def radius(lam: float) -> float:
        return float(np.max(np.abs(mode_roots(sigma, lam, period, latency, feedforward))))

    return _first_unstable(radius, 2.02 / (period * float(np.min(np.abs(sigma)))))


def linearized_tracking(run: RunConfig, drake_linearize: bool | None = None) -> np.ndarray:
    """The eigenvalues of the discrete update of ``run``'s loop linearized at the goal (still plane).

    ``drake_linearize``: True Drake's ``Linearize`` (one discrete group only: the diagram is checked first, since
    Linearize aborts the process on several groups or mixed state; ConfigError otherwise), False the Jacobian of
    ``EvalUniquePeriodicDiscreteUpdate`` in AutoDiffXd (faults.stability.discrete_linearization, any number of
    groups), None the first where it applies. The task roots are those of :func:`mode_roots` for the sigmas of
    M; the others are the 6 of the rotation matrix's redundancy and the 3 structural directions (1), the 3N
    delayed structural twists (0) and, with the Kalman filter, those of its k - 3 extra components. ``run`` is
    copied: noise-free, no loggers.
    """
    if not run.scenario.surface.motion.is_still():
        raise ConfigError(
            "surface: the linearization at the goal needs a still surface (a moving one has no equilibrium)"
        )
    sd = MakeServoDiagram(copy.deepcopy(run), log=False, with_noise=False)
    if not sd.discrete_camera:
        raise ConfigError("linearization of the tracking loop needs the discrete camera (period > 0)")
    from .stability import goal_pose_vector

    ctx = sd.diagram.CreateDefaultContext()
    if "feedforward" in sd.parts:  # the filter starts at NaN (no measurement yet): the goal's estimate is 0
        ff = sd.parts["feedforward"]
        ff.GetMyMutableContextFromRoot(ctx).get_mutable_discrete_state_vector().SetZero()
    sd.plant.GetMyMutableContextFromRoot(ctx).get_mutable_discrete_state_vector().SetFromVector(
        goal_pose_vector(run.scenario.depth)
    )
    one_group = ctx.num_discrete_state_groups() == 1 and not (ctx.num_continuous_states() or ctx.num_abstract_states())
    if drake_linearize and not one_group:
        raise ConfigError(
            f"linearize: Drake's Linearize needs one discrete state group, this loop has "
            f"{ctx.num_discrete_state_groups()} (camera, delay line, feedforward); use the update's Jacobian"
        )
    if one_group and drake_linearize is not False:
        from pydrake.systems.primitives import Linearize

        return np.linalg.eigvals(Linearize(sd.diagram, ctx, equilibrium_check_tolerance=1e-9).A())
    A, _ = discrete_linearization(sd.diagram, ctx)
    assert A.shape[0] == len(stacked_discrete_state(ctx))
    return np.linalg.eigvals(A)


def _receding(scenario: Scenario, twist, gain: float | None = None, latency: int | None = None) -> Scenario:
    sc = copy.deepcopy(scenario)
    sc.surface = SurfaceConfig(motion=SurfaceMotion(twist=[float(v) for v in twist]))
    if gain is not None:
        sc.gain = float(gain)
    if latency is not None:
        sc.faults.latency_frames = int(latency)
    return sc.validate()


def depth_error_rate(run: RunConfig, depth: float) -> float:
    """The law's V_z (m/s) with the camera parallel to the plane at ``depth`` (ideal geometry of the run's sensor):
    -lambda (K* e(Z))_z, e(Z) the features of the image of the plane n = (0, 0, 1), D = -Z."""
    sd = MakeServoDiagram(run, log=False, with_noise=False)
    return _vz(sd, run.scenario, depth)


def _vz(sd, sc: Scenario, depth: float) -> float:
    sensor = sd.sensor
    pixels = project(sc.intrinsics, intersect_plane(np.array([0.0, 0.0, 1.0]), -depth, sensor.p_CO, sensor.u_C))
    x = normalize(sensor.intrinsics, pixels.reshape(8)).reshape(4, 2)
    e = np.asarray(sensor.features.value(x, sensor.ctx), float) - sensor.s_star
    return float(sd.law.twist(x, None, e)[2])


def steady_depth(run: RunConfig, speed: float) -> float:
    """The exact steady depth lag Z - Z* (m) of the proportional law for a plane receding at ``speed`` (m/s) along
    its normal: the root of V_z(Z) = speed (scipy brentq), the camera parallel (the ideal sensor keeps it so).

    Independent of T and N (at the steady state the command is constant, so its delay changes nothing). For the
    features linear in Z at a parallel pose (plane, area-angles, decoupled, corrected) it is speed / lambda; for
    the points (1/Z) it is (speed / lambda) / (1 - speed / (lambda Z*)) (docs/tracking.md).
    """
    from scipy.optimize import brentq

    sd = MakeServoDiagram(run, log=False, with_noise=False)
    Z0 = run.scenario.depth
    f = lambda Z: _vz(sd, run.scenario, Z) - speed  # noqa: E731
    hi = Z0 + 4.0 * abs(speed) / run.scenario.gain + 1e-3
    return float(brentq(f, Z0 - 1e-9, hi, xtol=1e-14, rtol=1e-13)) - Z0


@dc.dataclass
class Lag:
    """The end of a tracking run: depth lag Z - Z* (m) and angular lag (rad, optical axis to normal), end reason;
    ``t``, ``depth_t``, ``angle_t``: the same lags at every logged sample."""

    depth: float
    angle: float
    reason: str
    t: np.ndarray = dc.field(default_factory=lambda: np.zeros(0), repr=False)
    depth_t: np.ndarray = dc.field(default_factory=lambda: np.zeros(0), repr=False)
    angle_t: np.ndarray = dc.field(default_factory=lambda: np.zeros(0), repr=False)


def measured_lag(run: RunConfig) -> Lag:
    """Simulate ``run`` and read its lag at each logged sample against the plane where it then is (the last one:
    ``depth``, ``angle``)."""
    r = simulate(run)
    from .surfaces import make_surface

    surface = make_surface(run.scenario.surface)
    depth, angle = np.zeros(len(r.t)), np.zeros(len(r.t))
    for k, (t, x) in enumerate(zip(r.t, r.X_WC)):
        R_WC, p_WC = vector_to_pose(x)
        n_W, d_W = surface.plane(surface.pose(t))
        n_C, D = plane_in_camera(R_WC, p_WC, n_W, d_W)
        angle[k] = np.arctan2(np.hypot(n_C[0], n_C[1]), n_C[2])
        depth[k] = -D / n_C[2] - run.scenario.depth
    return Lag(float(depth[-1]), float(angle[-1]), r.reason, np.asarray(r.t, float), depth, angle)


def tracking_run(features: str, twist, feedforward: str = "none", *, gain=None, latency=None, duration=60.0,
                 scenario: Scenario | None = None) -> RunConfig:  # fmt: skip
    """A run started parallel to the surface, START_OFFSET farther than Z*, the surface moving with ``twist`` (in S;
    the paper's gain unless ``gain``). Not at the goal itself: the plane features identify the laser direction
    from the first image, which the desired image alone does not determine."""
    sc = _receding(scenario or load_scenario("ideal"), twist, gain, latency)
    sc.initial_distance, sc.initial_tilt_deg = sc.depth + START_OFFSET, [0.0, 0.0]
    sc.duration = float(duration)
    return RunConfig(scenario=sc, features=features, feedforward=feedforward, log_period=sc.period).validate()


def lag_table(
    features=None, feedforwards=("none", "kalman"), duration: float = 60.0, motions=TABLE_MOTIONS, gain=None,
    on_lag=None,
) -> list:  # fmt: skip
    """Rows (motion, features, feedforward, closed form, measured, measured / closed form, end reason), at the
    paper's gain unless ``gain``: the depth lag (mm) for the motions along n, the angular lag (deg) for a rotation
    (closed form omega / lambda, first order). ``on_lag(label, features, feedforward, run, lag)`` after each run."""
    from .features import feature_names

    rows = []
    for label, twist in motions:
        rotation = any(twist[:3])
        for fs in features or feature_names():
            closed = None
            for ff in feedforwards:
                run = tracking_run(fs, twist, ff, gain=gain, duration=duration)
                if closed is None:
                    lam = run.scenario.gain
                    closed = (
                        np.degrees(np.linalg.norm(twist[:3]) / lam) if rotation else 1e3 * steady_depth(run, -twist[5])
                    )
                lag = measured_lag(run)
                if on_lag is not None:
                    on_lag(label, fs, ff, run, lag)
                got = np.degrees(lag.angle) if rotation else 1e3 * lag.depth
                rows.append((label, fs, ff, float(closed), float(got), float(got / closed), lag.reason))
    return rows
