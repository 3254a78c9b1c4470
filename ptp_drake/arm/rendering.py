"""The rendered camera on the arm: the arm's scene graph and camera frame for ``sensing.diagrams.AddRenderedSensing``."""

from __future__ import annotations

from pydrake.math import RigidTransform

from ..errors import ConfigError
from ..sensing.render import hide_from_camera
from .model import CAMERA_FRAME


def arm_rendering(
    plant, scene_graph, X_WP: RigidTransform, save_frames: int = 0, camera_frame: str = CAMERA_FRAME
) -> dict:
    """AddRenderedSensing arguments on the arm: its scene graph and camera_link frame, the panel at X_WP.

    The arm scene's own panel and laser-cross boxes are hidden from the camera (they stay in the
    illustration): the rendered panel is the sensing one (``panel_gray``, ``panel_size``, 2 m by default:
    the arm's 0.8 m illustration panel does not reach the initial spots, ~0.56 m from its centre under
    a 28 deg tilt at 1.05 m), so that the spot textures match it; the cross boxes sit in front of the
    lens. The robot's links stay visible and can hide a spot.
    """
    if scene_graph is None or plant is None:
        raise ConfigError("sensing: the rendered camera on the arm needs its scene graph (with_scene_graph=True)")
    hide_from_camera(scene_graph, plant.get_source_id(), "panel")
    hide_from_camera(scene_graph, plant.get_source_id(), "laser_cross")
    body = plant.GetFrameByName(camera_frame).body()
    return {
        "scene_graph": scene_graph,
        "camera_frame_id": plant.GetBodyFrameIdOrThrow(body.index()),
        "X_WP": X_WP,
        "save_frames": save_frames,
    }
