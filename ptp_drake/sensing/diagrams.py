"""AddRenderedSensing: renderer -> image formation -> detector/identification in front of the feature extractor.

Used by ``diagrams.AddSensorAndController`` (free camera) and ``arm.diagrams.MakeArmServoDiagram`` when
``sensing="rendered"``::

    X_WC, p_CS ─▶ spot_poses ─▶ scene_graph ─▶ look_camera ─▶ formation ─▶ spot_sensor ─pixels─▶ features
                                (+ the arm's links)                               (+ frame_recorder)

``look_camera`` (look.WindowedCamera) renders the windows around the epipolar segments where the detector
looks (``sensing.look_region``, look.py), or the whole image; ``rgbd_camera`` (the whole frame) stays in the
diagram, rendered only when its port is evaluated.

The loop is for simulation only: the renderer is float-only and has no derivatives (Linearize the
analytic loop instead).
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder

from .formation import ImageFormation, WindowFormation
from .identify import EpipolarModel
from .look import WindowedCamera, look_windows
from .loop import FrameRecorder, SpotSensor, frame_indices
from .render import AddSpotScene


def AddRenderedSensing(
    builder: DiagramBuilder,
    scenario,
    initial_pixels: np.ndarray,
    X_WC_port,
    p_CS_port,
    scene_graph=None,
    camera_frame_id=None,
    X_WP: RigidTransform | None = None,
    panel_size=None,
    with_noise: bool = True,
    save_frames: int = 0,
    model: EpipolarModel | None = None,
) -> dict:
    """The rendered sensor chain; returns its systems by name and ``pixels``, the port to feed the features.

    Args:
        scenario: validated scenario (its SensingConfig, true intrinsics for the camera, seed, period).
        initial_pixels: pixels (8) held before the first good frame: the desired image (zero twist).
        X_WC_port, p_CS_port: camera pose and spots in the camera frame (LaserCrossSystem ``p_CS``).
        scene_graph, camera_frame_id, X_WP: as render.AddSpotScene (the arm passes its scene graph,
            camera_link frame and panel pose).
        panel_size: override of ``sensing.panel_size`` (the arm's panel).
        with_noise: the image noise (off for noise-free comparisons).
        save_frames: keep that many frames, evenly spread over the scenario duration, in ``frame_recorder``.
        model: the identification's sensor model (default EpipolarModel.from_scenario).
    Returns:
        ``scene_graph``, ``spot_poses``, ``rgbd_camera``, ``formation``, ``spot_sensor``, ``pixels`` (output
        port), ``valid`` (output port), ``look`` (look.LookWindows), with windows ``look_camera`` and, with
        save_frames, ``frame_recorder``.
    """
    period = scenario.period if scenario.period > 0 else 0.04
    sc = scenario
    if panel_size is not None:
        import copy

        sc = copy.deepcopy(scenario)
        sc.sensing.panel_size = list(panel_size)
        sc.sensing.panel_center = [0.0, 0.0]
    scene = AddSpotScene(builder, sc, X_WC_port, p_CS_port, scene_graph, camera_frame_id, X_WP)
    model = model or EpipolarModel.from_scenario(scenario)
    intrinsics = scenario.intrinsics
    look = look_windows(model, scenario.sensing, intrinsics)
    extra = {"look": look}
    if look.full:
        formation = builder.AddNamedSystem("formation", ImageFormation(scenario, with_noise))
        builder.Connect(scene["camera"].color_image_output_port(), formation.GetInputPort("rendered"))
    else:
        camera = builder.AddNamedSystem("look_camera", WindowedCamera(intrinsics, look, scene["camera_frame_id"]))
        builder.Connect(scene["scene_graph"].get_query_output_port(), camera.GetInputPort("query_object"))
        formation = builder.AddNamedSystem("formation", WindowFormation(scenario, look, with_noise))
        builder.Connect(camera.GetOutputPort("windows"), formation.GetInputPort("windows"))
        extra["look_camera"] = camera
    mask = None if look.full else look.mask()
    sensor = builder.AddNamedSystem("spot_sensor", SpotSensor(scenario, model, initial_pixels, period, mask))
    builder.Connect(formation.GetOutputPort("image"), sensor.GetInputPort("image"))
    parts = {
        **extra,
        "scene_graph": scene["scene_graph"],
        "spot_poses": scene["spot_poses"],
        "rgbd_camera": scene["camera"],
        "formation": formation,
        "spot_sensor": sensor,
        "pixels": sensor.GetOutputPort("pixels"),
        "valid": sensor.GetOutputPort("valid"),
    }
    if save_frames > 0:
        keep = frame_indices(save_frames, scenario.duration, period)
        rec = builder.AddNamedSystem("frame_recorder", FrameRecorder(scenario, period, keep))
        builder.Connect(formation.GetOutputPort("image"), rec.GetInputPort("image"))
        builder.Connect(sensor.GetOutputPort("detection"), rec.GetInputPort("detection"))
        parts["frame_recorder"] = rec
    return parts


def arm_rendering(plant, scene_graph, X_WP: RigidTransform, save_frames: int = 0) -> dict:
    """AddRenderedSensing arguments on the arm: its scene graph and camera_link frame, the panel at X_WP.

    The arm scene's own panel and laser-cross boxes are hidden from the camera (they stay in the
    illustration): the rendered panel is the sensing one (``panel_gray``, ``panel_size``, 2 m by default:
    the arm's 0.8 m illustration panel does not reach the initial spots, ~0.56 m from its centre under
    a 28 deg tilt at 1.05 m), so that the spot textures match it; the cross boxes sit in front of the
    lens. The robot's links stay visible and can hide a spot.
    """
    from ..arm.model import CAMERA_FRAME
    from ..errors import ConfigError
    from .render import hide_from_camera

    if scene_graph is None or plant is None:
        raise ConfigError("sensing: the rendered camera on the arm needs its scene graph (with_scene_graph=True)")
    hide_from_camera(scene_graph, plant.get_source_id(), "panel")
    hide_from_camera(scene_graph, plant.get_source_id(), "laser_cross")
    body = plant.GetBodyByName(CAMERA_FRAME)
    return {
        "scene_graph": scene_graph,
        "camera_frame_id": plant.GetBodyFrameIdOrThrow(body.index()),
        "X_WP": X_WP,
        "save_frames": save_frames,
    }
