"""Rendered-loop outputs: frames with the detections and epipolar segments drawn, and the run's sensing figures."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .detect import SpotDetection
from .identify import EpipolarModel

#: Drawing colours (RGB) of lasers 1-4, as in the project's epipolar figure; lasers 5.. take laser_colour.
LASER_COLOURS = ((60, 160, 255), (255, 200, 0), (0, 220, 120), (255, 80, 255))
#: Colours of lasers 5-12 (after LASER_COLOURS; further lasers cycle through all twelve).
EXTRA_COLOURS = (
    (255, 110, 60), (150, 110, 255), (0, 200, 220), (200, 230, 60),
    (255, 150, 180), (170, 120, 60), (120, 200, 140), (230, 230, 230),
)  # fmt: skip


def laser_colour(i: int) -> tuple[int, int, int]:
    """RGB (0-255) drawing colour of laser i + 1 (i from 0): LASER_COLOURS for lasers 1-4, then EXTRA_COLOURS."""
    palette = LASER_COLOURS + EXTRA_COLOURS
    return palette[i % len(palette)]


_SHIFT = 4  # sub-pixel drawing: coordinates in 1/16 px


def _pt(p) -> tuple[int, int]:
    return int(round(p[0] * (1 << _SHIFT))), int(round(p[1] * (1 << _SHIFT)))


def draw_detections(image: np.ndarray, detection: SpotDetection, model: EpipolarModel, label: str = "") -> np.ndarray:
    """An RGB copy of ``image`` with each laser's epipolar segment, its identified spot (circle and number),
    the rejected blobs (grey crosses) and a status line."""
    rgb = cv2.cvtColor(image, cv2.COLOR_RGBA2RGB) if image.ndim == 3 and image.shape[2] == 4 else image.copy()
    if rgb.ndim == 2:
        rgb = cv2.cvtColor(rgb, cv2.COLOR_GRAY2RGB)
    rgb = np.ascontiguousarray(rgb)
    h, w = rgb.shape[:2]
    if model.intrinsics.has_distortion():  # the segments are curves in the distorted image
        for i, curve in enumerate(model.image_segments()):
            cv2.polylines(rgb, [np.round(curve).astype(np.int32)], False, laser_colour(i), 1, cv2.LINE_AA)
    for i, (a, b) in enumerate(() if model.intrinsics.has_distortion() else model.segments()):
        ok, p, q = cv2.clipLine((0, 0, w, h), tuple(int(round(c)) for c in a), tuple(int(round(c)) for c in b))
        if ok:
            cv2.line(rgb, p, q, laser_colour(i), 1, cv2.LINE_AA)
    ident = detection.identification
    for j in ident.rejected:
        u, v = detection.blobs.centroids[j]
        cv2.drawMarker(rgb, (int(round(u)), int(round(v))), (160, 160, 160), cv2.MARKER_TILTED_CROSS, 10, 1)
    for i in range(len(detection.valid)):
        if detection.valid[i]:
            c = detection.pixels[i]
            cv2.circle(rgb, _pt(c), 8 << _SHIFT, laser_colour(i), 1, cv2.LINE_AA, _SHIFT)
            at = (min(int(c[0]) + 10, w - 12), int(c[1]) - 10 if c[1] > 24 else int(c[1]) + 22)  # inside the image
            cv2.putText(rgb, str(i + 1), at, cv2.FONT_HERSHEY_SIMPLEX, 0.5, laser_colour(i), 1, cv2.LINE_AA)
    text = (label + "  " if label else "") + ident.message()
    cv2.putText(rgb, text, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return rgb


def write_frames(frames: list, model: EpipolarModel, out_dir: Path) -> list[str]:
    """Write ``frames`` ((t, image, SpotDetection) tuples) as ``frame_XXXX.png`` in ``out_dir``; returns names."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    names = []
    for n, (t, image, det) in enumerate(sorted(frames, key=lambda f: f[0])):
        name = f"frame_{n:04d}_t{t:07.3f}.png"
        rgb = draw_detections(image, det, model, f"t = {t:.3f} s")
        cv2.imwrite(str(out_dir / name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        names.append(name)
    return names


def rendered_summary(hist: dict, spot_timeout: float, parts: dict | None = None) -> dict:
    """Figures of a rendered run from its aligned histories (``pixels``, ``true_pixels``, ``valid``).

    ``lost_frames``: control instants with a spot not identified; ``detection_rms_px``/``max_px``: the
    detected pixels against the true projection over the frames with all N spots. With ``parts`` (the
    systems of AddRenderedSensing), also :func:`sensing_info`.
    """
    valid = hist["valid"] > 0.5
    good = valid.all(axis=1)
    n = valid.shape[1]
    err = np.linalg.norm((hist["pixels"] - hist["true_pixels"]).reshape(-1, n, 2), axis=2)[good]
    return {
        "sensing": "rendered",
        "frames": int(len(valid)),
        "lost_frames": int((~good).sum()),
        "lost_spot_frames": [int(v) for v in (~valid).sum(axis=0)],
        "detection_rms_px": float(np.sqrt(np.mean(err**2))) if err.size else None,
        "detection_max_px": float(err.max()) if err.size else None,
        "spot_timeout_s": float(spot_timeout),
        **(sensing_info(parts) if parts is not None else {}),
    }


def sensing_info(parts: dict) -> dict:
    """The render engine of a rendered chain (AddRenderedSensing's systems), its look region, the windows rendered
    (x0, y0, x1, y1 px) and the fraction of the image's pixels looked at."""
    from .camera_model import RENDERER_NAME

    look = parts.get("look")
    sg = parts.get("scene_graph")
    return {
        "renderer": sg.GetRendererTypeName(RENDERER_NAME).rsplit("::", 1)[-1] if sg is not None else "",
        "look_region": "full" if look is None or look.full else "epipolar",
        "look_windows": [] if look is None else [list(b) for b in look.render_boxes],
        "look_fraction": 1.0 if look is None else round(look.fraction(), 4),
    }
