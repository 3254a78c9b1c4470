"""``ptp-drake detect IMAGE [IMAGE ...] --scenario NAME_OR_YAML [--channel gray|red|green] [--sensor MODEL]
[--json]``.

Detection and identification (sensing/) on image files with the scenario's sensor model (or ``--sensor``'s);
prints per image the four lasers' pixels (OpenCV convention: the centre of the top-left pixel is (0, 0)) or null,
the reason and the features of every set that can be computed. Exit 0 when every image has its four
spots, 1 when one lacks a spot, 2 on bad input (missing or unreadable file, size not the scenario's).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..choices import CHANNELS
from ..config.camera_file import CAMERA_HELP
from ..errors import ConfigError, ServoTermination


def add_detect_parser(sub) -> None:
    """Register ``detect``."""
    p = sub.add_parser("detect", help="find and identify the four laser spots in image files (PNG or JPEG)")
    p.add_argument("images", nargs="+", type=Path, metavar="IMAGE", help="grey or RGB image files")
    p.add_argument("--scenario", required=True, help="built-in scenario or a YAML file: intrinsics, cross, sensing")
    p.add_argument(
        "--channel",
        choices=list(CHANNELS),
        help="channel of colour images the spots are found in (default: the scenario's sensing.channel, red)",
    )
    p.add_argument(
        "--sensor",
        metavar="MODEL",
        help="sensor model whose epipolar segments identify the spots and whose intrinsics normalize them: nominal, "
        "true or a sensor YAML file (ptp-drake calibrate); default: the scenario's cross, estimated intrinsics",
    )
    p.add_argument("--camera", metavar="CAMERA.yaml", help=CAMERA_HELP)
    p.add_argument("--json", action="store_true", help="one JSON object per image and line")
    p.set_defaults(func=detect_main)


def read_image(path: Path, width: int, height: int) -> np.ndarray:
    """The image at ``path`` as a grey (H, W) or RGB(A) (H, W, 3|4) array; ConfigError if missing, unreadable
    or not ``width`` x ``height``."""
    import cv2

    from ..inputs import read_image_input

    img = read_image_input(path, "image")  # one line, the decoder's own messages folded into it
    if img.shape[:2] != (height, width):
        raise ConfigError(
            f"image: {path} is {img.shape[1]}x{img.shape[0]} px, the scenario's intrinsics are {width}x{height}"
        )
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    return img


def image_report(path: Path, image: np.ndarray, scenario, channel: str | None, sensor=None) -> dict:
    """The JSON object of one image: spots, status, reason, message, blobs and features (all finite).

    ``sensor`` (a sensor.Sensor; None: the paper's ideal model, Sensor.ideal) identifies the spots on its epipolar
    segments and normalizes them with its intrinsics."""
    from ..camera import normalize
    from ..diagrams import make_sensor_model
    from ..features import FEATURE_SETS
    from ..sensing.detect import detect
    from ..sensing.identify import EpipolarModel
    from ..sensor import Sensor

    sensor = sensor or Sensor.ideal(scenario)
    z = scenario.sensing.depth_range
    det = detect(image, EpipolarModel(sensor, (float(z[0]), float(z[1]))), scenario.sensing, channel)
    ident = det.identification
    status = ident.status
    reason = "ok" if det.all_valid else ("ambiguous" if "ambiguous" in status else "missing")
    features: dict[str, dict] = {}
    out = {
        "image": str(path),
        "spots": [[float(u), float(v)] if ok else None for (u, v), ok in zip(det.pixels, det.valid)],
        "status": status,
        "reason": reason,
        "message": ident.message(),
        "blobs": int(len(det.blobs)),
        "rejected_blobs": [[float(u), float(v)] for u, v in det.blobs.centroids[ident.rejected]],
        "features": features,
    }
    if det.all_valid:
        x = normalize(sensor.intrinsics, det.pixels.reshape(8))
        for name in FEATURE_SETS:
            model = make_sensor_model(scenario, name, sensor)
            model.ctx.first_image, model.ctx.u_prior = x, None  # the plane set's laser direction from this image
            try:
                s = np.asarray(model.features.value(x, model.ctx), float)
            except ServoTermination:
                continue  # singular for this set (e.g. a zero coordinate of `decoupled`)
            if np.all(np.isfinite(s)):
                features[name] = {"s": s.tolist(), "e": (s - model.s_star).tolist()}
    return out


def detect_main(args) -> int:
    """Run ``ptp-drake detect``; exit 0 if every image has its four spots, else 1."""
    from ..config import load_scenario
    from ..config.camera_file import apply_camera_file
    from ..sensor import resolve_sensor

    sc = load_scenario(args.scenario).validate()
    if args.camera is not None:
        sc = apply_camera_file(sc, args.camera).validate()
    sensor = resolve_sensor(args.sensor, sc)
    intr = sc.intrinsics
    images = [(p, read_image(p, int(intr.width), int(intr.height))) for p in args.images]  # all checked first
    complete = True
    for path, img in images:
        rep = image_report(path, img, sc, args.channel, sensor)
        complete &= rep["reason"] == "ok"
        if args.json:
            print(json.dumps(rep, allow_nan=False))
        else:
            spots = ", ".join(
                f"{i + 1}: ({s[0]:.2f}, {s[1]:.2f})" if s is not None else f"{i + 1}: {rep['status'][i]}"
                for i, s in enumerate(rep["spots"])
            )
            print(f"{path}: {spots} -- {rep['message']}")
    if not complete:
        print("ptp-drake detect: a spot was not found in at least one image", file=sys.stderr)
    return 0 if complete else 1
