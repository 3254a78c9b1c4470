"""The rendered camera's lens: Drake renders a pinhole image, :class:`LensDistortion` remaps it through the lens.

Drake's RenderEngineVtk renders the pinhole of eq. 64 only. A camera with OpenCV's distortion
(``Intrinsics.distortion``) sees at its pixel u_d what the pinhole sees at its undistorted pixel u_p =
K x, x = undistort(K^-1 u_d) (camera.project's model inverted). :func:`lens_maps` computes u_p for every pixel of
the distorted image once per camera (camera.undistort_pixels on the pixel grid, the model's own inverse, which
tests/test_distortion.py checks against cv2.undistortPoints), and the pinhole
it is rendered by, :func:`render_intrinsics`: the camera's K with the image grown on each side until it holds
every u_p (plus a 2-pixel interpolation margin), so the distorted image has no hole at its border (barrel
distortion sees beyond the pinhole's frame). Each frame is then one ``cv2.remap`` (bilinear).
"""

from __future__ import annotations

import dataclasses as dc
import functools
import math

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from ..camera import undistort_pixels
from ..config import Intrinsics

#: Pixels of interpolation margin around the undistorted grid in the rendered pinhole image.
MARGIN_PX = 2


@dc.dataclass(frozen=True)
class LensMaps:
    """The pinhole the frame is rendered by and, for every pixel (row v, column u) of the camera's image, the
    rendered pixel it shows: ``map_u``, ``map_v`` (H, W) float32, cv2.remap's maps."""

    render: Intrinsics
    map_u: np.ndarray
    map_v: np.ndarray


def _key(intr: Intrinsics) -> tuple:
    return (float(intr.fku), float(intr.fkv), float(intr.u0), float(intr.v0), int(intr.width), int(intr.height),
            tuple(float(c) for c in intr.distortion))  # fmt: skip


@functools.lru_cache(maxsize=8)
def _maps(key: tuple) -> LensMaps:
    fku, fkv, u0, v0, W, H, d = key
    intr = Intrinsics(fku, fkv, u0, v0, W, H, list(d))
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    pin = undistort_pixels(intr, np.stack([u, v], axis=-1))  # (H, W, 2), the project's undistortion
    left = max(0, math.ceil(-pin[..., 0].min())) + MARGIN_PX
    top = max(0, math.ceil(-pin[..., 1].min())) + MARGIN_PX
    right = max(0, math.ceil(pin[..., 0].max() - (W - 1))) + MARGIN_PX
    bottom = max(0, math.ceil(pin[..., 1].max() - (H - 1))) + MARGIN_PX
    render = Intrinsics(fku, fkv, u0 + left, v0 + top, W + left + right, H + top + bottom)
    return LensMaps(render, (pin[..., 0] + left).astype(np.float32), (pin[..., 1] + top).astype(np.float32))


def lens_maps(intr: Intrinsics) -> LensMaps:
    """The remap of a camera with distortion (module docstring), computed once per camera (cached)."""
    return _maps(_key(intr))


def render_intrinsics(intr: Intrinsics) -> Intrinsics:
    """The pinhole a camera's frames are rendered by: ``intr`` itself without distortion, else the wider one of
    :func:`lens_maps`."""
    return lens_maps(intr).render if intr.has_distortion() else intr


def distort_image(image: np.ndarray, maps: LensMaps) -> np.ndarray:
    """The camera's (H, W, ...) image from the rendered pinhole ``image`` (bilinear; outside it: 0)."""
    return cv2.remap(image, maps.map_u, maps.map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


class LensDistortion(LeafSystem):
    """Input ``rendered`` (ImageRgba8U of :func:`render_intrinsics`), output ``color_image`` (ImageRgba8U of the
    camera, W x H): the pinhole render seen through the lens of ``intrinsics`` (:func:`distort_image`)."""

    def __init__(self, intrinsics: Intrinsics):
        super().__init__()
        self.maps = lens_maps(intrinsics)
        r = self.maps.render
        self._in = self.DeclareAbstractInputPort("rendered", AbstractValue.Make(ImageRgba8U(r.width, r.height)))
        W, H = int(intrinsics.width), int(intrinsics.height)
        self.DeclareAbstractOutputPort(
            "color_image", lambda: AbstractValue.Make(ImageRgba8U(W, H)), self._calc, {self._in.ticket()}
        )

    def _calc(self, context, output):
        output.get_mutable_value().mutable_data[:] = distort_image(self._in.Eval(context).data, self.maps)


def pinhole_look(look, maps: LensMaps):
    """The windows of the pinhole render that hold the undistorted pixels of each window of ``look`` (its
    render_boxes, a look.LookWindows of the camera), EDGE_PX + MARGIN_PX wider (the render's edge effects stay out
    of the remapped window) and the principal point (a CameraInfo condition)."""
    from .look import EDGE_PX, LookWindows

    r, pad = maps.render, EDGE_PX + MARGIN_PX
    boxes = []
    for x0, y0, x1, y1 in look.render_boxes:
        mu, mv = maps.map_u[y0:y1, x0:x1], maps.map_v[y0:y1, x0:x1]
        cx, cy = float(r.u0) + 0.5, float(r.v0) + 0.5
        boxes.append((max(0, min(math.floor(mu.min()) - pad, math.floor(cx) - 1)),
                      max(0, min(math.floor(mv.min()) - pad, math.floor(cy) - 1)),
                      min(r.width, max(math.ceil(mu.max()) + pad + 1, math.ceil(cx) + 1)),
                      min(r.height, max(math.ceil(mv.max()) + pad + 1, math.ceil(cy) + 1))))  # fmt: skip
    return LookWindows(int(r.width), int(r.height), tuple(boxes), tuple(boxes))


class LensWindows(LeafSystem):
    """The windowed chain through the lens: input ``pinhole_windows`` (look.WindowImages of a WindowedCamera of the
    pinhole render on :func:`pinhole_look`'s windows), output ``windows`` (WindowImages of the camera's windows,
    ``look.render_boxes``), each remapped from its pinhole window (:func:`distort_image`)."""

    def __init__(self, intrinsics: Intrinsics, look):
        from .look import WindowImages

        super().__init__()
        self.maps, self.look = lens_maps(intrinsics), look
        self.pinhole = pinhole_look(look, self.maps)
        self._in = self.DeclareAbstractInputPort("pinhole_windows", AbstractValue.Make(WindowImages()))
        self.DeclareAbstractOutputPort(
            "windows", lambda: AbstractValue.Make(WindowImages()), self._calc, {self._in.ticket()}
        )

    def _calc(self, context, output):
        from .look import WindowImages

        src = self._in.Eval(context)
        images = []
        for i, ((x0, y0, x1, y1), (a0, b0, _, _)) in enumerate(zip(self.look.render_boxes, self.pinhole.boxes)):
            sub = LensMaps(self.maps.render, self.maps.map_u[y0:y1, x0:x1] - a0, self.maps.map_v[y0:y1, x0:x1] - b0)
            img = ImageRgba8U(x1 - x0, y1 - y0)
            img.mutable_data[:] = distort_image(src.rgba(i), sub)
            images.append(img)
        output.set_value(WindowImages(self.look.render_boxes, tuple(images)))


def add_windowed_camera(builder, intrinsics, look, scene: dict, prefix: str = "look"):
    """The windows of ``look`` rendered (``{prefix}_camera``, look.WindowedCamera) and, through a lens, remapped
    (``{prefix}_lens``, lens.LensWindows, from the windows of the pinhole render); returns (camera, windows port)."""
    from .look import WindowedCamera

    if not intrinsics.has_distortion():
        camera = builder.AddNamedSystem(f"{prefix}_camera", WindowedCamera(intrinsics, look, scene["camera_frame_id"]))
        builder.Connect(scene["scene_graph"].get_query_output_port(), camera.GetInputPort("query_object"))
        return camera, camera.GetOutputPort("windows")
    lens = LensWindows(intrinsics, look)
    camera = builder.AddNamedSystem(
        f"{prefix}_camera", WindowedCamera(lens.maps.render, lens.pinhole, scene["camera_frame_id"])
    )
    builder.Connect(scene["scene_graph"].get_query_output_port(), camera.GetInputPort("query_object"))
    builder.AddNamedSystem(f"{prefix}_lens", lens)
    builder.Connect(camera.GetOutputPort("windows"), lens.GetInputPort("pinhole_windows"))
    return camera, lens.GetOutputPort("windows")
