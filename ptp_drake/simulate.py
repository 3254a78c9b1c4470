"""Run a servo diagram, classify the outcome and write the result files."""

from __future__ import annotations

import csv
import io
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import EventStatus

from .arm.diagrams import DYNAMIC_TIME_STEP
from .camera import normalize
from .config import ArmConfig, Scenario
from .config.run import RunConfig, save_run
from .diagrams import ServoDiagram, aligned_histories
from .errors import ConfigError, ServoTermination
from .faults.systems import fault_summary
from .features import FeatureSet, feature_names
from .features.base import is_paper_cross
from .geometry import plane_in_camera
from .outputs import atomic_write_json, atomic_write_text, check_output_dir, check_output_file
from .servo import MakeServoDiagram, run_of
from .surfaces import Pose
from .systems import vector_to_pose

if TYPE_CHECKING:
    from .sensing.identify import EpipolarModel

#: ||e|| above this multiple of ||e(0)|| counts as divergence.
DIVERGENCE_RATIO = 20.0
#: Integrator target accuracy of a continuous (period 0) run.
CONTINUOUS_ACCURACY = 1e-10
#: Files ``simulate`` writes into its output directory (a rerun removes the ones it does not rewrite).
SIMULATE_FILES = ("trajectory.csv", "run.yaml", "summary.json", "servo.png", "image.png", "frames/frame_*.png")


@dataclass
class SimulationResult:
    """Time histories and outcome of one run."""

    features: str
    law: str
    scenario: Scenario
    plant: str
    t: np.ndarray
    e: np.ndarray
    v: np.ndarray
    X_WC: np.ndarray
    pixels: np.ndarray
    reason: str
    message: str
    wall_time_s: float
    s_star: np.ndarray
    x_star_pixels: np.ndarray
    extra: dict = field(default_factory=dict)
    #: Joint angles (arm runs only), one row per sample.
    q: np.ndarray | None = None
    #: ``--sensing rendered --save-frames N``: (t, image, SpotDetection) of the kept frames.
    frames: list = field(default_factory=list)
    #: The run (``run.yaml``): what ``simulate --config`` replays.
    run: RunConfig | None = None
    #: The identification's model the detector used (rendered runs, ServoDiagram.sensor.epipolar()).
    epipolar: EpipolarModel | None = None
    #: Rendered runs: per sample, True once a frame had all four spots (before it, e was not measured: null in
    #: summary.json, empty cells in trajectory.csv). None: every sample was measured.
    measured: np.ndarray | None = None

    @property
    def converged(self) -> bool:
        """True when the run ended with reason ``converged``."""
        return self.reason == "converged"

    @property
    def sim_time_s(self) -> float:
        """Simulated time of the last logged sample (s)."""
        return float(self.t[-1]) if len(self.t) else 0.0

    def fixed_point_C(self) -> np.ndarray:
        """The initial camera origin expressed in the current camera frame (Figs. 7c/7d)."""
        if len(self.X_WC) == 0:
            return np.zeros((0, 3))
        p0 = vector_to_pose(self.X_WC[0])[1]
        out = []
        for X in self.X_WC:
            R, p = vector_to_pose(X)
            out.append(R.T @ (p0 - p))
        return np.array(out)

    def summary(self) -> dict:
        """The fields of ``summary.json`` (numbers only, no NaN; the error norms null when e was never measured)."""
        e = self.e if self.measured is None else self.e[self.measured]
        e0 = float(np.linalg.norm(e[0])) if len(e) else None
        ef = float(np.linalg.norm(e[-1])) if len(e) else None
        out = {
            "features": self.features,
            "law": self.law,
            "scenario": self.scenario.name,
            "plant": self.plant,
            "converged": self.converged,
            "complete": self.reason != "interrupted",
            "reason": self.reason,
            "message": self.message,
            "initial_error_norm": e0,
            "final_error_norm": ef,
            "sim_time_s": self.sim_time_s,
            "wall_time_s": self.wall_time_s,
            "period_s": self.scenario.period,
            "gain": self.scenario.gain,
            "seed": self.scenario.seed,
            "s_star": [float(v) for v in self.s_star],
        }
        out.update(self.extra)
        return out


def classify(e: np.ndarray, ratio: float) -> str:
    """`converged`, `diverged` or `time_limit` from an error history that ran to the end.

    e(0) is the first non-zero sample (a rendered run holds the desired image, e = 0, until its first frame
    with the four spots).
    """
    norms = np.linalg.norm(e, axis=1)
    e0, ef = norms[np.argmax(norms > 0)], norms[-1]
    if ef <= ratio * e0 or ef < 1e-9:
        return "converged"
    if ef > e0:
        return "diverged"
    return "time_limit"


def _diagram_names(sd) -> tuple[str, str, str]:
    """(features, law, plant) of a built servo diagram, read from the objects it holds."""
    plant = "arm" if getattr(sd, "arm", None) is not None else "camera"
    return sd.sensor.features.name, sd.law.law, plant


def configure_integrator(sim: Simulator, scenario: Scenario, accuracy=None, fixed_step=None) -> SimulatorConfig:
    """Drake's ApplySimulatorConfig for a servo run; returns the config applied.

    Continuous loop (period 0): error-controlled RK3 at ``accuracy`` (default 1e-10), steps <= 50 ms.
    Sampled loop: RK3 with steps <= the control period at ``accuracy`` (default Drake's 1e-4).
    ``fixed_step``: fixed-step RK2 at that step (the dynamic arm: a time-stepping plant bounds every
    step anyway, and RK2 at its period gives the same e(T) to 1e-11 with fewer evaluations).
    """
    if fixed_step is not None:
        cfg = SimulatorConfig(integration_scheme="runge_kutta2", max_step_size=fixed_step, use_error_control=False)
    elif scenario.period == 0:
        cfg = SimulatorConfig(max_step_size=0.05, accuracy=accuracy or CONTINUOUS_ACCURACY)
    else:
        cfg = SimulatorConfig(max_step_size=scenario.period, accuracy=accuracy or SimulatorConfig().accuracy)
    ApplySimulatorConfig(cfg, sim)
    return cfg


class DivergenceMonitor:
    """Simulator monitor: ends the run when ||e|| is not finite or exceeds DIVERGENCE_RATIO ||e(0)|| (the ratio
    test is off for a moving surface)."""

    def __init__(self, sd) -> None:
        self.diagram = sd.diagram
        self.log = sd.loggers["e"]
        self.first = 1 if "e" in sd.held_logs else 0  # a held log starts with the hold's initial 0
        self.e0: float | None = None
        # A moving surface's error settles at its lag, which can be any multiple of e(0) (a run started at the goal):
        # only a non-finite error ends it here; a real loss of the target ends it in a block (spot, laser, camera).
        moving = sd.diagram.HasSubsystemNamed("plane") and sd.diagram.GetSubsystemByName("plane").surface.moving
        self.ratio = math.inf if moving else DIVERGENCE_RATIO
        # Per-step costs (the campaign's Drake route): the logger's context is looked up once, a step
        # that logged nothing new keeps the last verdict, one status object serves every step, and the
        # new sample is read from the logger's input: the monitor runs right after the step whose
        # publish logged it, with nothing changed since (data() would copy the whole log every step).
        self._root, self._log_ctx, self._seen = None, None, 0
        self._input = self.log.get_input_port()
        self._succeeded = EventStatus.Succeeded()

    def __call__(self, root_context) -> EventStatus:
        if self._root is not root_context:
            self._root, self._log_ctx = root_context, self.log.GetMyContextFromRoot(root_context)
        n = self.log.GetLog(self._log_ctx).num_samples()
        if n <= self.first or n == self._seen:
            return self._succeeded
        self._seen = n
        e = self._input.Eval(self._log_ctx)
        en = math.sqrt(float(e @ e))
        if self.e0 is None:  # the first non-zero sample is e(0): a rendered run holds e = 0 until it sees
            if en == 0.0:  # the four spots (sensing/loop.py)
                return self._succeeded
            self.e0 = en
        if not math.isfinite(en) or en > self.ratio * self.e0:
            return EventStatus.ReachedTermination(self.diagram, "diverged")
        return self._succeeded


#: Messages of Drake integrator failures (RuntimeError) that end a run with ``integrator_failed``.
INTEGRATOR_ERRORS = ("step size", "Error control", "integrator", "Integrator")


def advance(sim: Simulator, duration: float) -> tuple[str | None, str]:
    """Initialize and advance to ``duration``; (reason, message) if the run ended early, else (None, "").

    A ServoTermination gives its reason; a Drake integrator failure ``integrator_failed``; Ctrl-C
    (KeyboardInterrupt) ``interrupted``; the divergence monitor ``diverged``.
    """
    try:
        sim.Initialize()
        status = sim.AdvanceTo(duration)
    except ServoTermination as exc:
        return exc.reason, exc.detail
    except RuntimeError as exc:
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if not any(k in text for k in INTEGRATOR_ERRORS):
            raise
        return "integrator_failed", f"at t = {sim.get_context().get_time():.6g} s: {text}"
    except KeyboardInterrupt:
        return "interrupted", f"interrupted (Ctrl-C) at t = {sim.get_context().get_time():.6g} s"
    if status.reason() == status.ReturnReason.kReachedTerminationCondition:
        return "diverged", f"||e|| exceeded {DIVERGENCE_RATIO} x ||e(0)||"
    return None, ""


def classify_outcome(reason: str | None, message: str, e: np.ndarray, scenario: Scenario) -> tuple[str, str]:
    """The end reason and message of a run: the early end if any, else converged / diverged / time_limit."""
    if reason is not None:
        return reason, message
    if len(e) == 0:
        return "time_limit", "no sample was logged"
    reason = classify(e, scenario.convergence_ratio)
    return reason, {
        "converged": f"||e(T)|| <= {scenario.convergence_ratio} ||e(0)||",
        "diverged": "||e(T)|| > ||e(0)||",
        "time_limit": "still converging at the end of the run",
    }[reason]


def _finite_histories(sd, ctx) -> tuple[np.ndarray, dict]:
    """The aligned histories without the samples where e or v is not finite (never NaN in an output)."""
    t, hist = aligned_histories(sd.loggers, sd.held_logs, ctx)
    good = np.all(np.isfinite(hist["e"]), axis=1) & np.all(np.isfinite(hist["v"]), axis=1)
    return t[good], {k: v[good] for k, v in hist.items()}


def final_pose_errors(X_WC: np.ndarray, plane_W: np.ndarray, depth: float) -> dict:
    """Depth and parallelism errors of the last logged camera pose w.r.t. the goal (parallel to the plane at Z*).

    ``final_depth_error_mm``: (Z - Z*) in mm, Z where the optical axis meets the plane (-D/C); ``final_parallelism
    _error_deg``: angle between the optical axis and the plane normal. None when nothing was logged.
    """
    if len(X_WC) == 0:
        return {"final_depth_error_mm": None, "final_parallelism_error_deg": None}
    R_WC, p_WC = vector_to_pose(X_WC[-1])
    n_C, D = plane_in_camera(R_WC, p_WC, np.asarray(plane_W[:3]), float(plane_W[3]))
    return {
        "final_depth_error_mm": float(1e3 * (-D / n_C[2] - depth)) + 0.0,
        "final_parallelism_error_deg": float(np.degrees(np.arctan2(np.hypot(n_C[0], n_C[1]), n_C[2]))) + 0.0,
    }


def surface_pose_errors(X_WC: np.ndarray, surface, t: float, depth: float) -> dict:
    """The final pose errors against ``surface`` at time t: :func:`final_pose_errors` and, where the optical axis
    meets the surface, ``normal_error_deg`` (angle between the axis and the normal there) and ``axis_distance_m``
    (the distance along the axis). A curved surface's plane errors are those of its tangent plane at that point.
    """
    none = {"normal_error_deg": None, "axis_distance_m": None}
    X_WS = surface.pose(t)
    hit = surface.on_axis(X_WS, Pose(*vector_to_pose(X_WC[-1]))) if len(X_WC) else None
    if surface.is_planar:
        plane_W = np.concatenate([*map(np.atleast_1d, surface.plane(X_WS))])
        out = final_pose_errors(X_WC, plane_W, depth)
    elif hit is None:
        out = final_pose_errors(np.zeros((0, 12)), np.zeros(4), depth)
    else:
        R_WC, p_WC = vector_to_pose(X_WC[-1])
        n_W = R_WC @ hit[1]
        p_W = p_WC + R_WC[:, 2] * hit[0]
        out = final_pose_errors(X_WC, np.append(n_W, -n_W @ p_W), depth)
    if hit is None:
        return {**out, **none}
    Z, n_C = hit
    angle = float(np.degrees(np.arctan2(np.hypot(n_C[0], n_C[1]), n_C[2])))
    return {**out, "normal_error_deg": angle + 0.0, "axis_distance_m": Z}


def run_servo(
    sd: ServoDiagram,
    scenario: Scenario | None = None,
    features: str | None = None,
    law: str | None = None,
    plant: str | None = None,
    t_start: float | None = None,
    accuracy: float | None = None,
    on_start=None,
    on_finish=None,
    fixed_step: float | None = None,
) -> SimulationResult:
    """Simulate a built servo diagram to the scenario's duration and classify the run.

    ``scenario`` (default: the diagram's run's), the feature set, law and plant are read from ``sd``
    (``features``, ``law``, ``plant``, if given, must match them). A ServoTermination raised by a block
    (laser off the plane, spot off the image, singular features, joint limit), an integrator failure or
    Ctrl-C ends the run with that reason; the histories keep the samples logged before it.
    ``on_start(root_context)`` runs before the simulation, ``on_finish(root_context) -> dict`` after it (its
    dict goes into ``extra``). ``accuracy`` (default: the run's), ``fixed_step``: :func:`configure_integrator`.
    """
    t_start = time.perf_counter() if t_start is None else t_start
    names = _diagram_names(sd)
    for given, held, what in zip((features, law, plant), names, ("features", "law", "plant")):
        if given is not None and given != held:
            raise ConfigError(f"{what}: {given!r} given, but the diagram was built with {held!r}")
    if scenario is None:
        if sd.run is None:
            raise ConfigError("scenario: the diagram holds no run; give its scenario")
        scenario = sd.run.scenario
    if accuracy is None and sd.run is not None:
        accuracy = sd.run.accuracy
    sim = Simulator(sd.diagram)
    ctx = sim.get_mutable_context()
    sd.diagram.SetRandomContext(ctx, RandomGenerator(scenario.seed))
    configure_integrator(sim, scenario, accuracy, fixed_step)
    sim.set_monitor(DivergenceMonitor(sd))
    if on_start is not None:
        on_start(ctx)
    reason, message = advance(sim, scenario.duration)
    wall = time.perf_counter() - t_start
    t, hist = _finite_histories(sd, ctx)
    measured = np.logical_or.accumulate(np.all(hist["valid"] > 0.5, axis=1)) if "valid" in hist else None
    if measured is not None and reason is None and not measured.any():
        reason, message = "never_measured", "no frame had all four spots: the errors were never measured"
    reason, message = classify_outcome(
        reason, message, hist["e"][measured] if measured is not None else hist["e"], scenario
    )
    extra = on_finish(ctx) if on_finish is not None else {}
    extra.update(fault_summary(sd.diagram, ctx, scenario))
    surface = sd.diagram.GetSubsystemByName("plane").surface  # the surface at the last logged instant (it may move)
    extra = {**surface_pose_errors(hist["X_WC"], surface, t[-1] if len(t) else 0.0, scenario.depth), **extra}
    q = hist["q"][:, :6] if "q" in hist else None
    return SimulationResult(
        *names[:2], scenario, names[2], t, hist["e"], hist["v"], hist["X_WC"], hist["pixels"], reason, message,
        wall, sd.sensor.s_star, sd.sensor.x_star_pixels, extra, q, run=sd.run, measured=measured,
    )  # fmt: skip


def ended_while_building(exc: ServoTermination, run: RunConfig, t0: float) -> SimulationResult:
    """The result of a run that ended while its diagram was built (the first image already fails)."""
    empty = np.zeros((0, 0))
    return SimulationResult(
        run.features, run.law, run.scenario, run.plant, np.zeros(0), empty, np.zeros((0, 6)), np.zeros((0, 12)),
        np.zeros((0, 2 * run.scenario.cross.n_lasers)), exc.reason, f"while the loop was built, before the first control update: {exc.detail}",
        time.perf_counter() - t0, np.zeros(0), np.zeros(0), fault_summary(None, None, run.scenario), run=run,
    )  # fmt: skip


def simulate(
    run: RunConfig | Scenario,
    features: str | FeatureSet | None = None,
    law: str = "constant",
    *,
    meshcat_html: Path | str | None = None,
    model=None,
    arm_config: ArmConfig | None = None,
    **fields,
) -> SimulationResult:
    """Build and simulate one run (wall time covers building and simulating).

    ``run``: a :class:`RunConfig`, or a Scenario with ``features``, ``law`` and the RunConfig fields as keywords
    (``plant``, ``arm_mode``, ``sensing``, ``desired``, ``discrete_camera``, ``log_period``, ``accuracy``,
    ``save_frames``, ...; ``arm_config``: the run's ``arm``). ``meshcat_html`` (arm only): save a Meshcat
    recording there. ``model``: an estimated sensor model object (sensor.Sensor) instead of the
    run's ``sensor``. The run is validated by MakeServoDiagram (ConfigError) before any work; a run that ends while its diagram is
    built (the first image already has a laser off the plane) returns that reason with no samples.
    """
    t0 = time.perf_counter()
    feature_set = features if isinstance(features, FeatureSet) else None
    if not isinstance(run, RunConfig):
        if features is None:
            raise ConfigError(f"features: None is not one of {', '.join(feature_names())} (or give a RunConfig)")
        if arm_config is not None:
            if not isinstance(arm_config, ArmConfig):
                raise ConfigError(f"arm_config: expected a config.ArmConfig, got {arm_config!r}")
            fields["arm"] = arm_config
        run = run_of(run, features, law, **fields)
    elif features is not None or fields or arm_config is not None:
        raise ConfigError("simulate: with a RunConfig, give the run's fields in it, not as arguments")
    if meshcat_html is not None:
        if run.plant != "arm":
            raise ConfigError("meshcat_html: the Meshcat view needs --plant arm")
        meshcat_html = check_output_file(meshcat_html, "meshcat_html")
    try:
        if run.plant == "camera":
            sd = MakeServoDiagram(run, model=model, feature_set=feature_set)
            on_finish = (lambda ctx: _rendered_extra(sd, ctx)) if run.sensing == "rendered" else None
            result = _with_frames(run_servo(sd, t_start=t0, on_finish=on_finish), sd)
            result.extra.update(observed_surface_extra(sd, result.t, result.pixels))
        else:
            result = _simulate_arm(run, meshcat_html, t0, model, feature_set)
    except ServoTermination as exc:
        # Raised by the builders only (run_servo catches the simulation's own): the first image fails.
        result = ended_while_building(exc, run, t0)
    nominal = run.desired == "model" or not is_paper_cross(run.scenario.cross)  # make_sensor_model's default
    sensor_name = model.name if model is not None else (run.sensor or ("nominal" if nominal else ""))
    result.extra.update({"sensor_model": sensor_name or "ideal", "desired": run.desired})
    return result


#: Simulated time (s) at the end of a run whose mean image gives ``observed_surface``: 6 s, 150 frames at 40 ms.
#: Pixel noise averages out in the mean image points; the observed radius's spread falls as 1/sqrt(frames)
#: (docs/layouts.md).
OBSERVED_WINDOW_S = 6.0
#: The window has settled when the mean images of its two halves differ, in every pixel coordinate, by at most
#: SETTLED_SIGMAS standard errors of that difference, from the frames' own noise (the successive differences'
#: variance, blind to a slow trend) floored at SETTLED_FLOOR_PX (a noise-free run); otherwise ``observed_surface``
#: is flagged (``settled`` False, no values). The loop answering the noise wanders slowly too: at 0.1 px over 600
#: settled runs the ratio reached 10.2 (median 2.4; docs/layouts.md), hence 15.
SETTLED_SIGMAS, SETTLED_FLOOR_PX = 15.0, 0.01


def window_drift(pixels: np.ndarray) -> tuple[float, float]:
    """(largest |difference| of the two halves' mean pixels (px), that difference over its standard error) of
    the frames ``pixels`` (n, 2N), n >= 4; the frames' noise variance from successive differences, mean(dp^2) / 2."""
    p = np.asarray(pixels, float)
    h1, h2 = np.array_split(p, 2)
    d = np.abs(h1.mean(axis=0) - h2.mean(axis=0))
    var = 0.5 * np.mean(np.diff(p, axis=0) ** 2, axis=0)
    se = np.sqrt(var / len(h1) + var / len(h2) + SETTLED_FLOOR_PX**2)
    return float(d.max()), float(np.max(d / se))


def observed_surface_extra(sd, t: np.ndarray, pixels: np.ndarray, window_s: float = OBSERVED_WINDOW_S) -> dict:
    """``{"observed_surface": ...}`` for a feature set that reports what it observes (``observed_surface``, the
    depths set: axis depth, normal, radius) at the mean image of the samples of the last ``window_s`` seconds, with
    ``window_s``, ``frames`` and ``settled``; {} for a set that observes nothing. Not settled, or no observation at
    the mean image (:func:`window_drift` above SETTLED_SIGMAS):
    ``settled`` False, a ``message``, no values. inf -> None."""
    fs = sd.sensor.features
    if type(fs).observed_surface is FeatureSet.observed_surface or len(pixels) < 2:
        return {}  # the set observes nothing beyond s (FeatureSet.observed_surface)
    window = np.asarray(pixels)[np.asarray(t) >= t[-1] - window_s + 1e-9]
    shift, ratio = window_drift(window) if len(window) >= 4 else (math.inf, math.inf)
    head = {"window_s": float(window_s), "frames": len(window), "settled": True,
            "drift_px": shift if math.isfinite(shift) else None, "drift_sigmas": ratio if math.isfinite(ratio) else None}  # fmt: skip
    if not ratio <= SETTLED_SIGMAS:
        msg = (f"not settled over the last {window_s:g} s: the mean images of its halves differ by {shift:.3g} px, "
               f"{ratio:.3g} standard errors (at most {SETTLED_SIGMAS:g})")  # fmt: skip
        return {"observed_surface": dict(head, settled=False, message=msg)}
    try:
        obs = fs.observed_surface(normalize(sd.sensor.intrinsics, window.mean(axis=0).reshape(-1, 2)), sd.sensor.ctx)
    except (ServoTermination, ConfigError) as exc:
        msg = f"no surface observed at the window's mean image: {getattr(exc, 'detail', None) or exc}"
        return {"observed_surface": dict(head, settled=False, message=msg)}
    head.update({k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in obs.items()})
    return {"observed_surface": head}


def _rendered_extra(sd, ctx) -> dict:
    """summary.json figures of a rendered run (sensing.frames.rendered_summary)."""
    from .sensing.frames import rendered_summary

    return rendered_summary(sd.histories(ctx)[1], sd.sensor.scenario.sensing.spot_timeout, parts=sd.parts)


def _with_frames(result: SimulationResult, sd) -> SimulationResult:
    """Attach the frames kept by a rendered run's frame_recorder (and the frame it ended on)."""
    rec = sd.parts.get("frame_recorder")
    if rec is not None:
        frames = list(rec.frames)
        if rec.last is not None and all(abs(f[0] - rec.last[0]) > 1e-9 for f in frames):
            frames.append(rec.last)
        result.frames, result.epipolar = frames, sd.parts["spot_sensor"].model
    return result


def _arm_limits_summary(sd, ctx) -> dict:
    """The arm's start and, with the limit-aware IK, how often and from when a limit bound."""
    arm = sd.arm
    extra = {
        "arm_mode": sd.mode,
        "joint_limits": bool(arm.config.limits),
        "q0": [float(v) for v in sd.q0],
        "min_singular_value_q0": arm.min_singular_value(sd.q0),
    }
    if "limit_active" in sd.tracking_loggers:
        log = sd.tracking_loggers["limit_active"].FindLog(ctx)
        active = log.data()[0] > 0.5
        extra.update(
            on_limit=arm.config.on_limit,
            limit_active_fraction=float(active.mean()) if active.size else 0.0,
            first_limit_time_s=float(log.sample_times()[active][0]) if active.any() else None,
        )
    return extra


def _arm_tracking_summary(sd, ctx, time_step: float) -> dict:
    """Dynamic mode: joint and camera-pose tracking errors of the MultibodyPlant against the references."""
    arm = sd.arm
    q_ref = sd.tracking_loggers["q_ref"].FindLog(ctx).data().T
    x = sd.tracking_loggers["x"].FindLog(ctx).data().T
    n = min(len(q_ref), len(x))
    q_ref, q = q_ref[:n], x[:n, :6]
    err_p, err_R = 0.0, 0.0
    for i in range(0, n, 10):
        dp, dR = arm.pose_error(q[i], arm.X_WC(q_ref[i]))
        err_p, err_R = max(err_p, dp), max(err_R, dR)
    return {
        "time_step_s": time_step,
        "max_joint_tracking_error_rad": float(np.max(np.abs(q - q_ref))) if n else None,
        "final_joint_tracking_error_rad": float(np.max(np.abs(q[-1] - q_ref[-1]))) if n else None,
        "max_camera_position_error_m": err_p,
        "max_camera_rotation_error_rad": float(err_R),
    }


def _simulate_arm(run: RunConfig, meshcat_html, t0: float, model=None, feature_set=None) -> SimulationResult:
    """Build the arm loop (with a quiet Meshcat when recording) and run it (simulate's arm half)."""
    meshcat = None
    if meshcat_html is not None:
        from .meshcat_viz import StartMeshcat

        meshcat = StartMeshcat(quiet=True)  # only recording: no "Meshcat listening" line
    sd = MakeServoDiagram(run, meshcat=meshcat, model=model, feature_set=feature_set)

    def on_start(ctx):
        if sd.visualizer is not None:
            sd.visualizer.start_recording()

    def on_finish(ctx):
        extra = _arm_limits_summary(sd, ctx)
        if "q_ref" in sd.tracking_loggers:
            extra.update(_arm_tracking_summary(sd, ctx, DYNAMIC_TIME_STEP))
        if sd.visualizer is not None:
            extra["meshcat_html"] = str(sd.visualizer.save_recording(Path(meshcat_html)))
        if run.sensing == "rendered":
            extra.update(_rendered_extra(sd, ctx))
        return extra

    fixed_step = DYNAMIC_TIME_STEP if run.arm_mode == "dynamic" else None
    result = run_servo(sd, t_start=t0, on_start=on_start, on_finish=on_finish, fixed_step=fixed_step)
    return _with_frames(result, sd)


def trajectory_csv(result: SimulationResult) -> str:
    """trajectory.csv as text: t, e1..ek, the twist, the fixed point in C (and q1..q6 on the arm); no NaN (e1..ek
    empty where e was not measured, SimulationResult.measured)."""
    buf = io.StringIO()
    w = csv.writer(buf)
    k = result.e.shape[1] if result.e.ndim == 2 else 0
    fp, q = result.fixed_point_C(), result.q
    w.writerow(
        ["t"]
        + [f"e{i + 1}" for i in range(k)]
        + ["vx", "vy", "vz", "wx", "wy", "wz", "X", "Y", "Z"]
        + ([f"q{j + 1}" for j in range(6)] if q is not None else [])
    )
    for i in range(len(result.t)):
        w.writerow(
            [f"{result.t[i]:.6g}"]
            + ([f"{v + 0.0:.10g}" for v in result.e[i]] if result.measured is None or result.measured[i] else [""] * k)
            + [f"{v + 0.0:.10g}" for v in result.v[i]]
            + [f"{v + 0.0:.10g}" for v in fp[i]]
            + ([f"{v:.10g}" for v in q[i]] if q is not None else [])
        )
    return buf.getvalue()


def write_outputs(result: SimulationResult, out_dir: Path, plots: bool = False) -> Path:
    """trajectory.csv, the figures (``plots``) and summary.json, last, each written atomically.

    No NaN: truncated runs keep their valid samples. An interrupted run writes no figures, and its
    summary says ``"complete": false``. Returns the output directory.
    """
    out = check_output_dir(out_dir)
    atomic_write_text(out / "trajectory.csv", trajectory_csv(result))
    if plots and result.reason != "interrupted" and len(result.t) > 1:
        from .plotting import plot_result

        plot_result(result, out)
    if result.frames and result.epipolar is not None:  # both set by _with_frames
        from .sensing.frames import write_frames

        write_frames(result.frames, result.epipolar, out / "frames")
    if result.run is not None:
        atomic_write_text(out / "run.yaml", save_run(result.run))
    atomic_write_json(out / "summary.json", result.summary())
    return out
