"""The servo loop on the 6-DOF arm: kinematic (exact joint-velocity integration) and dynamic (torque control).

Kinematic::

    plane(panel) ─▶ laser_cross ─▶ projection ─▶ features ─▶ controller ─V_C─▶ diff_ik ─qdot─▶ joints (q)
                        ▲                                                         ▲              │
                        └──── X_WC ──── camera_fk ◀──────────── q ─────────────────┴──────────────┘

Dynamic: ``joints`` integrates the reference q_ref; an InverseDynamicsController
makes the discrete MultibodyPlant (1 ms) track (q_ref, qdot_ref); the camera
pose fed to the sensor is the FK of the *measured* plant state.
The sensor blocks are the same LeafSystems as the free camera (systems.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydrake.geometry import Box, SceneGraph
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Integrator, LogVectorOutput, Multiplexer
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

from ..config import Scenario
from ..config.run import RunConfig
from ..control import ServoLaw
from ..diagrams import (
    AddSensorAndController,
    AddServoLoggers,
    SensorModel,
    ServoDiagram,
    initial_camera_pose,
    rendered_log_ports,
)
from ..part_shape import part_shape
from ..surfaces import make_surface
from ..systems import SurfaceSystem
from .model import AddArm, ArmModel, CameraForwardKinematics, DifferentialIK

#: Time step of the discrete MultibodyPlant in the dynamic mode (s).
DYNAMIC_TIME_STEP = 1e-3
#: Inverse-dynamics PD gains (computed torque: natural frequency sqrt(kp) = 40 rad/s, critically damped).
KP, KD = 1600.0, 80.0


@dataclass
class ArmServoDiagram(ServoDiagram):
    """A built arm servo loop: the servo diagram's parts and the arm's (``plant`` is the dynamic mode's
    MultibodyPlant, or the kinematic mode's geometry-only plant, or None)."""

    arm: ArmModel | None = None
    mode: str = "kinematic"
    q0: np.ndarray | None = None
    joints: Any = None
    camera_fk: Any = None
    diff_ik: Any = None
    scene_graph: Any = None
    tracking_loggers: dict = field(default_factory=dict)
    visualizer: Any = None
    meshcat: Any = None


def AddSceneVisuals(plant: MultibodyPlant, arm: ArmModel, scenario: Scenario) -> None:
    """Panel (box under z_P = 0; a curved part's shape, part_shape.py) on the world body and the laser cross
    (boxes at X_CL) on the camera body."""
    sx, sy, sz = arm.config.panel_size
    X_WPanel = arm.X_WP @ RigidTransform([0.0, 0.0, -sz / 2.0])
    surface = make_surface(scenario.surface, arm.X_WP)
    part = part_shape(surface, length=max(sx, sy))
    shape = Box(sx, sy, sz)
    if part is not None:
        shape, X_WPanel = part[0], RigidTransform(RotationMatrix(surface.X_WS0.R), surface.X_WS0.p) @ part[1]
    plant.RegisterVisualGeometry(plant.world_body(), X_WPanel, shape, "panel", np.array([0.85, 0.8, 0.6, 1.0]))
    cam = plant.GetFrameByName(arm.config.camera_frame).body()
    L = scenario.cross.baseline
    X_CL = scenario.cross.X_CL()
    for i, size in enumerate(((2 * L + 0.02, 0.012, 0.012), (0.012, 2 * L + 0.02, 0.012))):
        plant.RegisterVisualGeometry(cam, X_CL, Box(*size), f"laser_cross_{i}", np.array([0.7, 0.1, 0.1, 1.0]))


def arm_initial_configuration(arm: ArmModel, scenario: Scenario) -> np.ndarray:
    """q(0) by IK for X_WC(0) = X_WP X_PC(0) (ConfigError if unreachable or singular)."""
    return arm.solve_ik(arm.X_WP @ initial_camera_pose(scenario), what="initial camera pose")


def _AddKinematicArm(b: DiagramBuilder, arm: ArmModel, scenario: Scenario, joints, with_scene_graph: bool):
    """Kinematic mode: camera FK of the integrated q; optionally a SceneGraph posed from q (Meshcat).

    Returns (camera_fk, plant, scene_graph); plant and scene_graph are None without the scene graph.
    """
    camera_fk = b.AddNamedSystem("camera_fk", CameraForwardKinematics(arm, False))
    b.Connect(joints.get_output_port(), camera_fk.GetInputPort("q"))
    if not with_scene_graph:
        return camera_fk, None, None
    scene_graph = b.AddNamedSystem("scene_graph", SceneGraph())
    plant = MultibodyPlant(0.0)  # geometry source only; its state is not simulated
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    AddArm(plant, arm.config)
    AddSceneVisuals(plant, arm, scenario)
    plant.Finalize()
    to_pose = b.AddNamedSystem("to_geometry_pose", MultibodyPositionToGeometryPose(plant))
    b.Connect(joints.get_output_port(), to_pose.get_input_port())
    b.Connect(to_pose.get_output_port(), scene_graph.get_source_pose_port(plant.get_source_id()))
    return camera_fk, plant, scene_graph


def AddDynamicArmPlant(b: DiagramBuilder, arm: ArmModel, scenario: Scenario, q0: np.ndarray):
    """The dynamic arm's time-stepping MultibodyPlant ("arm_plant", DYNAMIC_TIME_STEP) with its scene visuals,
    finalized, at q0 by default (the simulated arm loop and the LCM cell). Returns (plant, scene graph, instance)."""
    plant, scene_graph = AddMultibodyPlantSceneGraph(b, DYNAMIC_TIME_STEP)
    plant.set_name("arm_plant")
    instance = AddArm(plant, arm.config)
    AddSceneVisuals(plant, arm, scenario)
    plant.Finalize()
    plant.SetDefaultPositions(instance, q0)
    return plant, scene_graph, instance


def _AddDynamicArm(b: DiagramBuilder, arm: ArmModel, scenario: Scenario, joints, diff_ik, q0: np.ndarray):
    """Dynamic mode: a time-stepping MultibodyPlant tracking the integrated (q, qdot) by inverse dynamics.

    Returns (camera_fk, plant, scene_graph, tracking loggers of the reference and the measured state).
    """
    plant, scene_graph, instance = AddDynamicArmPlant(b, arm, scenario, q0)
    camera_fk = b.AddNamedSystem("camera_fk", CameraForwardKinematics(arm, True))
    b.Connect(plant.get_state_output_port(instance), camera_fk.GetInputPort("q"))
    idc = b.AddNamedSystem(
        "joint_control", InverseDynamicsController(arm.plant, np.full(6, KP), np.zeros(6), np.full(6, KD), False)
    )
    mux = b.AddNamedSystem("desired_state", Multiplexer([6, 6]))
    b.Connect(joints.get_output_port(), mux.get_input_port(0))
    b.Connect(diff_ik.GetOutputPort("qdot"), mux.get_input_port(1))
    b.Connect(mux.get_output_port(0), idc.get_input_port_desired_state())
    b.Connect(plant.get_state_output_port(instance), idc.get_input_port_estimated_state())
    b.Connect(idc.get_output_port_control(), plant.get_actuation_input_port(instance))
    tracking = {
        "q_ref": LogVectorOutput(joints.get_output_port(), b, DYNAMIC_TIME_STEP),
        "x": LogVectorOutput(plant.get_state_output_port(instance), b, DYNAMIC_TIME_STEP),
    }
    return camera_fk, plant, scene_graph, tracking


def _AddArmMeshcat(b: DiagramBuilder, scenario: Scenario, scene_graph, meshcat, camera_fk, lasers):
    """MeshcatVisualizer of the arm and panel with the laser rays and spots (None without ``meshcat``)."""
    if meshcat is None:
        return None
    from ..meshcat_viz import AddServoMeshcat

    period = scenario.period if scenario.period > 0 else 0.04
    return AddServoMeshcat(
        b, scene_graph, meshcat, camera_fk.GetOutputPort("X_WC"), lasers.GetOutputPort("p_CS"), lasers, period
    )


def BuildArmServo(
    run: RunConfig,
    sensor: SensorModel,
    servo_law: ServoLaw,
    *,
    log: bool = True,
    with_noise: bool = True,
    with_scene_graph: bool = True,
    meshcat=None,
    q0=None,
) -> ArmServoDiagram:
    """The closed loop on the arm of ``run.arm`` (``run`` validated: servo.MakeServoDiagram is the entry point).

    ``run.arm_mode``: ``kinematic`` (continuous q, converts to AutoDiffXd without the scene graph) or ``dynamic``
    (discrete MultibodyPlant at 1 ms, inverse-dynamics control). ``log``: the loggers at the run's log period.
    ``with_scene_graph``: kinematic mode: add a SceneGraph fed by the FK of q (needed for Meshcat and rendering;
    leave it out to Linearize: MultibodyPositionToGeometryPose is float-only). ``meshcat``: a pydrake Meshcat:
    adds MeshcatVisualizer and the laser rays/spots. ``q0``: initial joint angles (default: IK of the scenario's
    initial camera pose). ``run.sensing == "rendered"``: the arm's scene graph renders the panel, the spots and
    the robot's links, which can hide a spot.
    """
    scenario, mode, sensing = run.scenario, run.arm_mode, run.sensing
    log_period = run.resolved_log_period() if log else None
    arm = ArmModel(run.arm)
    q0 = arm_initial_configuration(arm, scenario) if q0 is None else np.asarray(q0, float)
    lookahead = arm.config.lookahead or (scenario.period if scenario.period > 0 else 1e-3)

    b = DiagramBuilder()
    plane = b.AddNamedSystem("plane", SurfaceSystem(make_surface(scenario.surface, arm.X_WP)))  # posed on the panel
    joints = b.AddNamedSystem("joints", Integrator(q0))  # q: continuous state, exact joint-velocity integration
    diff_ik = b.AddNamedSystem("diff_ik", DifferentialIK(arm, arm.config.limits, lookahead, arm.config.on_limit))
    if mode == "kinematic":
        camera_fk, plant, scene_graph = _AddKinematicArm(
            b, arm, scenario, joints, with_scene_graph or meshcat is not None
        )
        tracking, q_port = {}, joints.get_output_port()
    else:
        camera_fk, plant, scene_graph, tracking = _AddDynamicArm(b, arm, scenario, joints, diff_ik, q0)
        q_port = plant.get_state_output_port()  # the measured (q, v)
    b.Connect(joints.get_output_port(), diff_ik.GetInputPort("q"))
    b.Connect(diff_ik.GetOutputPort("qdot"), joints.get_input_port())
    rendered = None
    if sensing == "rendered":
        from .rendering import arm_rendering

        rendered = arm_rendering(plant, scene_graph, arm.X_WP, run.save_frames, arm.config.camera_frame)
    parts = AddSensorAndController(
        b, scenario, sensor, servo_law, camera_fk.GetOutputPort("X_WC"), plane, with_noise,
        sensing=sensing, rendered=rendered,
    )  # fmt: skip
    lasers, camera, extractor, controller = (parts[k] for k in ("laser_cross", "projection", "features", "controller"))
    b.Connect(parts["V_C"], diff_ik.GetInputPort("V_C"))

    visualizer = _AddArmMeshcat(b, scenario, scene_graph, meshcat, camera_fk, lasers)
    loggers, held = AddServoLoggers(
        b,
        scenario,
        log_period,
        {
            "e": extractor.GetOutputPort("e"),
            "v": parts["V_C"],
            "X_WC": camera_fk.GetOutputPort("X_WC"),
            "pixels": parts["pixels_port"] if sensing == "rendered" else camera.GetOutputPort("pixels"),
            "q": q_port,
            **rendered_log_ports(parts),
        },
        feedthrough_twist=False,
    )
    if log_period is not None:
        tracking["limit_active"] = LogVectorOutput(diff_ik.GetOutputPort("limit_active"), b, log_period)
    diagram = b.Build()
    diagram.set_name(f"ptp_servo_arm_{mode}")
    return ArmServoDiagram(
        diagram, sensor, servo_law, plant, extractor, controller, loggers, held_logs=held, parts=parts, run=run,
        arm=arm, mode=mode, q0=q0, joints=joints, camera_fk=camera_fk, diff_ik=diff_ik, scene_graph=scene_graph,
        tracking_loggers=tracking, visualizer=visualizer, meshcat=meshcat,
    )  # fmt: skip
