"""Where the detector looks: the image windows around the lasers' epipolar segments, rendered alone.

Identification (identify.py) accepts a blob for laser i only when its centroid lies within
``epipolar_tolerance_px`` of i's segment, and the segments are fixed in the image (the sensor model's
rays and intrinsics). A pixel farther from every segment than

    reach = tolerance + R_blob + MARGIN_PX + RING_PX + BACKGROUND_KERNEL // 2

(at the segment's nearest point) can neither belong to a round candidate blob (R_blob: where the brightest
spot at that point's depth, blur included, falls below the lowest threshold; reach_px), nor to its
measurement window, nor to the local background of those pixels within half the background kernel. (At
the nearest depth a spot on a plane tilted by theta is 1 / cos(theta) longer: up to about 55 deg it stays
within those margins.) :func:`look_windows` covers every segment's band of half-width ``reach`` with a few axis-aligned rectangles (a segment cut in pieces,
then rectangles merged, whichever costs fewer rendered pixels, a render call counted as
RENDER_CALL_PX pixels) and falls back to the whole image when that is cheaper. Each rectangle is
rendered by its own crop of the camera (:class:`WindowedCamera`: the same CameraInfo with the
principal point shifted, which Drake wants inside the crop: every window holds it, so a window pixel is the full frame's pixel, within one 8-bit level) EDGE_PX
larger on each inner side: the anti-aliasing pass and the blur differ there, and that edge is dropped.

The formed frame (formation.WindowFormation) is the full (H, W) image with the pixels outside the
windows at 0, and the detector (detect.detect_blobs ``look``) ignores them: its background opening and
its noise estimate use looked pixels only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import ClippingRange, ColorRenderCamera, QueryObject, RenderCameraCore
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import CameraInfo

from ..config import Intrinsics
from ..config.sensing import SensingConfig
from .camera_model import CLIPPING, DRAKE_PIXEL_OFFSET, RENDERER_NAME
from .detect import BACKGROUND_KERNEL, MARGIN_PX, RING_PX
from .identify import EpipolarModel

#: Pixels rendered on each inner side of a window and dropped (anti-aliasing and blur edges).
EDGE_PX = 4
#: Cost of one render call, in rendered pixels (RenderEngineVtk on llvmpipe: about 0.7 ms, 25 ns per pixel).
RENDER_CALL_PX = 25_000
#: A segment is cut in at most this many pieces.
MAX_PIECES = 8

Box = tuple[int, int, int, int]  # x0, y0, x1, y1 (pixels; x1, y1 excluded)


@dataclass(frozen=True)
class LookWindows:
    """The looked-at region of an (height, width) image: ``boxes`` (inner rectangles, their union is the
    region) and ``render_boxes`` (each box grown by EDGE_PX on its inner sides, what is rendered)."""

    width: int
    height: int
    boxes: tuple[Box, ...]
    render_boxes: tuple[Box, ...]

    @property
    def full(self) -> bool:
        """True when the region is the whole image."""
        return self.boxes == ((0, 0, self.width, self.height),)

    def mask(self) -> np.ndarray:
        """(H, W) bool: the looked-at pixels."""
        m = np.zeros((self.height, self.width), bool)
        for x0, y0, x1, y1 in self.boxes:
            m[y0:y1, x0:x1] = True
        return m

    def fraction(self) -> float:
        """Fraction of the image's pixels looked at."""
        return float(self.mask().mean())

    def rendered_px(self) -> int:
        """Pixels rendered per frame (overlaps counted twice)."""
        return int(sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in self.render_boxes))

    @classmethod
    def whole(cls, width: int, height: int) -> LookWindows:
        """The whole image."""
        box = (0, 0, int(width), int(height))
        return cls(int(width), int(height), (box,), (box,))


def reach_px(model: EpipolarModel, sensing: SensingConfig, depth=None):
    """Half-width (px) of the band around a segment that the detector must see (module docstring), at the camera
    depth ``depth`` (m, a number or an array) of the segment's point, or at the nearest depth of the range (None).

    R_blob: the radius where a round spot at that depth (standard deviation sigma, blur included) of the
    brightest amplitude A = exposure / saturation (fractions of full scale) falls to the lowest threshold
    T = min_contrast: sigma sqrt(2 ln(A / T)), plus one pixel.
    """
    z = model.depth_range[0] if depth is None else np.asarray(depth, float)
    sigma = np.hypot(model.focal_px() * sensing.beam_diameter / 4.0 / z, sensing.blur_sigma_px)
    ratio = max(sensing.exposure / sensing.saturation / sensing.min_contrast, 1.0)
    r_blob = sigma * np.sqrt(2.0 * np.log(ratio)) + 1.0
    reach = sensing.epipolar_tolerance_px + r_blob + MARGIN_PX + RING_PX + BACKGROUND_KERNEL // 2
    return float(reach) if depth is None else reach


def _area(b: Box) -> int:
    return max(b[2] - b[0], 0) * max(b[3] - b[1], 0)


def _union(a: Box, b: Box) -> Box:
    return min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3])


def _straddle(box: Box, centre: tuple[float, float]) -> Box:
    """``box`` grown to hold the principal point (Drake's CameraInfo wants it strictly inside the image)."""
    cx, cy = centre
    return (min(box[0], int(np.floor(cx)) - 1), min(box[1], int(np.floor(cy)) - 1),
            max(box[2], int(np.ceil(cx)) + 1), max(box[3], int(np.ceil(cy)) + 1))  # fmt: skip


def _pieces(p: np.ndarray, reach: np.ndarray, W: int, H: int, centre: tuple[float, float]) -> list[Box]:
    """The cheapest cover (boxes clipped to the image, each holding the principal point ``centre``) of the band
    around a segment sampled at points p (n, 2) of half-widths ``reach`` (n)."""
    r = reach[:, None]
    inside = np.all((p > -r) & (p < np.array([W - 1, H - 1]) + r), axis=1)
    if not inside.any():
        return []
    p, r = p[inside], r[inside]
    best: list[Box] = []
    best_cost = np.inf
    for n in range(1, MAX_PIECES + 1):
        boxes = []
        for chunk, rc in zip(np.array_split(p, n), np.array_split(r, n)):
            lo, hi = (chunk - rc).min(axis=0), (chunk + rc).max(axis=0)
            box = (max(int(np.floor(lo[0])), 0), max(int(np.floor(lo[1])), 0),
                   min(int(np.ceil(hi[0])) + 1, W), min(int(np.ceil(hi[1])) + 1, H))  # fmt: skip
            boxes.append(_straddle(box, centre))
        cost = sum(_area(bx) + RENDER_CALL_PX for bx in boxes)
        if cost < best_cost:
            best, best_cost = boxes, cost
    return best


def _merge(boxes: list[Box]) -> list[Box]:
    """Merge two boxes while their bounding box costs fewer rendered pixels than the two apart."""
    boxes = list(boxes)
    merged = True
    while merged:
        merged = False
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                u = _union(boxes[i], boxes[j])
                if _area(u) <= _area(boxes[i]) + _area(boxes[j]) + RENDER_CALL_PX:
                    boxes[i] = u
                    del boxes[j]
                    merged = True
                    break
            if merged:
                break
    return boxes


def look_windows(model: EpipolarModel, sensing: SensingConfig, intrinsics: Intrinsics) -> LookWindows:
    """The windows of the camera's image (``intrinsics``: the TRUE ones, which render) the detector must see
    (module docstring), or the whole image. Every window holds the principal point (a CameraInfo condition).
    Through a lens (the model's estimated one) the windows cover the segments' curves (lens.py renders them)."""
    W, H = int(intrinsics.width), int(intrinsics.height)
    centre = (float(intrinsics.u0) + DRAKE_PIXEL_OFFSET, float(intrinsics.v0) + DRAKE_PIXEL_OFFSET)
    if sensing.look_region == "full":
        return LookWindows.whole(W, H)
    s = np.linspace(0.0, 1.0, 2049)
    z0, z1 = model.depth_range
    reach = np.asarray(reach_px(model, sensing, 1.0 / ((1.0 - s) / z0 + s / z1)))  # 1/Z is affine along a segment
    # Through a lens the segments are the curves of model.image_segments (the same depths); its magnification
    # (d u_d / d u_p, above 1 where it stretches the image) widens the band.
    curves = model.image_segments(len(s)) if model.intrinsics.has_distortion() else None
    boxes: list[Box] = []
    for i, (a, b) in enumerate(model.segments()):
        if curves is None:
            boxes.extend(_pieces(a[None, :] + s[:, None] * (b - a)[None, :], reach, W, H, centre))
        else:
            boxes.extend(_pieces(curves[i], reach * _magnification(model.intrinsics), W, H, centre))
    boxes = _merge(boxes)
    grown = [(x0 - EDGE_PX * (x0 > 0), y0 - EDGE_PX * (y0 > 0), x1 + EDGE_PX * (x1 < W), y1 + EDGE_PX * (y1 < H))
             for x0, y0, x1, y1 in boxes]  # fmt: skip
    grown = [(max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)) for x0, y0, x1, y1 in grown]
    if not boxes or sum(_area(b) + RENDER_CALL_PX for b in grown) >= W * H + RENDER_CALL_PX:
        return LookWindows.whole(W, H)
    return LookWindows(W, H, tuple(boxes), tuple(grown))


def _magnification(intr: Intrinsics) -> float:
    """Largest local magnification of the lens over the image, at least 1 (1 / the smallest singular value of the
    undistortion's Jacobian, by differences on a 16-pixel grid)."""
    from ..camera import undistort_pixels

    u, v = np.meshgrid(np.arange(0.0, intr.width + 16, 16), np.arange(0.0, intr.height + 16, 16))
    p = undistort_pixels(intr, np.stack([u, v], axis=-1))
    du, dv = (p[:, 1:] - p[:, :-1])[:-1] / 16.0, (p[1:] - p[:-1])[:, :-1] / 16.0
    J = np.stack([du, dv], axis=-1)  # (.., 2, 2): columns d p / du, d p / dv
    return float(max(1.0, 1.0 / np.linalg.svd(J, compute_uv=False)[..., -1].min()))


def crop_camera_info(intrinsics: Intrinsics, box: Box) -> CameraInfo:
    """Drake CameraInfo of the window ``box`` of the camera (render.camera_info with the principal point shifted)."""
    x0, y0, x1, y1 = box
    return CameraInfo(
        width=x1 - x0,
        height=y1 - y0,
        focal_x=float(intrinsics.fku),
        focal_y=float(intrinsics.fkv),
        center_x=float(intrinsics.u0) + DRAKE_PIXEL_OFFSET - x0,
        center_y=float(intrinsics.v0) + DRAKE_PIXEL_OFFSET - y0,
    )


@dataclass
class WindowImages:
    """The rendered windows of one frame: ``boxes`` (LookWindows.render_boxes) and their images (ImageRgba8U;
    ``rgba(i)``: the (h, w, 4) array of window i)."""

    boxes: tuple[Box, ...] = ()
    images: tuple = ()

    def rgba(self, i: int) -> np.ndarray:
        """The (h, w, 4) uint8 RGBA array of window i (a view of its image)."""
        return self.images[i].data


class WindowedCamera(LeafSystem):
    """Renders the windows of a LookWindows with crops of the camera (input ``query_object``, output ``windows``:
    WindowImages).

    ``parent_frame_id`` and ``X_PC`` place the camera as the RgbdSensor's; ``renderer`` names the render engine.
    """

    def __init__(self, intrinsics: Intrinsics, look: LookWindows, parent_frame_id, X_PC: RigidTransform | None = None,
                 renderer: str = RENDERER_NAME):  # fmt: skip
        super().__init__()
        self.look, self.parent_frame_id = look, parent_frame_id
        self.X_PC = RigidTransform() if X_PC is None else X_PC
        clip = ClippingRange(*CLIPPING)
        self.cameras = [
            ColorRenderCamera(
                RenderCameraCore(renderer, crop_camera_info(intrinsics, b), clip, RigidTransform()), False
            )
            for b in look.render_boxes
        ]
        self._query = self.DeclareAbstractInputPort("query_object", AbstractValue.Make(QueryObject()))
        self.DeclareAbstractOutputPort(
            "windows", lambda: AbstractValue.Make(WindowImages()), self._calc, {self._query.ticket()}
        )

    def _calc(self, context, output):
        query = self._query.Eval(context)
        images = tuple(query.RenderColorImage(c, self.parent_frame_id, self.X_PC) for c in self.cameras)
        output.set_value(WindowImages(self.look.render_boxes, images))
