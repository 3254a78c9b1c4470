"""The batched route: many runs of the sampled free-camera loop advanced together as numpy arrays.

It has the semantics of the purely discrete Drake diagram (MakeFreeCameraServoDiagram with the
DiscreteFreeCameraPlant, run by simulate.run_servo): at every control instant t_k = k T the image of
X_WC(t_k) (with the run's pixel noise), the laser, image-bound and singular-feature checks of
LaserCrossSystem / CameraProjection / FeatureExtractor (in that order), e_k = s - s*, the twist
v_k = -lambda K* e_k held over [t_k, t_k+1) and the exact SE(3) step X_k+1 = X_k exp(T v_k^)
(se3.se3_exp_body_batch), the divergence monitor of run_servo (||e_k|| > 20 ||e_0||) and its
classification (simulate.classify) of the rows e_0..e_K-1. The geometry is that of the LeafSystems,
vectorized: stability.rays_batch, geometry.intersect_plane_batch / plane_in_camera, camera.project /
in_image / normalize and FeatureSet.value_batch.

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

from ..camera import in_image, normalize, project
from ..control import ServoLaw
from ..diagrams import D_W, N_W, initial_camera_pose
from ..features import FeatureContext, FeatureSet, make_feature_set
from ..geometry import intersect_plane_batch, plane_in_camera
from ..interaction import kernel_projector
from ..scenarios import Scenario
from ..se3 import se3_exp_body_batch
from ..simulate import DIVERGENCE_RATIO, classify
from ..stability import rays_batch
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


def _estimated_intrinsics(scenario: Scenario, K: np.ndarray):
    """The estimated intrinsics of N runs (fields (N, 1)) from their (K_u, K_v, U_0, V_0) (eq. 68)."""
    cols = [K[:, i : i + 1] for i in range(4)]
    return scenario.intrinsics.with_errors(*cols)  # type: ignore[arg-type]  # (N, 1) arrays: one camera per run


def _subset_intrinsics(intr, idx):
    return dc.replace(intr, fku=intr.fku[idx], fkv=intr.fkv[idx], u0=intr.u0[idx], v0=intr.v0[idx])


def current_twist_batch(
    fs: FeatureSet, ctx: FeatureContext, gain: float, x: np.ndarray, s: np.ndarray, e: np.ndarray
) -> np.ndarray:
    """ServoLaw.twist of the ``current`` law for N images at once (``fs.batched_current``): x (N, 4, 2), s, e (N, k).

    (L^, n^) = fs.interaction_current(x, s, e) evaluated on the batch (components first) (for the decoupled sets L_s(e) of eq. 125 and
    the plane of eqs. 122-124), v = -lambda L^+ e with L^+ = (L^T L + N N^T)^-1 L^T (scalar.pinv_with_kernel).
    """
    L_hat, n_hat = fs.interaction_current(np.moveaxis(x, 0, -1), s.T, e.T, ctx)
    L_hat = np.moveaxis(np.asarray(L_hat, float), -1, 0)
    Lt = np.swapaxes(L_hat, -1, -2)
    K = np.linalg.solve(Lt @ L_hat + kernel_projector(np.asarray(n_hat, float).T), Lt)
    return -gain * np.einsum("nij,nj->ni", K, e)


def simulate_batch(scenario: Scenario, features: str, law: str, draws: Draws) -> BatchOutcome:
    """Run the rows of ``draws`` on the base ``scenario`` with the batched route (see the module docstring)."""
    ok, why = batched_supports(features, law, scenario)
    if not ok:
        raise ValueError(why)
    fs = make_feature_set(features)
    N = len(draws)
    T, K_steps = scenario.period, control_steps(scenario)
    intr = scenario.intrinsics
    reason = np.array([""] * N, dtype=object)
    t_end = np.zeros(N)
    ratio = np.full(N, np.nan)
    steps = np.zeros(N, int)

    # Sensor of every run (make_sensor_model, vectorized): rays, desired image, first image, s*.
    direction = None if draws.direction_deg is None else np.radians(draws.direction_deg)
    p_CO, u_C = rays_batch(scenario.cross.baseline, draws.rpy_deg, draws.translation, direction)
    n_star = np.tile([0.0, 0.0, 1.0], (N, 1))
    p_star, reach = intersect_plane_batch(n_star, np.full(N, -scenario.depth), p_CO, u_C)
    px_star = project(intr, p_star)
    good = reach & (np.all(in_image(intr, px_star), axis=-1) if scenario.image_bounds else True)
    good &= np.all(draws.intrinsics_error[:, :2] > 0, axis=1) & np.all(np.abs(draws.rpy_deg[:, :2]) < 90, axis=1)
    reason[~good] = INVALID_GOAL
    K = np.where(good[:, None], draws.intrinsics_error, [1.0, 1.0, 0.0, 0.0])
    est = _estimated_intrinsics(scenario, K)
    x_star = normalize(est, px_star)
    R0 = np.empty((N, 3, 3))
    p0 = np.empty((N, 3))
    for i in range(N):
        sc = dc.replace(scenario, initial_tilt_deg=list(draws.tilt_deg[i]), initial_distance=draws.distance[i])
        X = initial_camera_pose(sc)
        R0[i], p0[i] = X.rotation().matrix(), X.translation()
    n0, D0 = plane_in_camera(R0, p0, N_W, D_W)
    _, reach0 = intersect_plane_batch(n0, D0, p_CO, u_C)
    reason[good & ~reach0] = "laser_missed_plane"  # make_sensor_model's first image
    good &= reach0
    s_star = np.zeros((N, fs.k))
    idx = np.flatnonzero(good)
    if idx.size:
        ctx_good = fs.prepare(FeatureContext(L=scenario.cross.baseline, Z_star=scenario.depth, x_star=x_star[idx]))
        s_star[idx], singular = fs.value_batch(x_star[idx], ctx_good)
        reason[idx[singular]] = "singular_features"
        good[idx[singular]] = False
    gains = np.zeros((N, 6, fs.k))
    for g in np.flatnonzero(good) if law == "constant" else ():
        ctx_g = fs.prepare(FeatureContext(scenario.cross.baseline, scenario.depth, x_star[g]))
        gains[g] = ServoLaw(fs, ctx_g, law, 1.0).K_star

    # The loop over the control instants, on the runs still going (arrays compacted when a run ends).
    act = np.flatnonzero(good)
    noise_std = scenario.pixel_noise_std
    noise = None
    if noise_std > 0 and act.size:
        noise = np.stack([np.random.default_rng(int(draws.seed[i])).standard_normal((K_steps, 8)) for i in act])
    # Faults (faults/systems.py): a lost frame shows the features the last received image (never the first);
    # with a latency of N frames the twist applied at t_k is the one computed at t_k-N (zero before).
    latency, drop_rate = scenario.faults.latency_frames, scenario.faults.drop_rate
    lost_draw = None
    if drop_rate > 0 and act.size:
        lost_draw = np.stack([np.random.default_rng([int(draws.seed[i]), 1]).random(K_steps) for i in act])
    delay = np.zeros((latency, act.size, 6))
    held: np.ndarray | None = None

    def take(idx):
        est_a = _subset_intrinsics(est, idx)
        ctx = fs.prepare(FeatureContext(L=scenario.cross.baseline, Z_star=scenario.depth, x_star=x_star[idx]))
        return est_a, ctx

    R, p = R0[act], p0[act]
    pco, uc, ss, G = p_CO[act], u_C[act], s_star[act], gains[act]
    est_a, ctx = take(act)
    e0 = np.zeros(act.size)
    e_last = np.zeros(act.size)
    codes = np.array(["", "laser_missed_plane", "spot_left_image", "singular_features", "diverged"])
    with np.errstate(invalid="ignore", divide="ignore"):
        for k in range(K_steps):
            if act.size == 0:
                break
            n_C, D = plane_in_camera(R, p, N_W, D_W)
            p_CS, reach = intersect_plane_batch(n_C, D, pco, uc)
            pixels = project(intr, p_CS)
            if noise is not None:
                pixels = pixels + noise_std * noise[:, k].reshape(-1, 4, 2)
            # The checks of LaserCrossSystem, CameraProjection and FeatureExtractor, in that order.
            end = np.where(reach, 0, 1)
            if scenario.image_bounds:
                end[(end == 0) & ~np.all(in_image(intr, pixels), axis=-1)] = 2
            if lost_draw is not None:  # FrameDrop, after the projection's checks
                if held is not None:
                    pixels = np.where((lost_draw[:, k] < drop_rate)[:, None, None], held, pixels)
                held = pixels
            x = normalize(est_a, pixels)
            s, sing = fs.value_batch(x, ctx)
            end[(end == 0) & sing] = 3
            e = s - ss
            en = np.sqrt(np.einsum("ni,ni->n", e, e))
            if k == 0:
                e0 = np.where(end == 0, en, 0.0)
            # run_servo's monitor: ||e_k|| > 20 ||e_0|| (or not finite) ends the run with e_k as its last row.
            end[(end == 0) & ~(en <= DIVERGENCE_RATIO * np.maximum(e0, 1e-12))] = 4
            fin = end > 0
            if fin.any():
                ids, div = act[fin], end[fin] == 4
                reason[ids] = codes[end[fin]]
                # A run stopped by a block keeps the rows e_0..e_k-1, a diverged one e_0..e_k.
                last = np.where(div, k, k - 1)
                steps[ids] = last + 1
                t_end[ids] = np.maximum(last, 0) * T
                ratio[ids] = np.where(last >= 0, np.where(div, en[fin], e_last[fin]) / e0[fin], np.nan)
                keep = ~fin
                act, R, p, pco, uc, ss, G = act[keep], R[keep], p[keep], pco[keep], uc[keep], ss[keep], G[keep]
                x, s, e, en, e0 = x[keep], s[keep], e[keep], en[keep], e0[keep]
                if noise is not None:
                    noise = noise[keep]
                if lost_draw is not None and held is not None:
                    lost_draw, held = lost_draw[keep], held[keep]
                delay = delay[:, keep]
                est_a, ctx = take(act)
            e_last = en
            if law == "constant":
                v = -scenario.gain * np.einsum("nij,nj->ni", G, e)
            else:
                v = current_twist_batch(fs, ctx, scenario.gain, x, s, e)
            if latency:  # CommandDelay: slot k mod N holds the twist of t_k-N
                v, delay[k % latency] = delay[k % latency].copy(), v
            R, p = se3_exp_body_batch(R, p, v[:, :3], v[:, 3:], T)
    # Runs that reached the end: classified like run_servo (simulate.classify on e_0 and e_K-1).
    for j, r in enumerate(act):
        reason[r] = classify(np.array([[e0[j]], [e_last[j]]]), scenario.convergence_ratio)
        ratio[r] = e_last[j] / e0[j] if e0[j] > 0 else 0.0
    steps[act] = K_steps
    t_end[act] = (K_steps - 1) * T
    return BatchOutcome(reason.astype(str), t_end, ratio, steps)
