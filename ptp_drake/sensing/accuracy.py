"""Detection accuracy over a sweep of camera poses: rendered, formed and detected spots vs the analytic projection.

Each pose is a camera at a random distance and tilt (Appendix A angles, poses.initial_camera_pose)
from the free camera's plane z_W = 0, turned about its optical axis, with every spot at least
``border_px`` inside the image. ``kind``: ``plain`` frames; ``distractor`` frames (the scenario's
SensingConfig.distractor, or a default reflection of spot 1); ``hidden`` frames (a sphere in front of
the lens on the line of sight of one spot, chosen in turn). Errors are in the project's pixel
convention (camera.project with the TRUE intrinsics). An identification is correct when every laser
that is visible is found within ``match_px`` of its own true pixel and a hidden one is reported invalid;
it is swapped when a laser is given a blob within ``match_px`` of another laser's spot. Frames are rendered
and detected as the rendered loop sees them (SensingConfig.look_region: the windows around the epipolar
segments, look.py, or the whole image).
"""

from __future__ import annotations

import copy
import dataclasses as dc
import time

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from ..camera import project
from ..config import Scenario
from ..errors import ConfigError, ServoTermination
from ..poses import initial_camera_pose
from .detect import detect
from .identify import EpipolarModel
from .look import look_windows
from .render import FrameRenderer

KINDS = ("plain", "distractor", "hidden")
#: Default distractor of the sweep: a reflection 6 cm right and 6 cm down the panel from spot 1, 60 % as bright.
DEFAULT_DISTRACTOR = [1.0, 0.06, 0.06, 0.6]


@dc.dataclass
class SweepResult:
    """Per-frame figures of one sweep."""

    kind: str
    #: Detection error (n, N, 2) px (NaN where the laser was not found or is hidden).
    errors: np.ndarray
    #: Which laser was hidden in each frame (-1: none), and the valid flags (n, N).
    hidden: np.ndarray
    valid: np.ndarray
    correct: np.ndarray
    swapped: np.ndarray
    #: Frames with a blob rejected (far from every epipolar segment).
    rejected_frames: int
    ms_render: float
    ms_detect: float

    def stats(self) -> dict:
        """RMS and max error (px), identification rate, swaps, timings."""
        r = np.linalg.norm(self.errors, axis=2)
        r = r[np.isfinite(r)]
        return {
            "kind": self.kind,
            "frames": int(len(self.errors)),
            "spots": int(r.size),
            "rms_px": float(np.sqrt(np.mean(r**2))) if r.size else None,
            "max_px": float(r.max()) if r.size else None,
            "identification_correct": float(np.mean(self.correct)) if len(self.correct) else None,
            "swapped": int(self.swapped.sum()),
            "rejected_frames": int(self.rejected_frames),
            "ms_render_formation": self.ms_render,
            "ms_detect_identify": self.ms_detect,
        }


def sample_pose(scenario: Scenario, rng: np.random.Generator, distance=(0.45, 1.1), tilt_deg=30.0, spin_deg=180.0):
    """A random camera pose X_WC over the plane z_W = 0 (distance, tilts within +-tilt_deg, spin about z_C)."""
    sc = copy.deepcopy(scenario)
    sc.initial_tilt_deg = list(rng.uniform(-tilt_deg, tilt_deg, 2))
    sc.initial_distance = float(rng.uniform(*distance))
    spin = np.radians(rng.uniform(-spin_deg, spin_deg))
    return initial_camera_pose(sc) @ RigidTransform(RotationMatrix.MakeZRotation(spin), np.zeros(3))


def score(pixels: np.ndarray, valid: np.ndarray, true: np.ndarray, hidden: int, match_px: float):
    """(errors (N, 2), NaN for the hidden laser; identification correct; number of swaps) of one frame."""
    err = pixels - true
    if hidden >= 0:
        err[hidden] = np.nan
    d_all = np.linalg.norm(pixels[:, None, :] - true[None, :, :], axis=2)  # (laser, true spot)
    n = len(true)
    ok = all((not valid[i]) if i == hidden else bool(valid[i] and d_all[i, i] <= match_px) for i in range(n))
    swap = sum(1 for i in range(n) for j in range(n) if i != j and valid[i] and j != hidden and d_all[i, j] <= match_px)
    return err, bool(ok), swap


def accuracy_sweep(
    scenario: Scenario, n: int = 50, kind: str = "plain", seed: int = 0, border_px: float = 12.0, match_px: float = 1.0
) -> SweepResult:
    """Render, form, detect and identify ``n`` frames of the scenario's free-camera scene (see the module)."""
    if kind not in KINDS:
        raise ConfigError(f"kind: {kind!r} is not one of {', '.join(KINDS)}")
    sc = copy.deepcopy(scenario)
    if kind == "distractor" and not sc.sensing.distractor:
        sc.sensing.distractor = list(DEFAULT_DISTRACTOR)
    if kind == "hidden":
        sc.sensing.occluder = [0.0, 0.0, 0.2, 0.012, 0.0, 1e9]  # a 12 mm sphere 20 cm in front of the lens
    model = EpipolarModel.from_scenario(sc)
    intr = sc.intrinsics
    look = look_windows(model, sc.sensing, intr)
    renderer, mask = FrameRenderer(sc, look=None if look.full else look), None if look.full else look.mask()
    rng = np.random.default_rng(seed)
    errors: list[np.ndarray] = []
    hidden: list[int] = []
    valid: list[np.ndarray] = []
    correct: list[bool] = []
    swapped: list[int] = []
    rejected, t_render, t_detect = 0, 0.0, 0.0
    k = 0
    while len(errors) < n:
        X_WC = sample_pose(sc, rng, spin_deg=0.0 if kind == "distractor" else 180.0)
        try:
            true = project(intr, renderer.spots_C(X_WC))
        except ServoTermination:
            continue
        inside = np.all(true >= border_px) and np.all(true <= [intr.width - 1 - border_px, intr.height - 1 - border_px])
        if not inside:
            continue
        h, occ = -1, None
        if kind == "hidden":
            h = k % sc.cross.n_lasers
            p_CS = renderer.spots_C(X_WC)[h]
            occ = p_CS * (sc.sensing.occluder[2] / p_CS[2])  # on the line of sight, 20 cm from the lens
        t0 = time.perf_counter()
        img = renderer.render(X_WC, t=k * max(sc.period, 0.04), occluder_C=occ, windowed=mask is not None)
        t1 = time.perf_counter()
        det = detect(img, model, sc.sensing, look=mask)
        t2 = time.perf_counter()
        t_render += t1 - t0
        t_detect += t2 - t1
        err, ok, swap = score(det.pixels, det.valid, true, h, match_px)
        errors.append(err)
        hidden.append(h)
        valid.append(det.valid.copy())
        correct.append(ok)
        swapped.append(swap)
        rejected += bool(det.identification.rejected)
        k += 1
    m = max(len(errors), 1)
    return SweepResult(
        kind,
        np.array(errors),
        np.array(hidden),
        np.array(valid),
        np.array(correct),
        np.array(swapped),
        rejected,
        1e3 * t_render / m,
        1e3 * t_detect / m,
    )


#: Fraction of the Section 5.1.2 misalignment the image admits: at full size its desired spot 1 is at
#: v = 981 px in the 582 px image; the largest fraction keeping the desired image and the analytic
#: trajectories of corrected, area-angles and plane 10 px inside the image is 0.054 (bisection).
MISALIGNED_SCALE = 0.05


def study_scenarios() -> list[Scenario]:
    """Scenarios of the rendered-loop study: ideal, coarse, large-misalignment and 5.1.2 x MISALIGNED_SCALE."""
    from ..config import load_scenario

    out = [load_scenario(n) for n in ("ideal", "coarse", "large-misalignment")]
    sc = load_scenario("misaligned")
    sc.name = f"misaligned x{MISALIGNED_SCALE}"
    sc.cross.translation = list(np.array(sc.cross.translation) * MISALIGNED_SCALE)
    sc.cross.rpy_deg = list(np.array(sc.cross.rpy_deg) * MISALIGNED_SCALE)
    sc.image_bounds = True
    out.append(sc)
    return out
