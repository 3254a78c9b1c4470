"""Calibration observations from rendered images (``calibrate --simulate --sensing rendered``).

For each view the free camera is placed so that the panel (z_W = 0) is the view's plane (n, d) in the camera
frame; the scenario's true cross is rendered by Drake's VTK renderer with the scenario's image formation
(ptp_drake.sensing), the spots are detected by the OpenCV blob detector, and each blob is given to a laser by
matching the four blobs with the spots the NOMINAL model predicts on the known plane (the sensor is not yet
calibrated, so its epipolar lines are not known): the assignment of least total distance over all injective maps,
kept only when it is unambiguous (its cost below AMBIGUITY_RATIO times that of the second best and every blob
within MAX_MATCH_PX of its predicted spot). The plane of each view comes from the camera pose (the robot's
kinematics).
"""

import itertools

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from ..camera import project
from ..errors import ConfigError, ServoTermination
from ..scenarios import Scenario
from .model import LaserModel
from .observations import Observations

#: The best blob-to-laser assignment must cost less than this fraction of the second best.
AMBIGUITY_RATIO = 0.5
#: A blob farther than this (px) from the spot the nominal model predicts is not matched.
MAX_MATCH_PX = 150.0


def camera_pose_for_plane(n_C: np.ndarray, d: float) -> RigidTransform:
    """X_WC of a camera that sees the panel z_W = 0 (normal N_W = -z_W) as the plane n_C . p + d = 0."""
    R_WC = RotationMatrix.MakeXRotation(np.pi) @ RotationMatrix.MakeFromOneVector(np.asarray(n_C, float), 2).inverse()
    return RigidTransform(R_WC, np.array([0.0, 0.0, -float(d)]))


def assign_blobs(centroids: np.ndarray, predicted: np.ndarray) -> dict[int, int]:
    """{laser index 0-3: blob index} of least total distance to the predicted pixels (4x2, NaN: not predicted),
    empty when ambiguous (see the module docstring)."""
    c = np.asarray(centroids, float).reshape(-1, 2)
    lasers = [i for i in range(4) if np.all(np.isfinite(predicted[i]))]
    k = min(len(c), len(lasers))
    if k == 0:
        return {}
    dist = np.linalg.norm(predicted[:, None, :] - c[None, :, :], axis=2)
    costs = []
    for ls in itertools.combinations(lasers, k):
        for bs in itertools.permutations(range(len(c)), k):
            costs.append((float(sum(dist[i, b] for i, b in zip(ls, bs))), dict(zip(ls, bs))))
    costs.sort(key=lambda cb: cb[0])
    best_cost, best = costs[0]
    if len(costs) > 1 and best_cost > AMBIGUITY_RATIO * costs[1][0]:
        return {}
    if any(dist[i, b] > MAX_MATCH_PX for i, b in best.items()):
        return {}
    return best


def rendered_observations(
    scenario: Scenario, n: np.ndarray, d: np.ndarray, extra_noise_px: float, rng: np.random.Generator
) -> tuple[Observations, list[str]]:
    """Observations detected in rendered views of the planes (n, d); also one note per view with a problem."""
    try:
        from ..sensing.detect import DetectorParams, detect_blobs, to_channel
        from ..sensing.render import FrameRenderer
    except ImportError as exc:
        raise ConfigError(
            f"sensing: rendered calibration images need ptp_drake.sensing (Drake renderer, OpenCV detector): {exc}"
        ) from None
    renderer = FrameRenderer(scenario)
    s = scenario.sensing
    params = DetectorParams.from_sensing(s)
    nominal = LaserModel.from_scenario(scenario, "nominal")
    intr = scenario.estimated_intrinsics()
    rows, notes = [], []
    for k in range(len(d)):
        X_WC = camera_pose_for_plane(n[k], d[k])
        t = k * (scenario.period if scenario.period > 0 else 0.04)
        image = renderer.render(X_WC, t)
        blobs = detect_blobs(to_channel(image, s.channel), params)
        try:
            predicted = project(intr, nominal.spots(n[k], d[k]))
        except ServoTermination:
            notes.append(f"view {k}: the nominal cross misses the plane; view dropped")
            continue
        match = assign_blobs(blobs.centroids, predicted)
        if not match:
            notes.append(f"view {k}: {len(blobs.centroids)} blob(s), no unambiguous assignment; view dropped")
            continue
        if len(match) < 4:
            notes.append(f"view {k}: {4 - len(match)} spot(s) not found")
        for i, b in sorted(match.items()):
            uv = np.asarray(blobs.centroids[b], float) + extra_noise_px * rng.standard_normal(2)
            rows.append((k, *n[k], d[k], i + 1, *uv))
    if not rows:
        raise ConfigError("observations: no spot was detected and identified in any rendered view")
    a = np.array(rows, float)
    return Observations(a[:, 0].astype(int), a[:, 1:4], a[:, 4], a[:, 5].astype(int), a[:, 6:8]), notes
