"""AddRenderedSensing: renderer -> image formation -> detector/identification in front of the feature extractor.

Used by ``diagrams.AddSensorAndController`` (free camera) and ``arm.diagrams.MakeArmServoDiagram`` when
``sensing="rendered"`` (the arm's scene graph and camera frame come from ``arm.rendering.arm_rendering``)::

    X_WC, p_CS ─▶ spot_poses ─▶ scene_graph ─▶ look_camera ─▶ formation ─▶ spot_sensor ─pixels─▶ features
                                (+ the arm's links)                               (+ frame_recorder)

``look_camera`` (look.WindowedCamera) renders the windows around the epipolar segments where the detector
looks (``sensing.look_region``, look.py), or the whole image; ``rgbd_camera`` (the whole frame) stays in the
diagram, rendered only when its port is evaluated. Through a lens both render the pinhole and are remapped
(lens.py: ``lens`` after ``rgbd_camera``, ``look_lens`` after ``look_camera``).

The loop is for simulation only: the renderer is float-only and has no derivatives (Linearize the
analytic loop instead).
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder

from .formation import ImageFormation, WindowFormation
from .identify import EpipolarModel
from .lens import add_windowed_camera
from .look import look_windows
from .loop import FrameRecorder, SpotSensor, frame_indices
from .render import AddSpotScene


def AddRenderedSensing(
    builder: DiagramBuilder,
    scenario,
    initial_pixels: np.ndarray,
    X_WC_port,
    p_CS_port,
    model: EpipolarModel,
    scene_graph=None,
    camera_frame_id=None,
    X_WP: RigidTransform | None = None,
    panel_size=None,
    with_noise: bool = True,
    save_frames: int = 0,
) -> dict:
    """The rendered sensor chain; returns its systems by name and ``pixels``, the port to feed the features.

    Args:
        scenario: validated scenario (its SensingConfig, true intrinsics for the camera, seed, period).
        initial_pixels: pixels (2N for the model's N lasers) held before the first good frame: the desired image
            (zero twist).
        X_WC_port, p_CS_port: camera pose and spots in the camera frame (LaserCrossSystem ``p_CS``).
        model: the identification's sensor model (diagrams.SensorModel.epipolar: the estimated sensor).
        scene_graph, camera_frame_id, X_WP: as render.AddSpotScene (the arm passes its scene graph,
            camera_link frame and panel pose).
        panel_size: override of ``sensing.panel_size`` (the arm's panel).
        with_noise: the image noise (off for noise-free comparisons).
        save_frames: keep that many frames, evenly spread over the scenario duration, in ``frame_recorder``.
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
    intrinsics = scenario.intrinsics
    look = look_windows(model, scenario.sensing, intrinsics)
    extra = {"look": look}
    if look.full:
        formation = builder.AddNamedSystem("formation", ImageFormation(scenario, with_noise))
        builder.Connect(scene["color_image"], formation.GetInputPort("rendered"))
    else:
        camera, windows = add_windowed_camera(builder, intrinsics, look, scene)
        formation = builder.AddNamedSystem("formation", WindowFormation(scenario, look, with_noise))
        builder.Connect(windows, formation.GetInputPort("windows"))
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
        rec = builder.AddNamedSystem("frame_recorder", FrameRecorder(scenario, period, keep, model.n_lasers))
        builder.Connect(formation.GetOutputPort("image"), rec.GetInputPort("image"))
        builder.Connect(sensor.GetOutputPort("detection"), rec.GetInputPort("detection"))
        parts["frame_recorder"] = rec
    return parts
