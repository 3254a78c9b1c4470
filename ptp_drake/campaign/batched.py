"""The batched route: many runs of the sampled free-camera loop advanced together as numpy arrays.

It has the semantics of the purely discrete Drake diagram (MakeFreeCameraServoDiagram with the
DiscreteFreeCameraPlant, run by simulate.run_servo): at every control instant t_k = k T the image of
X_WC(t_k) (with the run's pixel noise), the laser, image-bound and singular-feature checks of
LaserCrossSystem / CameraProjection / FeatureExtractor (in that order), e_k = s - s*, the twist
v_k = -lambda K* e_k held over [t_k, t_k+1) and the exact SE(3) step X_k+1 = X_k exp(T v_k^)
(se3.se3_exp_body_batch), the divergence monitor of run_servo (||e_k|| > 20 ||e_0||) and its
classification (simulate.classify) of the rows e_0..e_K-1. The goal and the measurement are those of
make_sensor_model and the LeafSystems, vectorized: goal.prepare_goals (desired image, x*, first image, s*) and
goal.SensorBatch (spots, pixels, normalized points), geometry.plane_in_camera and FeatureSet.value_batch. On a
still sphere or cylinder the spots are the surface's closed form over the batch (Surface.intersect_reach); a mesh
or a moving surface runs on the Drake route.

Faults (Scenario.faults) as in faults/systems.py: image latency (the CommandDelay line) and lost frames
(FrameDrop: the features see the last received image; the loss is drawn from numpy's generator seeded with
(run seed, 1), the Drake route from its RandomSource: same distribution, another stream).

Supported, on a sampled loop (period > 0): the ``constant`` law of every feature set with a batched value
(FeatureSet.batched: points, points-combination, area-angles, decoupled, corrected) and the ``current`` law
of decoupled and corrected (its L^ and plane are written in e, eqs. 122-125: :func:`current_twist_batch`).
The other current laws reconstruct the plane by eq. 52 every frame: Drake route. The pixel noise
is Gaussian with the scenario's deviation from numpy's generator seeded with the run's seed (the Drake
route uses Drake's RandomSource with the same seed: same distribution, another stream).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from ..config import Scenario
from ..control import ServoLaw
from ..features import FeatureContext, FeatureSet, make_feature_set
from ..geometry import plane_in_camera
from ..goal import SensorBatch, feature_context, prepare_goals
from ..interaction import kernel_projector
from ..poses import D_W, N_W, initial_camera_pose
from ..se3 import se3_exp_body_batch
from ..simulate import DIVERGENCE_RATIO, classify
from ..surfaces import Pose, make_surface
from .spec import Draws

#: Campaign-only end reason: the drawn sensor has no valid desired image (a laser misses the desired
#: plane, or with image bounds a desired spot is outside the image), so the run cannot start.
INVALID_GOAL = "invalid_goal"


def batched_supports(features: str, law: str, scenario: Scenario) -> tuple[bool, str]:
    """(supported, why not) of the batched route for this feature set, law and scenario."""
    fs = make_feature_set(features)
    if not fs.batched:
        return False, f"{features}: no batched feature value (FeatureSet.value_batch)"
    if law != "constant" and not fs.batched_current:
        return False, f"{features} / {law}: the current law of this set is not written in e alone (plane fit per frame)"
    if not scenario.period > 0:
        return False, "period 0: the batched route is the sampled loop"
    surface = make_surface(scenario.surface)
    if surface.kind == "mesh":
        return False, "surface: the batched route has the closed-form surfaces only (plane, sphere, cylinder)"
    if surface.moving or (surface.is_planar and not surface.is_reference_plane()):
        return False, "surface: the batched route has the still plane z_W = 0 only"
    if control_steps(scenario) < 1:
        return False, "duration shorter than one control period"
    return True, ""


def control_steps(scenario: Scenario) -> int:
    """Number of control instants t_k = k T in [0, duration) whose e(t_k) run_servo logs."""
    return int(np.floor(scenario.duration / scenario.period + 1e-9))


@dc.dataclass
class BatchOutcome:
    """Outcome of N runs: reason, t_end (s), ||e(T)|| / ||e(0)|| (NaN without a sample), steps logged."""

    reason: np.ndarray  # (N,) str
    t_end: np.ndarray  # (N,) float
    final_error_ratio: np.ndarray  # (N,) float
    steps: np.ndarray  # (N,) int, rows e_0..e_steps-1
    #: (N,) the camera's distance to the plane z_W = 0 (m) and the angle (deg) between its optical axis and the
    #: plane's normal at the end of the runs that reached the duration (NaN for the others).
    final_distance: np.ndarray | None = None
    final_tilt_deg: np.ndarray | None = None


def current_twist_batch(
    fs: FeatureSet, ctx: FeatureContext, gain: float, x: np.ndarray, s: np.ndarray, e: np.ndarray
) -> np.ndarray:
    """ServoLaw.twist of the ``current`` law for N images at once (``fs.batched_current``): x (N, lasers, 2), s, e.

    (L^, n^) = fs.interaction_current(x, s, e) evaluated on the batch (components first) (for the decoupled sets L_s(e) of eq. 125 and
    the plane of eqs. 122-124), v = -lambda L^+ e with L^+ = (L^T L + N N^T)^-1 L^T (scalar.pinv_with_kernel).
    """
    L_hat, n_hat = fs.interaction_current(np.moveaxis(x, 0, -1), s.T, e.T, ctx)
    L_hat = np.moveaxis(np.asarray(L_hat, float), -1, 0)
    Lt = np.swapaxes(L_hat, -1, -2)
    K = np.linalg.solve(Lt @ L_hat + kernel_projector(np.asarray(n_hat, float).T), Lt)
    return -gain * np.einsum("nij,nj->ni", K, e)


def _initial_poses(scenario: Scenario, draws: Draws) -> tuple[np.ndarray, np.ndarray]:
    """(R_WC (N, 3, 3), p_WC (N, 3)) at t = 0 of every run (poses.initial_camera_pose)."""
    R0, p0 = np.empty((len(draws), 3, 3)), np.empty((len(draws), 3))
    for i in range(len(draws)):
        sc = dc.replace(scenario, initial_tilt_deg=list(draws.tilt_deg[i]), initial_distance=draws.distance[i])
        X = initial_camera_pose(sc)
        R0[i], p0[i] = X.rotation().matrix(), X.translation()
    return R0, p0


def _prepare_runs(scenario: Scenario, fs: FeatureSet, law: str, draws: Draws, reason: np.ndarray) -> dict:
    """make_sensor_model for every run (goal.prepare_goals: desired image, x*, first image, s*) and K*; ``reason``
    set for the runs that cannot start. Returns the per-run arrays of the others (key ``idx``: their rows in ``draws``)."""
    cross = scenario.cross
    estimated = scenario.estimated_base()
    if draws.distortion_error is not None:  # one estimated lens per run: coefficients (N, 1)
        estimated = estimated.with_distortion_error(list(draws.distortion_error.T[:, :, None]))
    sensors = SensorBatch.from_crosses(
        scenario.intrinsics,
        cross.baseline,
        draws.translation,
        draws.rpy_deg,
        draws.direction_deg,
        draws.intrinsics_error,
        estimated,
        layout=cross.layout,
    )
    R0, p0 = _initial_poses(scenario, draws)
    surface = make_surface(scenario.surface)
    first = (
        None
        if surface.is_planar
        else surface.intersect_reach(surface.pose(0.0), Pose(R0, p0), sensors.p_CO, sensors.u_C)
    )
    goals = prepare_goals(sensors, scenario.depth, plane_in_camera(R0, p0, N_W, D_W), scenario.image_bounds, first)
    s_star = goals.values(fs)
    reason[~goals.goal_ok] = INVALID_GOAL
    started = goals.goal_ok & ~goals.ok  # make_sensor_model's first image or s*: the run ends at once
    reason[started] = goals.reasons()[started]
    idx = np.flatnonzero(goals.ok)
    gains = np.zeros((len(idx), 6, fs.k))
    for j, g in enumerate(idx if law == "constant" else ()):
        gains[j] = ServoLaw(fs, goals.context(fs, g), law, 1.0).K_star
    runs = {"idx": idx, "R": R0[idx], "p": p0[idx], "sensors": sensors.subset(idx), "s_star": s_star[idx]}
    runs.update({"G": gains, "x_star": goals.x_star[idx]})
    runs.update({"e0": np.zeros(idx.size), "e_last": np.zeros(idx.size)})
    runs.update(_random_streams(scenario, draws.seed[idx], control_steps(scenario)))
    return runs


def _random_streams(scenario: Scenario, seeds: np.ndarray, steps: int) -> dict:
    """Per-run pixel noise (numpy, seeded with the run's seed) and lost-frame draws (seeded with (seed, 1)),
    the command delay line of the latency (zero twists) and the held image of FrameDrop."""
    out: dict = {"noise": None, "lost": None, "held": None}
    if scenario.pixel_noise_std > 0 and len(seeds):
        n = 2 * scenario.cross.n_lasers  # the cross: (steps, 8), the stream of the four lasers
        out["noise"] = np.stack([np.random.default_rng(int(s)).standard_normal((steps, n)) for s in seeds])
    if scenario.faults.drop_rate > 0 and len(seeds):
        out["lost"] = np.stack([np.random.default_rng([int(s), 1]).random(steps) for s in seeds])
    out["delay"] = np.zeros((scenario.faults.latency_frames, len(seeds), 6))
    return out


def _keep(runs: dict, keep: np.ndarray) -> dict:
    """The runs of ``keep`` (bool over the active runs): every per-run array compacted."""
    out: dict = {}
    for key, v in runs.items():
        if v is None:
            out[key] = v
        elif key == "delay":
            out[key] = v[:, keep]
        elif key == "sensors":
            out[key] = v.subset(keep)
        else:
            out[key] = v[keep]
    return out


def _measure(scenario: Scenario, fs: FeatureSet, runs: dict, ctx: FeatureContext, k: int, surface=None):
    """The image of every active run at t_k and its checks, in the order of the diagram's blocks
    (LaserCrossSystem, CameraProjection, FrameDrop, FeatureExtractor): (x, s, e, end code 0..3); ``surface``
    (None: the reference plane) the still surface the lasers meet."""
    sensors = runs["sensors"]
    if surface is None or surface.is_planar:
        p_CS, reach = sensors.spots(*plane_in_camera(runs["R"], runs["p"], N_W, D_W))
    else:  # a still sphere or cylinder: its closed form over the batch (surfaces/quadric.py)
        p_CS, reach = surface.intersect_reach(surface.X_WS0, Pose(runs["R"], runs["p"]), sensors.p_CO, sensors.u_C)
    pixels = sensors.pixels(p_CS)
    if runs["noise"] is not None:
        pixels = pixels + scenario.pixel_noise_std * runs["noise"][:, k].reshape(pixels.shape)
    end = np.where(reach, 0, 1)
    if scenario.image_bounds:
        end[(end == 0) & ~sensors.in_image(pixels)] = 2
    if runs["lost"] is not None:  # a lost frame shows the features the last received image (never the first)
        if runs["held"] is not None:
            pixels = np.where((runs["lost"][:, k] < scenario.faults.drop_rate)[:, None, None], runs["held"], pixels)
        runs["held"] = pixels
    x = sensors.points(pixels)
    s, singular = fs.value_batch(x, ctx)
    end[(end == 0) & singular] = 3
    return x, s, s - runs["s_star"], end


#: End codes of the batched loop (0: the run goes on).
_CODES = np.array(["", "laser_missed_plane", "spot_left_image", "singular_features", "diverged"])


def _record(out: BatchOutcome, runs: dict, end: np.ndarray, en: np.ndarray, k: int, T: float) -> None:
    """Outcome of the runs that end at step k: a block stopped it (rows e_0..e_k-1) or it diverged (e_0..e_k)."""
    fin = end > 0
    ids, div = runs["idx"][fin], end[fin] == 4
    out.reason[ids] = _CODES[end[fin]]
    last = np.where(div, k, k - 1)
    out.steps[ids] = last + 1
    out.t_end[ids] = np.maximum(last, 0) * T
    e_end = np.where(div, en[fin], runs["e_last"][fin])
    out.final_error_ratio[ids] = np.where(last >= 0, e_end / runs["e0"][fin], np.nan)


def _final_pose(out: BatchOutcome, runs: dict) -> None:
    """The final distance and tilt (BatchOutcome.final_distance, final_tilt_deg) of the runs still active."""
    out.final_distance, out.final_tilt_deg = np.full(len(out.reason), np.nan), np.full(len(out.reason), np.nan)
    if runs["idx"].size:
        n_C, D = plane_in_camera(runs["R"], runs["p"], N_W, D_W)
        out.final_distance[runs["idx"]] = np.abs(D)
        out.final_tilt_deg[runs["idx"]] = np.degrees(np.arccos(np.clip(np.abs(n_C[:, 2]), 0.0, 1.0)))


def simulate_batch(scenario: Scenario, features: str, law: str, draws: Draws) -> BatchOutcome:
    """Run the rows of ``draws`` on the base ``scenario`` with the batched route (see the module docstring)."""
    ok, why = batched_supports(features, law, scenario)
    if not ok:
        raise ValueError(why)
    fs, N, T = make_feature_set(features), len(draws), scenario.period
    out = BatchOutcome(np.array([""] * N, dtype=object), np.zeros(N), np.full(N, np.nan), np.zeros(N, int))
    runs = _prepare_runs(scenario, fs, law, draws, out.reason)
    surface = make_surface(scenario.surface)
    latency, K_steps = scenario.faults.latency_frames, control_steps(scenario)

    def context(runs):
        nominal = runs["sensors"].nominal()  # None: the paper's cross (the ideal model of baseline L)
        return feature_context(fs, scenario.cross.baseline, scenario.depth, runs["x_star"], sensor=nominal)

    ctx = context(runs)
    with np.errstate(invalid="ignore", divide="ignore"):
        for k in range(K_steps):
            if runs["idx"].size == 0:
                break
            x, s, e, end = _measure(scenario, fs, runs, ctx, k, surface)
            en = np.sqrt(np.einsum("ni,ni->n", e, e))
            if k == 0:
                runs["e0"] = np.where(end == 0, en, 0.0)
            # run_servo's monitor: ||e_k|| > 20 ||e_0|| (or not finite) ends the run with e_k as its last row.
            end[(end == 0) & ~(en <= DIVERGENCE_RATIO * np.maximum(runs["e0"], 1e-12))] = 4
            if np.any(end > 0):
                _record(out, runs, end, en, k, T)
                keep = end == 0
                runs, x, s, e, en = _keep(runs, keep), x[keep], s[keep], e[keep], en[keep]
                ctx = context(runs)
            runs["e_last"] = en
            if law == "constant":
                v = -scenario.gain * np.einsum("nij,nj->ni", runs["G"], e)
            else:
                v = current_twist_batch(fs, ctx, scenario.gain, x, s, e)
            if latency:  # CommandDelay: slot k mod N holds the twist of t_k-N
                v, runs["delay"][k % latency] = runs["delay"][k % latency].copy(), v
            runs["R"], runs["p"] = se3_exp_body_batch(runs["R"], runs["p"], v[:, :3], v[:, 3:], T)
    # Runs that reached the end: classified like run_servo (simulate.classify on e_0 and e_K-1).
    for j, r in enumerate(runs["idx"]):
        e0, ef = runs["e0"][j], runs["e_last"][j]
        out.reason[r] = classify(np.array([[e0], [ef]]), scenario.convergence_ratio)
        out.final_error_ratio[r] = ef / e0 if e0 > 0 else 0.0
    out.steps[runs["idx"]] = K_steps
    out.t_end[runs["idx"]] = (K_steps - 1) * T
    _final_pose(out, runs)
    out.reason = out.reason.astype(str)
    return out
