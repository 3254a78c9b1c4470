"""Rendering the laser spots with Drake: a finite panel and one spot per laser in a SceneGraph, seen by an RgbdSensor.

The one place where the pixel convention is fixed (:func:`camera_info`): the project uses OpenCV's
(the centre of the top-left pixel is (0, 0), ``ptp_drake.camera.project``); Drake's ``CameraInfo``
puts pixel centres at half-integers (array index i covers [i, i + 1)), so a point Drake projects to
c lands at array index c - 0.5. ``camera_info`` therefore shifts the principal point by
:data:`DRAKE_PIXEL_OFFSET` = +0.5: the rendered image's array index (column, row) of a spot equals
``project(intrinsics, p_CS)``.

Scene: the panel (a box under the plane, ``panel_gray`` or ``panel_texture``; a curved part's own shape,
part_shape.py), the spots as thin squares lying 20 um in front of the surface (tangent to it), textured with a Gaussian beam of 1/e^2 diameter
``beam_diameter`` on the panel's grey (spot_texture), an optional distractor (a dimmer copy: a
reflection of a spot elsewhere on the panel) and an optional occluder sphere in front of the lens, all posed every
step by :class:`SpotPoses` from the camera pose and the ray-plane intersections. Lighting is
RenderEngineVtk's default, a directional light fixed to the camera.

Quick use (free camera): ``FrameRenderer(scenario).render(X_WC)`` -> (H, W) uint8 formed frame.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    FrameId,
    FramePoseVector,
    GeometryFrame,
    GeometryInstance,
    MakeRenderEngineVtk,
    PerceptionProperties,
    RenderCameraCore,
    RenderEngineVtkParams,
    RenderLabel,
    Rgba,
    Role,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from ..camera import vector_to_pose
from ..config import Intrinsics, Scenario
from ..config.sensing import SensingConfig
from ..errors import ConfigError
from ..part_shape import part_shape
from ..surfaces import Pose, make_surface
from .camera_model import CLIPPING, DRAKE_PIXEL_OFFSET, RENDERER_NAME
from .lens import LensDistortion, render_intrinsics

#: Height of the spot squares above the panel (m) and their thickness.
SPOT_LIFT, SPOT_THICKNESS = 2e-5, 1e-5
#: Where absent geometry (a disabled occluder) is parked, in the camera frame: far behind the camera.
PARKED_C = np.array([0.0, 0.0, -1000.0])
_LABEL_PANEL, _LABEL_SPOT, _LABEL_DISTRACTOR, _LABEL_OCCLUDER = 1, 2, 3, 4


def camera_info(intrinsics: Intrinsics) -> CameraInfo:
    """Drake CameraInfo rendering with the project's (OpenCV) pixel convention: principal point + 0.5."""
    return CameraInfo(
        width=int(intrinsics.width),
        height=int(intrinsics.height),
        focal_x=float(intrinsics.fku),
        focal_y=float(intrinsics.fkv),
        center_x=float(intrinsics.u0) + DRAKE_PIXEL_OFFSET,
        center_y=float(intrinsics.v0) + DRAKE_PIXEL_OFFSET,
    )


#: Side of the textured square carrying a spot, in beam diameters, and its texture's resolution (px).
SPOT_SQUARE, TEXTURE_PX = 2.0, 128


def spot_texture(sensing: SensingConfig, intensity: float = 1.0) -> str:
    """PNG (path) of a spot on the panel: a Gaussian beam of 1/e^2 diameter ``beam_diameter`` over the panel grey.

    The texture covers a square of SPOT_SQUARE beam diameters; pixel value = panel (1 - g) + laser g with
    g = intensity exp(-2 rho^2 / w^2), w = beam_diameter / 2. A smooth profile is what a laser spot is,
    and, unlike a rasterized disc (whose centroid is off by up to 0.2 px at 6 mm and 0.6 m), its
    point-sampled centroid is its centre. Written once per content under the temp directory.
    """
    n = TEXTURE_PX
    rho = (np.arange(n) + 0.5) / n * SPOT_SQUARE - SPOT_SQUARE / 2.0  # in beam diameters
    r2 = rho[None, :] ** 2 + rho[:, None] ** 2
    g = np.clip(intensity, 0.0, 1.0) * np.exp(-2.0 * r2 / 0.25)  # w = 1/2 beam diameter
    panel = np.full(3, sensing.panel_gray)
    rgb = panel * (1.0 - g[..., None]) + sensing.laser_rgba()[:3] * g[..., None]
    img = np.round(np.clip(rgb, 0.0, 1.0) * 255.0).astype(np.uint8)
    digest = hashlib.sha1(img.tobytes()).hexdigest()[:16]
    folder = Path(tempfile.gettempdir()) / "ptp_drake_textures"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"spot_{digest}.png"
    if not path.is_file():
        tmp = folder / f"spot_{digest}.{os.getpid()}.png"
        cv2.imwrite(str(tmp), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        os.replace(tmp, path)
    return str(path)


def _perception(rgba, label: int, texture: str = "") -> PerceptionProperties:
    props = PerceptionProperties()
    props.AddProperty("phong", "diffuse", Rgba(*[float(c) for c in rgba]))
    if texture:
        props.AddProperty("phong", "diffuse_map", texture)
    props.AddProperty("label", "id", RenderLabel(label))
    return props


def occluder_position_C(sensing: SensingConfig, t: float) -> np.ndarray:
    """Centre of the occluder in the camera frame at time t: its position inside [t_start, t_end), else parked."""
    o = sensing.occluder
    return np.asarray(o[:3], float) if o and o[4] <= t < o[5] else PARKED_C


class SpotPoses(LeafSystem):
    """Poses of the spot squares (and the camera frame, distractor, occluder) as a FramePoseVector.

    Inputs ``X_WC`` (12), ``p_CS`` (3N for the N frames ``spot_1`` .. ``spot_N`` of ``frames``: the ray-plane
    intersections of LaserCrossSystem) and, optional,
    ``occluder_C`` (3: the occluder's centre in the camera frame, overriding its time window); output
    ``geometry_pose`` for the scene graph. Each spot square lies on the panel (parallel to it, axes
    R_WP) at X_WC p_CS, lifted SPOT_LIFT towards the camera side (+z_P).
    """

    def __init__(self, frames: dict, R_WP: np.ndarray, sensing: SensingConfig, surface=None):
        super().__init__()
        self.frames, self.R_WP = frames, np.asarray(R_WP, float)
        self.sensing = sensing
        self.n_lasers = sum(1 for name in frames if name.startswith("spot_"))
        #: A curved surface (surfaces.Surface, still): each square is tangent to it at its spot, lifted along
        #: its normal; None or planar: parallel to the panel.
        self.surface = None if surface is None or surface.is_planar else surface
        self.DeclareVectorInputPort("X_WC", 12)
        self.DeclareVectorInputPort("p_CS", 3 * self.n_lasers)
        #: Optional: where the occluder is (camera frame); when given it overrides the occluder's time window.
        self._occluder_C = self.DeclareVectorInputPort("occluder_C", 3)
        self.DeclareAbstractOutputPort(
            "geometry_pose", lambda: AbstractValue.Make(FramePoseVector()), self._calc, {self.all_sources_ticket()}
        )

    def spot_frames_W(self, X_WC: np.ndarray, p_CS: np.ndarray) -> tuple[np.ndarray, list]:
        """Centres (N x 3) of the rendered spots in the world frame and the rotations of their squares (z_square:
        towards the camera's side of the surface)."""
        R_WC, p_WC = vector_to_pose(X_WC)
        p = p_CS.reshape(-1, 3)
        if self.surface is None:
            return p @ R_WC.T + p_WC + SPOT_LIFT * self.R_WP[:, 2], [RotationMatrix(self.R_WP)] * len(p)
        up_W = -(np.asarray(self.surface.normal(self.surface.X_WS0, Pose(R_WC, p_WC), p), float) @ R_WC.T)
        rots = [RotationMatrix.MakeFromOneVector(u, 2) for u in up_W]
        return p @ R_WC.T + p_WC + SPOT_LIFT * up_W, rots

    def spot_positions_W(self, X_WC: np.ndarray, p_CS: np.ndarray) -> np.ndarray:
        """Centres (N x 3) of the rendered spots in the world frame."""
        return self.spot_frames_W(X_WC, p_CS)[0]

    def _calc(self, context, output):
        X_WC = self.get_input_port(0).Eval(context)
        p_CS = self.get_input_port(1).Eval(context)
        R_WC, p_WC = vector_to_pose(X_WC)
        poses = output.get_mutable_value()
        poses.clear()
        R_WP = RotationMatrix(self.R_WP)
        if "camera" in self.frames:
            poses.set_value(self.frames["camera"], RigidTransform(RotationMatrix(R_WC), p_WC))
        p_WS, rots = self.spot_frames_W(X_WC, p_CS)
        for i in range(self.n_lasers):
            poses.set_value(self.frames[f"spot_{i + 1}"], RigidTransform(rots[i], p_WS[i]))
        if "distractor" in self.frames:
            d = self.sensing.distractor
            k, dx, dy = int(d[0]) - 1, float(d[1]), float(d[2])
            poses.set_value(self.frames["distractor"], RigidTransform(R_WP, p_WS[k] + self.R_WP @ [dx, dy, 0.0]))
        if "occluder" in self.frames:
            if self._occluder_C.HasValue(context):
                p_C = self._occluder_C.Eval(context)
            else:
                p_C = occluder_position_C(self.sensing, context.get_time())
            poses.set_value(self.frames["occluder"], RigidTransform(RotationMatrix(R_WC), R_WC @ p_C + p_WC))


def add_panel(scene_graph: SceneGraph, source_id, sensing: SensingConfig, X_WP: RigidTransform, surface=None) -> None:
    """The free camera's finite panel: a 1 cm box under the plane z_P = 0, centred at ``panel_center``; a curved
    ``surface`` (surfaces.Surface posed at X_WP X_PS) is drawn as its shape instead (part_shape.part_shape)."""
    sx, sy = sensing.panel_size
    cx, cy = sensing.panel_center
    shape = None if surface is None else part_shape(surface, length=max(sx, sy))
    if shape is not None:
        X_WS = RigidTransform(RotationMatrix(surface.X_WS0.R), surface.X_WS0.p)
        instance = GeometryInstance(X_WS @ shape[1], shape[0], "panel")
    else:
        instance = GeometryInstance(X_WP @ RigidTransform([cx, cy, -0.005]), Box(sx, sy, 0.01), "panel")
    gid = scene_graph.RegisterAnchoredGeometry(source_id, instance)
    rgba = [sensing.panel_gray] * 3 + [1.0]
    if sensing.panel_texture:
        rgba = [1.0, 1.0, 1.0, 1.0]  # the texture is multiplied by the diffuse colour
    scene_graph.AssignRole(source_id, gid, _perception(rgba, _LABEL_PANEL, sensing.panel_texture))


def _scene_shapes(sensing: SensingConfig, n: int) -> list[tuple]:
    """(name, shape, rgba, label, texture) of the posed geometry: the n spot squares ``spot_1`` .. ``spot_n``, the
    optional distractor and occluder."""
    side = SPOT_SQUARE * sensing.beam_diameter
    white = [1.0, 1.0, 1.0, 1.0]
    square = Box(side, side, SPOT_THICKNESS)
    shapes: list[tuple] = [(f"spot_{i + 1}", square, white, _LABEL_SPOT, spot_texture(sensing)) for i in range(n)]
    if sensing.distractor and int(sensing.distractor[0]) > n:
        raise ConfigError(f"sensing.distractor: laser {int(sensing.distractor[0])} of a sensor of {n} lasers")
    if sensing.distractor:
        tex = spot_texture(sensing, sensing.distractor[3])
        shapes.append(("distractor", square, white, _LABEL_DISTRACTOR, tex))
    if sensing.occluder:
        shapes.append(("occluder", Sphere(sensing.occluder[3]), [0.02, 0.02, 0.02, 1.0], _LABEL_OCCLUDER, ""))
    return shapes


def AddSpotScene(
    builder: DiagramBuilder,
    scenario: Scenario,
    X_WC_port,
    p_CS_port,
    scene_graph: SceneGraph | None = None,
    camera_frame_id: FrameId | None = None,
    X_WP: RigidTransform | None = None,
    with_panel: bool = True,
) -> dict:
    """Spot squares posed by SpotPoses, a VTK renderer and an RgbdSensor with the scenario's TRUE intrinsics.

    Args:
        X_WC_port, p_CS_port: camera pose and spots in the camera frame (LaserCrossSystem: 3N for the N lasers of
            ``scenario.cross``, one spot square each).
        scene_graph: an existing SceneGraph (the arm's, whose links then hide spots); None adds one.
        camera_frame_id: the geometry frame of the camera (the arm's camera_link); None registers a
            camera frame posed by SpotPoses from X_WC.
        X_WP: panel frame (its plane z_P = 0, camera side z_P > 0); None: the world (free camera).
        with_panel: register the panel (False when the scene already has one, as on the arm).
    Returns:
        ``color_image`` (the camera's colour image port: the RgbdSensor's, or through the lens of lens.py when the
        camera has distortion), ``scene_graph``, ``spot_poses`` (SpotPoses), ``camera`` (RgbdSensor), ``source_id``
        and ``camera_frame_id`` (the frame the camera is fixed to).
    """
    sensing = scenario.sensing
    X_WP = RigidTransform() if X_WP is None else X_WP
    surface = make_surface(scenario.surface, X_WP)
    if scene_graph is None:
        scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    if not scene_graph.HasRenderer(RENDERER_NAME):
        params = RenderEngineVtkParams()
        params.default_clear_color = np.zeros(3)
        scene_graph.AddRenderer(RENDERER_NAME, MakeRenderEngineVtk(params))
    source_id = scene_graph.RegisterSource("ptp_sensing")
    if with_panel:
        add_panel(scene_graph, source_id, sensing, X_WP, surface)
    frames = {}
    if camera_frame_id is None:
        camera_frame_id = frames["camera"] = scene_graph.RegisterFrame(source_id, GeometryFrame("camera"))
    for name, shape, rgba, label, texture in _scene_shapes(sensing, scenario.cross.n_lasers):
        fid = frames[name] = scene_graph.RegisterFrame(source_id, GeometryFrame(name))
        gid = scene_graph.RegisterGeometry(source_id, fid, GeometryInstance(RigidTransform(), shape, name))
        scene_graph.AssignRole(source_id, gid, _perception(rgba, label, texture))
    poses = builder.AddNamedSystem("spot_poses", SpotPoses(frames, X_WP.rotation().matrix(), sensing, surface))
    builder.Connect(X_WC_port, poses.GetInputPort("X_WC"))
    builder.Connect(p_CS_port, poses.GetInputPort("p_CS"))
    builder.Connect(poses.GetOutputPort("geometry_pose"), scene_graph.get_source_pose_port(source_id))
    intr = scenario.intrinsics
    core = RenderCameraCore(
        RENDERER_NAME, camera_info(render_intrinsics(intr)), ClippingRange(*CLIPPING), RigidTransform()
    )
    sensor = builder.AddNamedSystem(
        "rgbd_camera",
        RgbdSensor(
            camera_frame_id,
            RigidTransform(),
            ColorRenderCamera(core, False),
            DepthRenderCamera(core, DepthRange(CLIPPING[0] + 1e-3, CLIPPING[1] - 1e-3)),
        ),
    )
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    color = sensor.color_image_output_port()
    if intr.has_distortion():  # the pinhole render seen through the lens (lens.py)
        lens = builder.AddNamedSystem("lens", LensDistortion(intr))
        builder.Connect(color, lens.GetInputPort("rendered"))
        color = lens.GetOutputPort("color_image")
    return {
        "color_image": color,
        "scene_graph": scene_graph,
        "spot_poses": poses,
        "camera": sensor,
        "source_id": source_id,
        "camera_frame_id": camera_frame_id,
    }


def hide_from_camera(scene_graph: SceneGraph, source_id, name_contains: str) -> int:
    """Remove the perception role of the source's geometries whose name contains ``name_contains``; returns how many."""
    inspector = scene_graph.model_inspector()
    n = 0
    for gid in inspector.GetAllGeometryIds(Role.kPerception):
        if name_contains in inspector.GetName(gid):
            scene_graph.RemoveRole(source_id, gid, Role.kPerception)
            n += 1
    return n


class FrameRenderer:
    """Render single frames of a scenario's free-camera scene (panel z_W = 0, spots of the scenario's cross).

    ``render(X_WC, t)`` returns the formed image (image formation applied, seeded by the scenario's seed
    and the frame index t / period; (H, W) uint8) or, with ``formed=False``, the raw (H, W, 4) RGBA rendering.
    Build once, render many times (the VTK scene is kept).

    ``look`` (a look.LookWindows): also add the rendered loop's windowed chain, ``look_camera`` (WindowedCamera)
    and ``look_formation`` (WindowFormation: the formed frame with only the windows, as the loop sees it).
    """

    def __init__(self, scenario: Scenario, X_WP: RigidTransform | None = None, look=None):
        from pydrake.systems.primitives import ConstantVectorSource

        from ..surfaces import make_surface
        from ..systems import LaserCrossSystem, SurfaceSystem
        from .formation import ImageFormation

        self.scenario = scenario.validate()
        self.X_WP = RigidTransform() if X_WP is None else X_WP
        b = DiagramBuilder()
        cross = scenario.cross
        X_CL = cross.X_CL()
        plane = b.AddNamedSystem("plane", SurfaceSystem(make_surface(None, self.X_WP)))  # the panel z_P = 0
        lasers = b.AddNamedSystem(
            "laser_cross",
            LaserCrossSystem(
                cross.baseline,
                X_CL.rotation().matrix(),
                X_CL.translation(),
                cross.direction_errors(),
                plane.surface,
                layout=cross.layout_arrays(),  # N lasers: p_CS has 3N entries
            ),
        )
        self._pose_source = b.AddNamedSystem("X_WC", ConstantVectorSource(np.zeros(12)))
        b.Connect(self._pose_source.get_output_port(), lasers.GetInputPort("X_WC"))
        b.Connect(plane.GetOutputPort("X_WS"), lasers.GetInputPort("X_WS"))
        parts = AddSpotScene(b, scenario, self._pose_source.get_output_port(), lasers.GetOutputPort("p_CS"), X_WP=X_WP)
        self.formation = b.AddNamedSystem("formation", ImageFormation(scenario))
        b.Connect(parts["color_image"], self.formation.GetInputPort("rendered"))
        self.lasers, self.camera, self.spot_poses = lasers, parts["camera"], parts["spot_poses"]
        self._color = parts["color_image"]
        self.look, self.look_camera, self.look_formation = look, None, None
        if look is not None:
            from .formation import WindowFormation
            from .lens import add_windowed_camera

            self.look_camera, windows = add_windowed_camera(b, scenario.intrinsics, look, parts)
            self.look_formation = b.AddNamedSystem("look_formation", WindowFormation(scenario, look))
            b.Connect(windows, self.look_formation.GetInputPort("windows"))
        self.diagram = b.Build()
        self.context = self.diagram.CreateDefaultContext()

    def set_pose(self, X_WC: RigidTransform, t: float) -> None:
        """Put the camera at X_WC and the clock at t (the next Eval of any port renders that frame)."""
        from ..camera import pose_to_vector

        ctx = self._pose_source.GetMyContextFromRoot(self.context)
        self._pose_source.get_mutable_source_value(ctx).set_value(
            pose_to_vector(X_WC.rotation().matrix(), X_WC.translation())
        )
        self.context.SetTime(float(t))

    def spots_C(self, X_WC: RigidTransform) -> np.ndarray:
        """The true spots p_CS (N x 3) at camera pose X_WC (ServoTermination if a laser misses the plane)."""
        self.set_pose(X_WC, self.context.get_time())
        return self.lasers.GetOutputPort("p_CS").Eval(self.lasers.GetMyContextFromRoot(self.context)).reshape(-1, 3)

    def render(
        self,
        X_WC: RigidTransform,
        t: float = 0.0,
        formed: bool = True,
        occluder_C: np.ndarray | None = None,
        windowed: bool = False,
    ) -> np.ndarray:
        """The frame seen from X_WC at time t: formed, (H, W) uint8 (the sensor's), or the raw (H, W, 4) RGBA rendering.

        ``occluder_C``: put the scenario's occluder (it must have one) at this point of the camera frame.
        ``windowed`` (needs ``look``): the formed frame of the windowed chain, the windows only (0 elsewhere).
        """
        form = self.look_formation if windowed else self.formation
        if form is None:
            raise ValueError("windowed: this FrameRenderer was built without look windows")
        self.set_pose(X_WC, t)
        if occluder_C is not None and not self.scenario.sensing.occluder:
            raise ValueError("occluder_C: the scenario's sensing has no occluder")
        if self.scenario.sensing.occluder:
            p_C = occluder_position_C(self.scenario.sensing, t) if occluder_C is None else occluder_C
            port = self.spot_poses.GetInputPort("occluder_C")
            port.FixValue(self.spot_poses.GetMyMutableContextFromRoot(self.context), np.asarray(p_C, float))
        if formed or windowed:
            img = form.GetOutputPort("image").Eval(form.GetMyContextFromRoot(self.context))
            return np.array(img.data[:, :, 0], copy=True)
        img = self._color.Eval(self._color.get_system().GetMyContextFromRoot(self.context))
        return np.array(img.data, copy=True)
