"""Drake Meshcat views of the arm loop: MeshcatVisualizer (arm, camera, cross, panel) plus laser rays and spots.

``AddServoMeshcat`` wires the visualizers; ``save_recording`` writes the
recorded animation as one self-contained HTML file (``meshcat.StaticHtml()``).
Meshcat serves on a free localhost port, which also works headless.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from pydrake.geometry import Cylinder, Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Rgba, Role, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from .errors import ServoTermination
from .systems import vector_to_pose

RAY_RGBA = Rgba(1.0, 0.1, 0.1, 0.8)
SPOT_RGBA = Rgba(1.0, 0.9, 0.0, 1.0)


def StartMeshcat(quiet: bool = False) -> Meshcat:
    """A Meshcat server on a free localhost port (no browser needed); ``quiet``: no "listening" log line."""
    if not quiet:
        return Meshcat()
    log = logging.getLogger("drake")
    level = log.level
    log.setLevel(logging.WARNING)
    try:
        return Meshcat()
    finally:
        log.setLevel(level)


class LaserRayVisualizer(LeafSystem):
    """Draws the N laser rays (origin -> spot) and spots in meshcat every ``period`` (N = len(p_CO), 4 for the cross).

    Inputs ``X_WC`` (12) and ``p_CS`` (3N). When the meshcat is recording the
    transforms are also written into the animation at the simulation time.
    """

    def __init__(self, meshcat: Meshcat, p_CO: np.ndarray, period: float = 0.04, prefix: str = "/lasers"):
        super().__init__()
        self.meshcat, self.p_CO, self.prefix = meshcat, np.asarray(p_CO, float), prefix
        self.recording = False
        self.n_lasers = len(self.p_CO.reshape(-1, 3))
        self.DeclareVectorInputPort("X_WC", 12)
        self.DeclareVectorInputPort("p_CS", 3 * self.n_lasers)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)
        for i in range(self.n_lasers):
            meshcat.SetObject(f"{prefix}/ray{i + 1}/beam", Cylinder(0.002, 1.0), RAY_RGBA)
            meshcat.SetObject(f"{prefix}/spot{i + 1}", Sphere(0.008), SPOT_RGBA)

    def _publish(self, context):
        try:
            R_WC, p_WC = vector_to_pose(self.get_input_port(0).Eval(context))
            p_CS = self.get_input_port(1).Eval(context).reshape(-1, 3)
        except ServoTermination:  # a laser misses the plane: keep the last frame
            return
        t = context.get_time() if self.recording else None
        for i in range(self.n_lasers):
            o, s = p_WC + R_WC @ self.p_CO[i], p_WC + R_WC @ p_CS[i]
            d = s - o
            length = float(np.linalg.norm(d))
            R = RotationMatrix.MakeFromOneVector(d / max(length, 1e-12), 2)
            self.meshcat.SetTransform(f"{self.prefix}/ray{i + 1}", RigidTransform(R, (o + s) / 2), t)
            self.meshcat.SetProperty(f"{self.prefix}/ray{i + 1}/beam", "scale", [1.0, 1.0, length], t)
            self.meshcat.SetTransform(f"{self.prefix}/spot{i + 1}", RigidTransform(s), t)


class ServoMeshcat:
    """The visualizers of one diagram; start/stop recording on both together."""

    def __init__(self, visualizer: MeshcatVisualizer, rays: LaserRayVisualizer, meshcat: Meshcat):
        self.visualizer, self.rays, self.meshcat = visualizer, rays, meshcat

    def start_recording(self) -> None:
        """Record the arm and the laser rays together (replayed by the saved HTML)."""
        self.visualizer.StartRecording(set_transforms_while_recording=True)
        self.rays.recording = True

    def save_recording(self, path: Path) -> Path:
        """Stop, publish the animation and write meshcat.StaticHtml() to ``path``."""
        self.visualizer.StopRecording()
        self.visualizer.PublishRecording()
        self.rays.recording = False
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.meshcat.StaticHtml())
        return path


def AddServoMeshcat(
    builder, scene_graph, meshcat: Meshcat, X_WC_port, p_CS_port, lasers, period: float = 0.04
) -> ServoMeshcat:
    """MeshcatVisualizer of the scene graph (illustration role) and the laser rays/spots."""
    params = MeshcatVisualizerParams()
    params.role = Role.kIllustration
    params.publish_period = period
    vis = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
    rays = builder.AddNamedSystem("laser_rays_meshcat", LaserRayVisualizer(meshcat, lasers.p_CO, period))
    builder.Connect(X_WC_port, rays.get_input_port(0))
    builder.Connect(p_CS_port, rays.get_input_port(1))
    return ServoMeshcat(vis, rays, meshcat)
