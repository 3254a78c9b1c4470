"""The LCM interface of a real cell: channel names and the three messages, encoded and checked.

Drake's hardware convention (``drake.lcmt_iiwa_status``, ``drake.lcmt_iiwa_command``, ``drake.lcmt_image_array``,
docs/hardware.md):

* ``PTP_ARM_STATUS`` (cell -> servo): ``lcmt_iiwa_status``, ``num_joints`` = 6 in the joint order of
  models/ptp_arm.urdf, ``joint_position_measured`` in rad, ``utime`` in microseconds.
* ``PTP_ARM_COMMAND`` (servo -> cell): ``lcmt_iiwa_command``, ``joint_position`` in rad (position control),
  ``num_torques`` = 0, ``utime`` of the status it answers.
* ``PTP_CAMERA_IMAGES`` (cell -> servo): ``lcmt_image_array`` holding one ``lcmt_image`` (grey or RGB, 8 bits,
  uncompressed, zlib, PNG or JPEG), ``header.utime`` = exposure time in microseconds.

A malformed message is refused by :func:`status_positions` / :func:`image_frame` with one line naming the field,
its value and what is expected (:class:`MessageError`), never an exception from deep inside a decoder.
"""

from __future__ import annotations

import zlib

import cv2
import numpy as np
from drake import lcmt_header, lcmt_iiwa_command, lcmt_iiwa_status, lcmt_image, lcmt_image_array

STATUS, COMMAND, IMAGES = "PTP_ARM_STATUS", "PTP_ARM_COMMAND", "PTP_CAMERA_IMAGES"
#: Channel names of the interface (a ``--channel-suffix`` is appended to each, as Drake's LcmBuses do).
CHANNELS = (STATUS, COMMAND, IMAGES)
#: Image compressions the servo accepts (``--compression`` of the cell and the camera bridge).
COMPRESSIONS = {
    "none": lcmt_image.COMPRESSION_METHOD_NOT_COMPRESSED,
    "zlib": lcmt_image.COMPRESSION_METHOD_ZLIB,
    "png": lcmt_image.COMPRESSION_METHOD_PNG,
    "jpeg": lcmt_image.COMPRESSION_METHOD_JPEG,
}
_CHANNELS_OF_FORMAT = {lcmt_image.PIXEL_FORMAT_GRAY: 1, lcmt_image.PIXEL_FORMAT_RGB: 3}


class MessageError(ValueError):
    """A refused message: one line naming the channel, the field and what was expected."""


def channel_names(suffix: str = "") -> dict[str, str]:
    """{"status", "command", "images"} -> the channel names with ``suffix`` appended."""
    return {"status": STATUS + suffix, "command": COMMAND + suffix, "images": IMAGES + suffix}


def status_message(utime: int, q: np.ndarray, q_commanded: np.ndarray | None = None) -> lcmt_iiwa_status:
    """An ``lcmt_iiwa_status`` with the measured (and commanded) joint positions; the other arrays zero."""
    positions = [float(v) for v in q]
    n = len(positions)
    msg = lcmt_iiwa_status()
    msg.utime, msg.num_joints = int(utime), n
    msg.joint_position_measured = positions
    msg.joint_position_commanded = positions if q_commanded is None else [float(v) for v in q_commanded]
    zeros = [0.0] * n
    msg.joint_velocity_estimated = msg.joint_position_ipo = zeros
    msg.joint_torque_measured = msg.joint_torque_commanded = msg.joint_torque_external = zeros
    return msg


def command_message(utime: int, q: np.ndarray) -> lcmt_iiwa_command:
    """An ``lcmt_iiwa_command`` (position control: no torques) answering the status of ``utime``."""
    msg = lcmt_iiwa_command()
    msg.utime, msg.num_joints = int(utime), len(q)
    msg.joint_position = [float(v) for v in q]
    msg.num_torques, msg.joint_torque = 0, []
    return msg


def decode(lcm_type, data: bytes, channel: str):
    """The ``lcm_type`` message of ``data``; MessageError when the bytes are not one (wrong type or truncated)."""
    try:
        return lcm_type.decode(data)
    except Exception as exc:  # lcm raises ValueError/struct.error on a wrong fingerprint or a short buffer
        raise MessageError(f"{channel}: not an {lcm_type.__name__} ({type(exc).__name__}: {exc})") from None


def status_positions(msg: lcmt_iiwa_status, num_joints: int, channel: str = STATUS) -> np.ndarray:
    """The measured joint positions of a status; MessageError unless it holds ``num_joints`` finite values."""
    if msg.num_joints != num_joints or len(msg.joint_position_measured) != num_joints:
        raise MessageError(
            f"{channel}: num_joints = {msg.num_joints}, expected {num_joints} (the joints of the arm model, in its "
            "order); message refused"
        )
    q = np.asarray(msg.joint_position_measured, float)
    if not np.all(np.isfinite(q)):
        raise MessageError(f"{channel}: joint_position_measured is not finite: {q.tolist()}; message refused")
    return q


def command_positions(msg: lcmt_iiwa_command, num_joints: int, channel: str = COMMAND) -> np.ndarray:
    """The commanded joint positions of a command; MessageError unless it holds ``num_joints`` finite values."""
    q = np.asarray(msg.joint_position, float)
    if msg.num_joints != num_joints or len(q) != num_joints or not np.all(np.isfinite(q)):
        raise MessageError(f"{channel}: expected {num_joints} finite joint positions, got {q.tolist()}")
    return q


def image_message(utime: int, image: np.ndarray, compression: str = "none", quality: int = 95) -> lcmt_image_array:
    """An ``lcmt_image_array`` of one 8-bit image ((H, W) grey or (H, W, 3) RGB) exposed at ``utime``."""
    image = np.ascontiguousarray(image, np.uint8)
    h, w = image.shape[:2]
    channels = 1 if image.ndim == 2 else image.shape[2]
    img = lcmt_image()
    img.header = lcmt_header()
    img.header.utime = int(utime)
    img.width, img.height, img.row_stride = w, h, w * channels
    img.bigendian = False
    img.pixel_format = lcmt_image.PIXEL_FORMAT_GRAY if channels == 1 else lcmt_image.PIXEL_FORMAT_RGB
    img.channel_type = lcmt_image.CHANNEL_TYPE_UINT8
    img.compression_method = COMPRESSIONS[compression]
    if compression == "none":
        data = image.tobytes()
    elif compression == "zlib":
        data = zlib.compress(image.tobytes(), 1)
    else:
        bgr = image if channels == 1 else cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
        params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if compression == "jpeg" else []
        data = cv2.imencode(".png" if compression == "png" else ".jpg", bgr, params)[1].tobytes()
    img.data, img.size = data, len(data)
    arr = lcmt_image_array()
    arr.header = lcmt_header()
    arr.header.utime = int(utime)
    arr.num_images, arr.images = 1, [img]
    return arr


def check_image(arr: lcmt_image_array, width: int, height: int, channel: str = IMAGES) -> None:
    """MessageError unless ``arr`` holds one 8-bit grey or RGB image of ``width`` x ``height`` px."""
    if arr.num_images != 1 or len(arr.images) != 1:
        raise MessageError(f"{channel}: num_images = {arr.num_images}, expected 1; message refused")
    img = arr.images[0]
    if (img.width, img.height) != (width, height):
        raise MessageError(
            f"{channel}: image of {img.width}x{img.height} px, expected {width}x{height} (the scenario's camera); "
            "message refused"
        )
    if img.pixel_format not in _CHANNELS_OF_FORMAT or img.channel_type != lcmt_image.CHANNEL_TYPE_UINT8:
        raise MessageError(
            f"{channel}: pixel_format {img.pixel_format} / channel_type {img.channel_type}, expected "
            "PIXEL_FORMAT_GRAY or PIXEL_FORMAT_RGB with CHANNEL_TYPE_UINT8; message refused"
        )
    if img.compression_method not in COMPRESSIONS.values():
        raise MessageError(f"{channel}: compression_method {img.compression_method}, expected none, zlib, PNG or JPEG")


def image_frame(arr: lcmt_image_array, width: int, height: int, channel: str = IMAGES) -> np.ndarray:
    """The (H, W) uint8 grey frame of an image array (RGB converted); MessageError naming the field."""
    check_image(arr, width, height, channel)
    img = arr.images[0]
    channels = _CHANNELS_OF_FORMAT[img.pixel_format]
    pixels = _decompress(img, channels, channel)
    frame = pixels[:, :, 0] if channels == 1 else cv2.cvtColor(np.ascontiguousarray(pixels), cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(frame)


def _decompress(img, channels: int, channel: str) -> np.ndarray:
    """The (H, W, channels) uint8 pixels of an lcmt_image (MessageError if they do not decode to that size)."""
    h, w, method = img.height, img.width, img.compression_method
    try:
        if method in (lcmt_image.COMPRESSION_METHOD_NOT_COMPRESSED, lcmt_image.COMPRESSION_METHOD_ZLIB):
            raw = img.data if method == lcmt_image.COMPRESSION_METHOD_NOT_COMPRESSED else zlib.decompress(img.data)
            stride = img.row_stride or w * channels
            rows = np.frombuffer(raw, np.uint8)[: h * stride].reshape(h, stride)
            return rows[:, : w * channels].reshape(h, w, channels)
        if method in (lcmt_image.COMPRESSION_METHOD_PNG, lcmt_image.COMPRESSION_METHOD_JPEG):
            flag = cv2.IMREAD_GRAYSCALE if channels == 1 else cv2.IMREAD_COLOR
            out = cv2.imdecode(np.frombuffer(img.data, np.uint8), flag)
            if out is None or out.shape[:2] != (h, w):
                raise ValueError("the encoded image does not decode to its width x height")
            return out[:, :, None] if channels == 1 else cv2.cvtColor(out, cv2.COLOR_BGR2RGB)
    except (ValueError, zlib.error) as exc:
        raise MessageError(f"{channel}: image data do not decode ({exc}); message refused") from None
    raise MessageError(f"{channel}: compression_method {method}, expected none, zlib, PNG or JPEG")
