"""Run a servo diagram, classify the outcome and write the result files."""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import EventStatus

from .choices import PLANTS, check_choice
from .diagrams import MakeFreeCameraServoDiagram, ServoDiagram, aligned_histories
from .errors import ConfigError, ServoTermination
from .scenarios import Scenario
from .systems import vector_to_pose

#: ||e|| above this multiple of ||e(0)|| counts as divergence.
DIVERGENCE_RATIO = 20.0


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
        """The fields of ``summary.json`` (numbers only, no NaN)."""
        e0 = float(np.linalg.norm(self.e[0])) if len(self.e) else None
        ef = float(np.linalg.norm(self.e[-1])) if len(self.e) else None
        out = {
            "features": self.features,
            "law": self.law,
            "scenario": self.scenario.name,
            "plant": self.plant,
            "converged": self.converged,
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
    """`converged`, `diverged` or `time_limit` from an error history that ran to the end."""
    e0, ef = np.linalg.norm(e[0]), np.linalg.norm(e[-1])
    if ef <= ratio * e0 or ef < 1e-9:
        return "converged"
    if ef > e0:
        return "diverged"
    return "time_limit"


def run_servo(
    sd: ServoDiagram,
    scenario: Scenario,
    features: str,
    law: str,
    plant: str = "camera",
    t_start: float | None = None,
    accuracy: float | None = None,
    on_start=None,
    on_finish=None,
    fixed_step: float | None = None,
) -> SimulationResult:
    """Simulate a built servo diagram to ``scenario.duration`` and classify the run.

    A ServoTermination raised by a block (laser off the plane, spot off the
    image, singular features, joint limit) ends the run with that reason; the
    histories keep the samples logged before it. ``on_start(root_context)`` runs
    before the simulation, ``on_finish(root_context) -> dict`` after it (its dict
    goes into ``extra``). ``accuracy`` is the integrator's target accuracy (continuous states only;
    the DiscreteFreeCameraPlant loop has none and ignores it).
    """
    t_start = time.perf_counter() if t_start is None else t_start
    sim = Simulator(sd.diagram)
    ctx = sim.get_mutable_context()
    sd.diagram.SetRandomContext(ctx, RandomGenerator(scenario.seed))
    if fixed_step is not None:
        # A time-stepping plant bounds every step anyway: fixed-step RK2 at its period is as accurate
        # (the dynamic arm's e(T) agrees to 1e-11) and needs fewer evaluations than error-controlled RK3.
        ResetIntegratorFromFlags(sim, "runge_kutta2", fixed_step)
    elif scenario.period == 0:
        integ = sim.get_mutable_integrator()
        integ.set_target_accuracy(accuracy or 1e-10)
        integ.set_maximum_step_size(0.05)
    else:
        integ = sim.get_mutable_integrator()
        integ.set_maximum_step_size(scenario.period)
        if accuracy:
            integ.set_target_accuracy(accuracy)
    e_log = sd.loggers["e"]
    e_scale = {}

    first = 1 if "e" in sd.held_logs else 0  # a held log starts with the hold's initial 0

    seen = {"n": 0, "root": None}
    succeeded = EventStatus.Succeeded()  # one status object for every step (each construction costs ~5 us)

    def monitor(root_context):
        if seen["root"] is not root_context:  # the simulator's context: look the logger's up once
            seen["root"], seen["log"] = root_context, e_log.GetMyContextFromRoot(root_context)
        log = e_log.GetLog(seen["log"])
        n = log.num_samples()
        if n <= first or n == seen["n"]:  # nothing new logged since the last check: same verdict
            return succeeded
        seen["n"] = n
        data = log.data()
        if "e0" not in e_scale:
            e_scale["e0"] = max(math.sqrt(float(data[:, first] @ data[:, first])), 1e-12)
        en = math.sqrt(float(data[:, -1] @ data[:, -1]))
        if not math.isfinite(en) or en > DIVERGENCE_RATIO * e_scale["e0"]:
            return EventStatus.ReachedTermination(sd.diagram, "diverged")
        return succeeded

    sim.set_monitor(monitor)
    if on_start is not None:
        on_start(ctx)
    reason, message = None, ""
    try:
        sim.Initialize()
        status = sim.AdvanceTo(scenario.duration)
        if status.reason() == status.ReturnReason.kReachedTerminationCondition:
            reason, message = "diverged", f"||e|| exceeded {DIVERGENCE_RATIO} x ||e(0)||"
    except ServoTermination as exc:
        reason, message = exc.reason, exc.detail
    wall = time.perf_counter() - t_start

    t, hist = aligned_histories(sd.loggers, sd.held_logs, ctx)
    e = hist["e"]
    good = np.all(np.isfinite(e), axis=1) & np.all(np.isfinite(hist["v"]), axis=1)
    t, e = t[good], e[good]
    hist = {k: v[good] for k, v in hist.items()}
    if reason is None and len(e) == 0:
        reason, message = "time_limit", "no sample was logged"
    if reason is None:
        reason = classify(e, scenario.convergence_ratio)
        message = {
            "converged": f"||e(T)|| <= {scenario.convergence_ratio} ||e(0)||",
            "diverged": "||e(T)|| > ||e(0)||",
            "time_limit": "still converging at the end of the run",
        }[reason]
    extra = on_finish(ctx) if on_finish is not None else {}
    q = hist["q"][:, :6] if "q" in hist else None
    return SimulationResult(
        features,
        law,
        scenario,
        plant,
        t,
        e,
        hist["v"],
        hist["X_WC"],
        hist["pixels"],
        reason,
        message,
        wall,
        sd.sensor.s_star,
        sd.sensor.x_star_pixels,
        extra,
        q,
    )


def simulate(
    scenario: Scenario,
    features: str,
    law: str = "constant",
    plant: str = "camera",
    log_period: float | None = None,
    arm_mode: str = "kinematic",
    arm_config=None,
    meshcat_html: Path | str | None = None,
    accuracy: float | None = None,
    discrete_camera: bool | None = None,
) -> SimulationResult:
    """Build and simulate the loop of one scenario (wall time covers building and simulating).

    ``plant``: ``camera`` (free-flying camera) or ``arm`` (the 6-DOF arm in
    ``arm_mode`` ``kinematic`` or ``dynamic``, configured by ``arm_config``,
    an ``arm.ArmConfig``). ``meshcat_html`` (arm only): save a Meshcat recording there.
    ``discrete_camera`` (free camera only): True runs the purely discrete DiscreteFreeCameraPlant
    loop (needs period > 0), False the continuous camera (with a zero-order-hold controller when
    sampled), None (default) diagrams.DISCRETE_CAMERA_DEFAULT when sampled (docs/sampled.md).
    """
    t0 = time.perf_counter()
    scenario.validate()
    check_choice(plant, PLANTS, "plant")
    lp = log_period if log_period is not None else (scenario.period if scenario.period > 0 else 0.04)
    if plant == "camera":
        if meshcat_html is not None:
            raise ConfigError("meshcat_html: the Meshcat view needs --plant arm")
        sd = MakeFreeCameraServoDiagram(scenario, features, law, log_period=lp, discrete_camera=discrete_camera)
        return run_servo(sd, scenario, features, law, plant, t_start=t0, accuracy=accuracy)
    if discrete_camera:
        raise ConfigError("discrete_camera: the discrete camera model is for --plant camera only")
    return _simulate_arm(scenario, features, law, lp, arm_mode, arm_config, meshcat_html, accuracy, t0)


def _simulate_arm(scenario, features, law, log_period, arm_mode, arm_config, meshcat_html, accuracy, t0):
    from .arm.diagrams import DYNAMIC_TIME_STEP, MakeArmServoDiagram

    if arm_mode == "dynamic" and accuracy is not None:
        raise ConfigError(
            "accuracy: the dynamic arm integrates with fixed-step RK2 at the plant period "
            f"({DYNAMIC_TIME_STEP} s); an integrator accuracy does not apply"
        )
    meshcat = None
    if meshcat_html is not None:
        from .meshcat_viz import StartMeshcat

        meshcat = StartMeshcat()
    sd = MakeArmServoDiagram(scenario, features, law, arm_config, arm_mode, log_period=log_period, meshcat=meshcat)
    arm = sd.arm

    def on_start(ctx):
        if sd.visualizer is not None:
            sd.visualizer.start_recording()

    def on_finish(ctx):
        extra = {
            "arm_mode": arm_mode,
            "joint_limits": bool(arm.config.limits),
            "q0": [float(v) for v in sd.q0],
            "min_singular_value_q0": arm.min_singular_value(sd.q0),
        }
        if "limit_active" in sd.tracking_loggers:
            log = sd.tracking_loggers["limit_active"].FindLog(ctx)
            active = log.data()[0] > 0.5
            extra.update(
                {
                    "on_limit": arm.config.on_limit,
                    "limit_active_fraction": float(active.mean()) if active.size else 0.0,
                    "first_limit_time_s": float(log.sample_times()[active][0]) if active.any() else None,
                }
            )
        if "q_ref" in sd.tracking_loggers:
            q_ref = sd.tracking_loggers["q_ref"].FindLog(ctx).data().T
            x = sd.tracking_loggers["x"].FindLog(ctx).data().T
            n = min(len(q_ref), len(x))
            q_ref, q = q_ref[:n], x[:n, :6]
            err_p, err_R = 0.0, 0.0
            for i in range(0, n, 10):
                X_ref = arm.X_WC(q_ref[i])
                dp, dR = arm.pose_error(q[i], X_ref)
                err_p, err_R = max(err_p, dp), max(err_R, dR)
            extra.update(
                {
                    "time_step_s": DYNAMIC_TIME_STEP,
                    "max_joint_tracking_error_rad": float(np.max(np.abs(q - q_ref))) if n else None,
                    "final_joint_tracking_error_rad": float(np.max(np.abs(q[-1] - q_ref[-1]))) if n else None,
                    "max_camera_position_error_m": err_p,
                    "max_camera_rotation_error_rad": float(err_R),
                }
            )
        if sd.visualizer is not None:
            extra["meshcat_html"] = str(sd.visualizer.save_recording(Path(meshcat_html)))
        return extra

    return run_servo(
        sd,
        scenario,
        features,
        law,
        "arm",
        t_start=t0,
        accuracy=accuracy,
        on_start=on_start,
        on_finish=on_finish,
        fixed_step=DYNAMIC_TIME_STEP if arm_mode == "dynamic" else None,
    )


def write_outputs(result: SimulationResult, out_dir: Path) -> None:
    """trajectory.csv and summary.json (no NaN: truncated runs keep their valid samples)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    k = result.e.shape[1]
    fp = result.fixed_point_C()
    with open(out_dir / "trajectory.csv", "w", newline="") as f:
        w = csv.writer(f)
        q = result.q
        w.writerow(
            ["t"]
            + [f"e{i + 1}" for i in range(k)]
            + ["vx", "vy", "vz", "wx", "wy", "wz", "X", "Y", "Z"]
            + ([f"q{j + 1}" for j in range(6)] if q is not None else [])
        )
        for i in range(len(result.t)):
            w.writerow(
                [f"{result.t[i]:.6g}"]
                + [f"{v + 0.0:.10g}" for v in result.e[i]]
                + [f"{v + 0.0:.10g}" for v in result.v[i]]
                + [f"{v + 0.0:.10g}" for v in fp[i]]
                + ([f"{v:.10g}" for v in q[i]] if q is not None else [])
            )
    with open(out_dir / "summary.json", "w") as f:
        json.dump(result.summary(), f, indent=2, allow_nan=False)
