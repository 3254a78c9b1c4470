"""Camera files of the ecosystem: ROS ``camera_info`` YAML and OpenCV's ``cv2.FileStorage`` YAML, as Intrinsics.

What ``camera_calibration`` (ROS) and OpenCV's calibration write, read as the ESTIMATED camera (``--camera``):

* ROS: ``image_width``, ``image_height``, ``camera_matrix: {rows: 3, cols: 3, data: [9]}``, ``distortion_model``
  (``plumb_bob`` or ``rational_polynomial``), ``distortion_coefficients: {rows: 1, cols: 5|8, data: [...]}``
  (``camera_name``, ``rectification_matrix`` and ``projection_matrix`` are ignored: a monocular camera).
* OpenCV (``%YAML:1.0`` or ``%YAML 1.2`` of OpenCV 5, ``!!opencv-matrix`` nodes, read with cv2.FileStorage): ``image_width``, ``image_height``,
  ``camera_matrix`` (3x3) and ``distortion_coefficients`` (4, 5 or 8 values; 4 is plumb_bob with k3 = 0).

Both use OpenCV's pixel convention (the centre of the top-left pixel is (0, 0)), the project's. A file that is
not one of them is refused with a ConfigError naming the field.
"""

import math
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .camera import DISTORTION_MODELS, Intrinsics

#: Help of ``--camera`` (every command that takes a scenario).
CAMERA_HELP = (
    "estimated camera (intrinsics and lens distortion): a ROS camera_info or OpenCV cv2.FileStorage YAML "
    "(docs/camera.md); the world keeps the scenario's camera (default: the scenario's estimate)"
)

#: ROS distortion_model names and their number of coefficients.
ROS_MODELS = {name: n for n, name in DISTORTION_MODELS.items() if n}


def load_camera_file(path: str | Path) -> Intrinsics:
    """The camera of a camera_info YAML (ROS) or cv2.FileStorage YAML (OpenCV) file; ConfigError naming the field."""
    path = Path(path)
    if path.suffix not in (".yaml", ".yml"):
        raise ConfigError(f"camera: expected a camera_info .yaml file, got {path}")
    if not path.is_file():
        raise ConfigError(f"camera: file {path} does not exist")
    text = path.read_text(errors="replace")
    what = f"camera ({path})"
    opencv = text.lstrip().startswith("%YAML") or "!!opencv-matrix" in text
    fields = _read_opencv(path, what) if opencv else _read_ros(text, what)
    return _intrinsics(fields, what)


def _read_ros(text: str, what: str) -> dict:
    from pydrake.common.yaml import yaml_load

    try:
        d = yaml_load(data=text)
    except Exception as exc:  # Drake's parser names the line
        raise ConfigError(f"{what}: not a YAML file: {str(exc).splitlines()[0]}") from None
    if not isinstance(d, dict):
        raise ConfigError(f"{what}: expected a camera_info mapping (image_width, camera_matrix, ...)")
    for key in ("image_width", "image_height", "camera_matrix", "distortion_model", "distortion_coefficients"):
        if key not in d:
            raise ConfigError(f"{what}: {key}: missing")
    model = d["distortion_model"]
    if model not in ROS_MODELS:
        raise ConfigError(f"{what}: distortion_model: {model!r} is not supported; use {' or '.join(ROS_MODELS)}")
    K = _ros_matrix(d["camera_matrix"], "camera_matrix", (3, 3), what)
    n = ROS_MODELS[model]
    dist = _ros_matrix(d["distortion_coefficients"], "distortion_coefficients", (1, n), what).ravel()
    return {"image_width": d["image_width"], "image_height": d["image_height"], "K": K, "d": dist}


def _ros_matrix(node, name: str, shape: tuple[int, int], what: str) -> np.ndarray:
    """A ROS {rows, cols, data} matrix of ``shape`` (a vector, 1 x n, may also be written n x 1)."""
    if not isinstance(node, dict) or not all(k in node for k in ("rows", "cols", "data")):
        raise ConfigError(f"{what}: {name}: expected a mapping with rows, cols and data")
    rows, cols, data = node["rows"], node["cols"], node["data"]
    n = shape[0] * shape[1]
    ok_shape = (rows, cols) == shape or (shape[0] == 1 and (rows, cols) == (n, 1))
    if not ok_shape or not isinstance(data, list) or len(data) != n:
        got = len(data) if isinstance(data, list) else repr(data)
        raise ConfigError(
            f"{what}: {name}: expected {shape[0]}x{shape[1]} ({n} numbers), got rows {rows}, cols {cols}, {got} numbers"
        )
    return _finite(data, name, what).reshape(shape)


def _finite(data, name: str, what: str) -> np.ndarray:
    try:
        a = np.asarray(data, float)
    except (TypeError, ValueError):
        raise ConfigError(f"{what}: {name}: expected numbers, got {data!r}") from None
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{what}: {name}: every number must be finite, got {a.ravel().tolist()}")
    return a


def _read_opencv(path: Path, what: str) -> dict:
    import cv2

    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_FORMAT_YAML)
    except cv2.error as exc:
        raise ConfigError(f"{what}: cv2.FileStorage cannot read it: {str(exc).strip().splitlines()[-1]}") from None
    try:
        out: dict = {}
        for key in ("image_width", "image_height"):
            node = fs.getNode(key)
            if node.empty() or not node.isReal() and not node.isInt():
                raise ConfigError(f"{what}: {key}: missing or not a number")
            out[key] = node.real()
        for key, name in (("K", "camera_matrix"), ("d", "distortion_coefficients")):
            m = fs.getNode(name).mat() if not fs.getNode(name).empty() else None
            if m is None:
                raise ConfigError(f"{what}: {name}: missing or not an !!opencv-matrix")
            out[key] = _finite(m, name, what)
    finally:
        fs.release()
    if out["K"].shape != (3, 3):
        raise ConfigError(f"{what}: camera_matrix: expected 3x3, got {out['K'].shape[0]}x{out['K'].shape[1]}")
    d = out["d"].ravel()
    if d.size not in (4, 5, 8) or 1 not in out["d"].shape:
        raise ConfigError(f"{what}: distortion_coefficients: expected 4, 5 or 8 numbers, got {d.size}")
    out["d"] = np.concatenate([d, [0.0]]) if d.size == 4 else d
    return out


def _intrinsics(f: dict, what: str) -> Intrinsics:
    """Intrinsics of the fields read: positive integer size, K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], fx, fy > 0."""
    size = []
    for key in ("image_width", "image_height"):
        v = f[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v != int(v) or v <= 0:
            raise ConfigError(f"{what}: {key}: expected a positive integer number of pixels, got {v!r}")
        size.append(int(v))
    K = f["K"]
    if K[0, 1] != 0.0:
        raise ConfigError(f"{what}: camera_matrix: a skew K[0][1] = {K[0, 1]} is not supported (must be 0)")
    if K[1, 0] != 0.0 or K[2, 0] != 0.0 or K[2, 1] != 0.0 or K[2, 2] != 1.0:
        raise ConfigError(f"{what}: camera_matrix: expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise ConfigError(f"{what}: camera_matrix: focal lengths fx, fy must be > 0, got {K[0, 0]}, {K[1, 1]}")
    return Intrinsics(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), size[0], size[1],
                      [float(c) for c in f["d"]])  # fmt: skip


def apply_camera_file(scenario, path: str | Path):
    """A copy of ``scenario`` whose estimated camera is the file's (Scenario.estimated_camera, no other intrinsic or
    distortion error); ConfigError if the file is malformed or its image size is not the scenario camera's."""
    import copy

    est = load_camera_file(path)
    cam = scenario.intrinsics
    if (est.width, est.height) != (cam.width, cam.height):
        raise ConfigError(
            f"camera ({path}): image_width x image_height is {est.width}x{est.height}, the scenario's camera is "
            f"{cam.width}x{cam.height} (calibrate at the camera's resolution)"
        )
    out = copy.deepcopy(scenario)
    out.estimated_camera, out.distortion_error, out.intrinsics_error = est, [], [1.0, 1.0, 0.0, 0.0]
    return out
