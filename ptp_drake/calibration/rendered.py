"""Calibration observations from rendered images (``calibrate --simulate --sensing rendered``).

For each view the free camera is placed so that the panel (z_W = 0) is the view's plane (n, d) in the camera frame;
the scenario's true cross is rendered by Drake's VTK renderer with the scenario's image formation
(ptp_drake.sensing), the spots are detected by the OpenCV blob detector, and each blob is given to a laser by
matching the blobs with the spots the NOMINAL model (the scenario's laser layout at the camera centre) predicts on
the known plane (the sensor is not yet calibrated, so its epipolar lines are not known): the assignment of least
total distance over all injective maps after removing the mean offset of the blobs from their predictions, kept only
when it is unambiguous (its cost below AMBIGUITY_RATIO times that of the second best and every blob within
MAX_MATCH_PX of its predicted spot). The plane of each view comes from the camera pose (the robot's kinematics) or
from a PnP of a rendered calibration target (calibration/target.py).
"""

import itertools

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from ..camera import project
from ..choices import PLANE_SOURCES, check_choice
from ..config import Scenario
from ..errors import ConfigError, ServoTermination
from ..sensor import Sensor
from .observations import Observations

#: The best blob-to-laser assignment must cost less than this fraction of the second best.
AMBIGUITY_RATIO = 0.5
#: A blob farther than this (px) from the spot the nominal model predicts is not matched.
MAX_MATCH_PX = 250.0


def camera_pose_for_plane(n_C: np.ndarray, d: float) -> RigidTransform:
    """X_WC of a camera that sees the panel z_W = 0 (normal N_W = -z_W) as the plane n_C . p + d = 0, its optical
    axis through the panel origin: p_WC = -Z R_WC e_z with Z = -d / n_z the depth of the plane on the axis."""
    R_WC = RotationMatrix.MakeXRotation(np.pi) @ RotationMatrix.MakeFromOneVector(np.asarray(n_C, float), 2).inverse()
    Z = -float(d) / float(n_C[2])
    return RigidTransform(R_WC, -Z * R_WC.matrix()[:, 2])


def assign_blobs(centroids: np.ndarray, predicted: np.ndarray) -> dict[int, int]:
    """{laser index 0..N-1: blob index}: the injective map whose blobs best match the predicted pixels (N x 2, NaN:
    not predicted) once their mean offset is removed (a misaligned cross shifts every spot alike; with one blob the raw
    distance), empty when ambiguous (see the module docstring)."""
    c = np.asarray(centroids, float).reshape(-1, 2)
    lasers = [i for i in range(len(predicted)) if np.all(np.isfinite(predicted[i]))]
    k = min(len(c), len(lasers))
    if k == 0:
        return {}
    costs = []
    for ls in itertools.combinations(lasers, k):
        for bs in itertools.permutations(range(len(c)), k):
            diff = c[list(bs)] - predicted[list(ls)]
            if k > 1:
                diff = diff - diff.mean(axis=0)
            costs.append((float(np.sum(np.linalg.norm(diff, axis=1))), dict(zip(ls, bs))))
    costs.sort(key=lambda cb: cb[0])
    best_cost, best = costs[0]
    if len(costs) > 1 and best_cost > AMBIGUITY_RATIO * costs[1][0]:
        return {}
    if any(np.linalg.norm(c[b] - predicted[i]) > MAX_MATCH_PX for i, b in best.items()):
        return {}
    return best


def rendered_observations(
    scenario: Scenario,
    n: np.ndarray,
    d: np.ndarray,
    extra_noise_px: float,
    rng: np.random.Generator,
    plane: str = "kinematics",
) -> tuple[Observations, list[str]]:
    """Observations detected in rendered views of the planes (n, d); also one note per view with a problem.

    ``plane``: each view's plane as written in the observations: ``kinematics`` the true (n, d) of the camera pose,
    ``target`` the PnP estimate from a rendered dot-grid target (calibration/target.py; the detection, the
    identification and the camera pose still use the true plane).
    """
    check_choice(plane, PLANE_SOURCES, "plane")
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
    nominal = Sensor.from_scenario(scenario, "nominal")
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
        if len(match) < len(predicted):
            notes.append(f"view {k}: {len(predicted) - len(match)} spot(s) not found")
        n_k, d_k = n[k], d[k]
        if plane == "target":
            from .target import DotGridTarget, plane_from_target, render_target

            target = DotGridTarget()
            try:
                n_k, d_k, _ = plane_from_target(render_target(scenario, target, X_WC, k), target, intr)
            except ConfigError as exc:
                notes.append(f"view {k}: {exc}; view dropped")
                continue
        for i, b in sorted(match.items()):
            uv = np.asarray(blobs.centroids[b], float) + extra_noise_px * rng.standard_normal(2)
            rows.append((k, *n_k, d_k, i + 1, *uv))
    if not rows:
        raise ConfigError("observations: no spot was detected and identified in any rendered view")
    a = np.array(rows, float)
    return Observations(a[:, 0].astype(int), a[:, 1:4], a[:, 4], a[:, 5].astype(int), a[:, 6:8]), notes
