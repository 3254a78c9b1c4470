"""``ptp-drake detect IMAGE [IMAGE ...] --scenario NAME_OR_YAML [--channel CHANNEL] [--sensor MODEL]
[--json]``.

Detection and identification (sensing/) on image files with the scenario's sensor model (or ``--sensor``'s);
prints per image each laser's pixels (the sensor's N lasers, four for the paper's cross; OpenCV convention: the
centre of the top-left pixel is (0, 0)) or null, the reason and the features of every set that can be computed
(and takes the layout). Exit 0 when every image has all its spots, 1 when one lacks a spot, 2 on bad input.

Bad input: every file is checked first, before any image is decoded (it exists; the size its PNG, JPEG or TIFF
header declares is at most MAX_IMAGE_SIDE_PX a side and MAX_IMAGE_PIXELS in all and is the scenario's); one that
fails stops the command (exit 2, nothing printed on stdout). Then each image is decoded and refused if the
decoder fails or a pixel is not finite (NaN or inf, float TIFF images): a refused image prints nothing on
stdout and one line on stderr, the others go on, and the exit code is 2.
"""

from __future__ import annotations

import json
import struct
import sys
from pathlib import Path

import numpy as np

from ..choices import CHANNELS
from ..config.camera_file import CAMERA_HELP
from ..errors import ConfigError, ServoTermination

#: Largest side (px) and pixel count an image header may declare (checked before decoding).
MAX_IMAGE_SIDE_PX = 16384
MAX_IMAGE_PIXELS = 50_000_000


def add_detect_parser(sub) -> None:
    """Register ``detect``."""
    p = sub.add_parser("detect", help="find and identify the laser spots in image files (PNG or JPEG)")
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
    p.add_argument(
        "--background",
        type=Path,
        metavar="OFF",
        help="a frame of the same scene with the lasers off: the spots are found in IMAGE - OFF (laser on/off "
        "differencing; the same checks as IMAGE)",
    )
    p.add_argument("--json", action="store_true", help="one JSON object per image and line")
    p.set_defaults(func=detect_main)


def _tiff_size(head: bytes) -> tuple[int, int] | None:
    """(width, height) from a TIFF's first IFD (within ``head``), or None."""
    e = "<" if head[:2] == b"II" else ">"
    (ifd,) = struct.unpack(e + "I", head[4:8])
    if ifd + 2 > len(head):
        return None
    (n,) = struct.unpack(e + "H", head[ifd : ifd + 2])
    size = {}
    for k in range(n):
        at = ifd + 2 + 12 * k
        if at + 12 > len(head):
            return None
        tag, typ = struct.unpack(e + "HH", head[at : at + 4])
        if tag in (256, 257):
            size[tag] = struct.unpack(e + ("H" if typ == 3 else "I"), head[at + 8 : at + (10 if typ == 3 else 12)])[0]
    return (size[256], size[257]) if len(size) == 2 else None


def header_size(path: Path) -> tuple[int, int] | None:
    """(width, height) declared by a PNG (IHDR), JPEG (first SOF marker) or TIFF (first IFD) header, read without
    decoding the image; None for another format or a header not found in the file's first 64 KiB."""
    with open(path, "rb") as f:
        head = f.read(65536)
    if head[:8] == b"\x89PNG\r\n\x1a\n" and len(head) >= 24:
        return struct.unpack(">II", head[16:24])
    if head[:2] in (b"II", b"MM") and head[2:4] in (b"*\x00", b"\x00*") and len(head) >= 8:
        return _tiff_size(head)
    if head[:2] == b"\xff\xd8":
        at = 2
        while at + 9 <= len(head) and head[at] == 0xFF:
            marker, length = head[at + 1], struct.unpack(">H", head[at + 2 : at + 4])[0]
            if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
                h, w = struct.unpack(">HH", head[at + 5 : at + 9])
                return w, h
            at += 2 + length
    return None


def check_image_file(path: Path, width: int, height: int) -> None:
    """ConfigError unless ``path`` exists and its header (if PNG, JPEG or TIFF) declares ``width`` x ``height``
    within MAX_IMAGE_SIDE_PX and MAX_IMAGE_PIXELS; nothing is decoded."""
    if not path.is_file():
        raise ConfigError(f"image: file {path} does not exist")
    size = header_size(path)
    if size is None:
        return
    w, h = size
    if max(w, h) > MAX_IMAGE_SIDE_PX or w * h > MAX_IMAGE_PIXELS:
        raise ConfigError(
            f"image: {path} declares {w}x{h} px in its header, over the limit of {MAX_IMAGE_SIDE_PX} px a side and "
            f"{MAX_IMAGE_PIXELS} px in all (not decoded)"
        )
    if (w, h) != (width, height):
        raise ConfigError(f"image: {path} is {w}x{h} px, the scenario's intrinsics are {width}x{height}")


def read_image(path: Path, width: int, height: int) -> np.ndarray:
    """The image at ``path`` as a grey (H, W) or RGB(A) (H, W, 3|4) array; ConfigError if missing, over the header
    limits, unreadable, not ``width`` x ``height`` or with a non-finite pixel."""
    import cv2

    from ..inputs import read_image_input
    from ..sensing.detect import check_finite

    check_image_file(path, width, height)
    img = read_image_input(path, "image")  # one line, the decoder's own messages folded into it
    check_finite(img, f"image {path}")
    if img.shape[:2] != (height, width):
        raise ConfigError(
            f"image: {path} is {img.shape[1]}x{img.shape[0]} px, the scenario's intrinsics are {width}x{height}"
        )
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    return img


def _sets_of_layout(cross) -> list[str]:
    """The feature sets that take the sensor's layout (FeatureSet.layouts, check_layout): all of them for the cross."""
    from ..features import FEATURE_SETS, make_feature_set

    names = []
    for name in FEATURE_SETS:
        try:
            make_feature_set(name).check_layout(cross)
        except ConfigError:
            continue
        names.append(name)
    return names


def _feature_sensor(sensor, cross):
    """The features' sensor: ``sensor``; for a layout other than the paper's cross, whose plane eq. 52 does not give,
    the same rays with the plane from their lines (Sensor.plane_from_lines)."""
    import dataclasses as dc

    from ..features.base import is_paper_cross

    return sensor if sensor.plane_from_lines or is_paper_cross(cross) else dc.replace(sensor, plane_from_lines=True)


def image_report(path: Path, image: np.ndarray, scenario, channel: str | None, sensor=None, background=None) -> dict:
    """The JSON object of one image: spots, status, reason, message, blobs and features (all finite).

    ``sensor`` (a sensor.Sensor; None: the paper's ideal model, Sensor.ideal) identifies the spots on its epipolar
    segments and normalizes them with its intrinsics."""
    from ..camera import normalize
    from ..diagrams import make_sensor_model
    from ..sensing.detect import detect
    from ..sensing.identify import EpipolarModel
    from ..sensor import Sensor

    sensor = sensor or Sensor.ideal(scenario)
    z = scenario.sensing.depth_range
    det = detect(image, EpipolarModel(sensor, (float(z[0]), float(z[1]))), scenario.sensing, channel, None, background)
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
        x = normalize(sensor.intrinsics, det.pixels)  # (N, 2)
        for name in _sets_of_layout(scenario.cross):
            model = make_sensor_model(scenario, name, _feature_sensor(sensor, scenario.cross))
            model.ctx.first_image, model.ctx.u_prior = x, None  # the plane set's laser direction from this image
            try:
                s = np.asarray(model.features.value(x, model.ctx), float)
            except ServoTermination:
                continue  # singular for this set (e.g. a zero coordinate of `decoupled`)
            if np.all(np.isfinite(s)):
                features[name] = {"s": s.tolist(), "e": (s - model.s_star).tolist()}
    return out


def detect_main(args) -> int:
    """Run ``ptp-drake detect``; exit 0 if every image has all its spots, 1 if one lacks a spot, 2 if an image
    was refused (module docstring)."""
    from ..config import load_scenario
    from ..config.camera_file import apply_camera_file
    from ..sensor import resolve_sensor

    sc = load_scenario(args.scenario).validate()
    if args.camera is not None:
        sc = apply_camera_file(sc, args.camera).validate()
    sensor = resolve_sensor(args.sensor, sc)
    W, H = int(sc.intrinsics.width), int(sc.intrinsics.height)
    for path in args.images + ([args.background] if args.background is not None else []):
        check_image_file(path, W, H)  # every file's header first, before any image is decoded
    off = read_image(args.background, W, H) if args.background is not None else None
    complete, refused = True, 0
    for path in args.images:
        try:
            rep = image_report(path, read_image(path, W, H), sc, args.channel, sensor, off)
        except ConfigError as exc:
            print(f"ptp-drake detect: error: {exc}; nothing written for it", file=sys.stderr)
            refused += 1
            continue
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
    return 2 if refused else (0 if complete else 1)
