"""Plane of a calibration view from a rendered target: a grid of dark dots on the panel, found by OpenCV's
``findCirclesGrid``, refined to intensity centroids, and ``solvePnP`` (``calibrate --simulate --sensing rendered
--plane target``).

The target image is rendered with the lasers off (Drake's VTK renderer, the scenario's true intrinsics and image
formation) from the same camera pose as the laser image. The grid has ``rows`` x ``cols`` Gaussian dots centred on
the panel origin; ``cols`` != ``rows``, so only the half-turn ambiguity of the order remains, which leaves the plane
unchanged. PnP gives the grid's pose in the camera frame and so the plane n_C . p + d = 0.
"""

import dataclasses as dc
import hashlib
import os
import tempfile
from pathlib import Path

import cv2
import numpy as np
from pydrake.geometry import (
    Box,
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    GeometryInstance,
    MakeRenderEngineVtk,
    PerceptionProperties,
    RenderCameraCore,
    RenderEngineVtkParams,
    RenderLabel,
    Rgba,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import RgbdSensor

from ..config import Intrinsics, Scenario
from ..errors import ConfigError

#: Largest RMS reprojection error (px) of an accepted PnP solution.
MAX_PNP_RMS_PX = 1.0


@dc.dataclass
class DotGridTarget:
    """A rows x cols grid of dark Gaussian dots (1/e^2 diameter ``dot``, centre spacing ``spacing``, m) on a light
    panel, centred at the origin. A smooth dot, like the rendered laser spots, has its intensity centroid at its
    centre (a rasterized edge pattern, a chessboard or hard discs, is off by up to 1 px in Drake's VTK images)."""

    rows: int = 5
    cols: int = 7
    spacing: float = 0.055
    dot: float = 0.012
    panel_gray: float = 0.9

    def points_W(self) -> np.ndarray:
        """Dot centres (rows*cols, 3) on z_W = 0, row-major."""
        x = (np.arange(self.cols) - (self.cols - 1) / 2) * self.spacing
        y = (np.arange(self.rows) - (self.rows - 1) / 2) * self.spacing
        X, Y = np.meshgrid(x, y)
        return np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])

    def texture(self) -> str:
        """PNG (path) of one dot over a square of 2 dot diameters: panel (1 - g) + black g, g = exp(-2 rho^2 / w^2)."""
        n = 128
        rho = (np.arange(n) + 0.5) / n * 2.0 - 1.0  # in dot diameters
        g = np.exp(-2.0 * (rho[None, :] ** 2 + rho[:, None] ** 2) / 0.25)
        img = np.round(255.0 * (self.panel_gray * (1.0 - g) + 0.02 * g)).astype(np.uint8)
        folder = Path(tempfile.gettempdir()) / "ptp_drake_textures"
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"dot_{hashlib.sha1(img.tobytes()).hexdigest()[:16]}.png"
        if not path.is_file():
            tmp = folder / f"{path.stem}.{os.getpid()}.png"
            cv2.imwrite(str(tmp), np.dstack([img] * 3))
            os.replace(tmp, path)
        return str(path)


def _perception(gray: float, texture: str = "") -> PerceptionProperties:
    props = PerceptionProperties()
    props.AddProperty("phong", "diffuse", Rgba(gray, gray, gray, 1.0))
    if texture:
        props.AddProperty("phong", "diffuse_map", texture)
    props.AddProperty("label", "id", RenderLabel(1))
    return props


def render_target(scenario: Scenario, target: DotGridTarget, X_WC: RigidTransform, seed: int) -> np.ndarray:
    """The (H, W, 4) uint8 target image seen from X_WC (lasers off), with the scenario's image formation."""
    from ..sensing.formation import form_image
    from ..sensing.render import CLIPPING, camera_info

    b = DiagramBuilder()
    sg = b.AddSystem(SceneGraph())
    params = RenderEngineVtkParams()
    params.default_clear_color = np.zeros(3)
    sg.AddRenderer("target_vtk", MakeRenderEngineVtk(params))
    src = sg.RegisterSource("target")
    panel = sg.RegisterAnchoredGeometry(src, GeometryInstance(RigidTransform([0, 0, -0.005]), Box(3, 3, 0.01), "panel"))
    sg.AssignRole(src, panel, _perception(target.panel_gray))
    side, tex = 2.0 * target.dot, target.texture()
    for k, p in enumerate(target.points_W()):
        g = GeometryInstance(RigidTransform(p + [0, 0, 1e-5]), Box(side, side, 1e-5), f"dot_{k}")
        sg.AssignRole(src, sg.RegisterAnchoredGeometry(src, g), _perception(1.0, tex))
    core = RenderCameraCore("target_vtk", camera_info(scenario.intrinsics), ClippingRange(*CLIPPING), RigidTransform())
    cam = b.AddSystem(
        RgbdSensor(
            sg.world_frame_id(),
            X_WC,
            ColorRenderCamera(core, False),
            DepthRenderCamera(core, DepthRange(CLIPPING[0] + 1e-3, CLIPPING[1] - 1e-3)),
        )
    )
    b.Connect(sg.get_query_output_port(), cam.query_object_input_port())
    diagram = b.Build()
    ctx = diagram.CreateDefaultContext()
    img = cam.color_image_output_port().Eval(cam.GetMyContextFromRoot(ctx))
    rendered = np.array(img.data, copy=True)
    noise = np.random.default_rng(seed).standard_normal(rendered.shape[0] * rendered.shape[1]).astype(np.float32)
    return form_image(rendered, scenario.sensing, noise)


def refine_dots(gray: np.ndarray, centers: np.ndarray, radius_px: float) -> np.ndarray:
    """Intensity centroids of (background - image) in a disc of ``radius_px`` around each rough centre (n, 2)."""
    g = gray.astype(float)
    out = np.empty_like(centers, dtype=float)
    r = int(np.ceil(radius_px))
    for k, (u, v) in enumerate(centers):
        u0, v0 = int(round(u)), int(round(v))
        ys, xs = np.mgrid[v0 - r : v0 + r + 1, u0 - r : u0 + r + 1]
        inside = (xs - u) ** 2 + (ys - v) ** 2 <= radius_px**2
        ok = inside & (xs >= 0) & (ys >= 0) & (xs < g.shape[1]) & (ys < g.shape[0])
        win = g[ys[ok], xs[ok]]
        ring = ok & ((xs - u) ** 2 + (ys - v) ** 2 > (0.8 * radius_px) ** 2)
        w = np.clip(np.median(g[ys[ring], xs[ring]]) - win, 0.0, None)
        out[k] = [np.sum(w * xs[ok]) / np.sum(w), np.sum(w * ys[ok]) / np.sum(w)]
    return out


def plane_from_target(image: np.ndarray, target: DotGridTarget, intr: Intrinsics) -> tuple[np.ndarray, float, float]:
    """(n_C, d, rms_px): the panel plane from the dot grid by PnP (OpenCV); ConfigError if not found."""
    gray = cv2.cvtColor(image, cv2.COLOR_RGBA2GRAY) if image.ndim == 3 else image
    found, centers = cv2.findCirclesGrid(gray, (target.cols, target.rows), flags=cv2.CALIB_CB_SYMMETRIC_GRID)
    if not found:
        raise ConfigError(f"target: the {target.rows}x{target.cols} dot grid was not found in the image")
    centers = centers.reshape(-1, 2).astype(float)
    spacing_px = float(np.median(np.linalg.norm(np.diff(centers.reshape(target.rows, target.cols, 2), axis=1), axis=2)))
    centers = refine_dots(gray, centers, 0.4 * spacing_px)
    obj = target.points_W()
    nx, ny = target.cols, target.rows
    # OpenCV fixes the order up to the grid's symmetries but not its handedness: try the order and its mirror (each
    # row reversed) and keep the one a rigid pose explains.
    best = None
    for img_pts in (centers, centers.reshape(ny, nx, 2)[:, ::-1].reshape(-1, 2)):
        img_pts = np.ascontiguousarray(img_pts, dtype=float)
        ok, rvec, tvec = cv2.solvePnP(obj, img_pts, intr.matrix(), None)
        if not ok:
            continue
        proj = cv2.projectPoints(obj, rvec, tvec, intr.matrix(), None)[0].reshape(-1, 2)
        rms = float(np.sqrt(np.mean(np.sum((proj - img_pts) ** 2, axis=1))))
        if best is None or rms < best[0]:
            best = (rms, rvec, tvec)
    if best is None:
        raise ConfigError("target: solvePnP failed")
    rms, rvec, tvec = best
    if rms > MAX_PNP_RMS_PX:
        raise ConfigError(f"target: PnP reprojection error {rms:.3g} px > {MAX_PNP_RMS_PX} px")
    R = cv2.Rodrigues(rvec)[0]
    t = tvec.reshape(3)
    n_C = R @ np.array([0.0, 0.0, 1.0])
    n_C = n_C if n_C @ t > 0 else -n_C  # away from the camera
    return n_C, float(-n_C @ t), rms
