"""The two halves of the arm loop over LCM: the servo (images and statuses in, commands out) and the cell.

Servo (:func:`BuildLcmServo`), the sensing-to-command half of the rendered arm loop (arm/diagrams.py) with the
same blocks::

    PTP_CAMERA_IMAGES ─▶ image_subscriber ─▶ image_decoder ─▶ spot_sensor ─pixels─▶ features ─▶ controller ─V_C─┐
    PTP_ARM_STATUS ─▶ status_subscriber ─▶ status_decoder ─q─────────────────────────────────────────▶ diff_ik ◀─┘
                                                        └─q, utime─▶ joint_command ◀─qdot─┘ ─▶ command_publisher
                                                                                               ─▶ PTP_ARM_COMMAND

Cell (:func:`BuildLcmCell`), the other half: the commanded positions (Drake's IiwaCommandReceiver) held at
the status period (kinematic) or tracked by the 1 ms MultibodyPlant's inverse dynamics (dynamic), the arm's
camera forward kinematics, the panel, the lasers, the rendered and formed frame, and the status and image
publishers (Drake's IiwaStatusSender)::

    PTP_ARM_COMMAND ─▶ command_subscriber ─▶ command_receiver ─▶ joints ─q─▶ camera_fk ─▶ laser_cross ─▶ scene
    ─▶ formation ─▶ image_encoder ─▶ PTP_CAMERA_IMAGES;   q ─▶ status_sender ─▶ PTP_ARM_STATUS
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from drake import lcmt_iiwa_command, lcmt_iiwa_status, lcmt_image_array
from pydrake.manipulation import IiwaCommandReceiver, IiwaControlMode, IiwaStatusSender
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import DiagramBuilder, TriggerType
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import (
    ConstantVectorSource,
    Demultiplexer,
    DiscreteDerivative,
    Multiplexer,
    ZeroOrderHold,
)

from ..arm.diagrams import (
    KD,
    KP,
    AddDynamicArmPlant,
    _AddKinematicArm,
    arm_initial_configuration,
)
from ..arm.model import ArmModel, CameraForwardKinematics, DifferentialIK
from ..arm.rendering import arm_rendering
from ..config.run import RunConfig
from ..control import ServoLaw
from ..diagrams import SensorModel, check_rendered_surface, laser_cross_system, make_sensor_model
from ..sensing.formation import ImageFormation, WindowFormation
from ..sensing.look import WindowedCamera, look_windows
from ..sensing.loop import SpotSensor
from ..sensing.render import AddSpotScene
from ..sensor import sensor_of_run
from ..surfaces import make_surface
from ..systems import FeatureExtractor, ServoController, SurfaceSystem
from .messages import channel_names
from .systems import ImageDecoder, ImageEncoder, JointCommand, StatusDecoder

#: Status period of the simulated cell (s): 200 Hz, within the interface's 100-500 Hz.
CELL_STATUS_PERIOD = 0.005


@dataclass
class LcmServo:
    """The servo half: its diagram and the blocks the event loop drives (hardware/loop.py)."""

    diagram: Any
    sensor: SensorModel
    law: ServoLaw
    arm: ArmModel
    status_subscriber: Any
    image_subscriber: Any
    status_decoder: Any
    image_decoder: Any
    command_publisher: Any
    joint_command: Any
    spot_sensor: Any
    features: Any
    controller: Any
    channels: dict


def BuildLcmServo(run: RunConfig, lcm, *, suffix: str = "", max_dt: float = 0.05) -> LcmServo:
    """The servo half of ``run`` (validated here) on ``lcm`` (a DrakeLcm); ``max_dt``: the largest status step.

    The sensor model, s*, the law, the spot sensor (with the look windows of the rendered loop), the features,
    the controller (feedthrough: the twist of the latest frame) and the limit-aware differential IK are those of
    ``MakeServoDiagram`` on the arm; the arm model (URDF, limits) is ``run.arm``.
    """
    run.validate()
    scenario = run.scenario
    sensor = make_sensor_model(scenario, run.features, sensor_of_run(run), run.desired)
    law = ServoLaw(sensor.features, sensor.ctx, run.law, scenario.gain)
    arm = ArmModel(run.arm)
    ch = channel_names(suffix)
    w, h = scenario.intrinsics.width, scenario.intrinsics.height
    b = DiagramBuilder()
    status_sub = b.AddNamedSystem("status_subscriber", LcmSubscriberSystem.Make(ch["status"], lcmt_iiwa_status, lcm))
    image_sub = b.AddNamedSystem("image_subscriber", LcmSubscriberSystem.Make(ch["images"], lcmt_image_array, lcm))
    status = b.AddNamedSystem("status_decoder", StatusDecoder(6))
    images = b.AddNamedSystem("image_decoder", ImageDecoder(w, h))
    b.Connect(status_sub.get_output_port(), status.get_input_port())
    b.Connect(image_sub.get_output_port(), images.get_input_port())
    model = sensor.epipolar()
    look = look_windows(model, scenario.sensing, scenario.intrinsics)
    spots = b.AddNamedSystem(
        "spot_sensor",
        SpotSensor(scenario, model, sensor.x_star_pixels, scenario.period, None if look.full else look.mask()),
    )
    b.Connect(images.GetOutputPort("image"), spots.GetInputPort("image"))
    extractor = b.AddNamedSystem(
        "features", FeatureExtractor(sensor.features, sensor.ctx, sensor.intrinsics, sensor.s_star)
    )
    controller = b.AddNamedSystem("controller", ServoController(law, 0.0))
    b.Connect(spots.GetOutputPort("pixels"), extractor.GetInputPort("pixels"))
    for name in ("x", "s", "e"):
        b.Connect(extractor.GetOutputPort(name), controller.GetInputPort(name))
    lookahead = arm.config.lookahead or scenario.period
    diff_ik = b.AddNamedSystem("diff_ik", DifferentialIK(arm, arm.config.limits, lookahead, arm.config.on_limit))
    b.Connect(controller.GetOutputPort("V_C"), diff_ik.GetInputPort("V_C"))
    b.Connect(status.GetOutputPort("q"), diff_ik.GetInputPort("q"))
    command = b.AddNamedSystem(
        "joint_command", JointCommand(arm.q_lower, arm.q_upper, arm.v_max, max_dt, scenario.cross.n_lasers)
    )
    for src, port in ((status, "q"), (diff_ik, "qdot"), (status, "utime"), (spots, "valid")):
        b.Connect(src.GetOutputPort(port), command.GetInputPort(port))
    publisher = b.AddNamedSystem(
        "command_publisher",
        LcmPublisherSystem.Make(ch["command"], lcmt_iiwa_command, lcm, publish_triggers={TriggerType.kForced}),
    )
    b.Connect(command.GetOutputPort("command"), publisher.get_input_port())
    diagram = b.Build()
    diagram.set_name("ptp_lcm_servo")
    return LcmServo(
        diagram,
        sensor,
        law,
        arm,
        status_sub,
        image_sub,
        status,
        images,
        publisher,
        command,
        spots,
        extractor,
        controller,
        ch,
    )


@dataclass
class LcmCell:
    """The simulated cell: its diagram, the arm, q(0) and the systems a caller reads (camera_fk, joints)."""

    diagram: Any
    arm: ArmModel
    q0: np.ndarray
    camera_fk: Any
    joints: Any
    channels: dict
    status_period: float


def _AddKinematicJoints(b: DiagramBuilder, arm: ArmModel, scenario, commanded, q0: np.ndarray, period: float):
    """Kinematic cell: q = the commanded position sampled at the status period (a ZeroOrderHold starting at q0).

    Returns (q port, camera_fk, joints, plant, scene graph)."""
    joints = b.AddNamedSystem("joints", ZeroOrderHold(period, 6))
    joints.set_name("joints")
    b.Connect(commanded, joints.get_input_port())
    camera_fk, plant, scene_graph = _AddKinematicArm(b, arm, scenario, joints, True)
    return joints.get_output_port(), camera_fk, joints, plant, scene_graph


def _AddDynamicJoints(b: DiagramBuilder, arm: ArmModel, scenario, commanded, q0: np.ndarray, period: float):
    """Dynamic cell: a 1 ms MultibodyPlant tracking (q_cmd, its discrete derivative at the status period) by
    inverse dynamics (the gains of the dynamic arm loop); the status reports q sampled at the status period.

    Returns (q port, camera_fk, the status's sample of q, plant, scene graph)."""
    plant, scene_graph, instance = AddDynamicArmPlant(b, arm, scenario, q0)
    rate = b.AddNamedSystem("commanded_rate", DiscreteDerivative(6, period, suppress_initial_transient=True))
    b.Connect(commanded, rate.get_input_port())
    mux = b.AddNamedSystem("desired_state", Multiplexer([6, 6]))
    b.Connect(commanded, mux.get_input_port(0))
    b.Connect(rate.get_output_port(), mux.get_input_port(1))
    idc = b.AddNamedSystem(
        "joint_control", InverseDynamicsController(arm.plant, np.full(6, KP), np.zeros(6), np.full(6, KD), False)
    )
    b.Connect(mux.get_output_port(0), idc.get_input_port_desired_state())
    b.Connect(plant.get_state_output_port(instance), idc.get_input_port_estimated_state())
    b.Connect(idc.get_output_port_control(), plant.get_actuation_input_port(instance))
    camera_fk = b.AddNamedSystem("camera_fk", CameraForwardKinematics(arm, True))
    b.Connect(plant.get_state_output_port(instance), camera_fk.GetInputPort("q"))
    split = b.AddNamedSystem("state_split", Demultiplexer([6, 6]))
    b.Connect(plant.get_state_output_port(instance), split.get_input_port())
    sample = b.AddNamedSystem("position_sample", ZeroOrderHold(period, 6))  # the status's sample of q
    b.Connect(split.get_output_port(0), sample.get_input_port())
    return sample.get_output_port(), camera_fk, sample, plant, scene_graph


def BuildLcmCell(
    run: RunConfig, lcm, *, suffix: str = "", status_period: float = CELL_STATUS_PERIOD, compression: str = "none"
) -> LcmCell:
    """The simulated cell of ``run`` (plant arm, rendered sensing; ``run.arm_mode`` kinematic or dynamic) on
    ``lcm``: statuses every ``status_period``, frames every ``scenario.period``, commands received through the
    diagram's LcmInterfaceSystem. Before the first command the arm holds q(0) (IK of the initial camera pose)."""
    run.validate()
    scenario = run.scenario
    arm = ArmModel(run.arm)
    q0 = arm_initial_configuration(arm, scenario)
    ch = channel_names(suffix)
    b = DiagramBuilder()
    b.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))
    command_sub = b.AddNamedSystem(
        "command_subscriber", LcmSubscriberSystem.Make(ch["command"], lcmt_iiwa_command, lcm, use_cpp_serializer=True)
    )
    receiver = b.AddNamedSystem("command_receiver", IiwaCommandReceiver(6, IiwaControlMode.kPositionOnly))
    b.Connect(command_sub.get_output_port(), receiver.GetInputPort("lcmt_iiwa_command"))
    add = _AddKinematicJoints if run.arm_mode == "kinematic" else _AddDynamicJoints
    q_port, camera_fk, joints, plant, scene_graph = add(
        b, arm, scenario, receiver.GetOutputPort("position"), q0, status_period
    )
    b.Connect(q_port, receiver.GetInputPort("position_measured"))
    _AddCellCamera(b, run, arm, camera_fk, plant, scene_graph, lcm, ch["images"], compression)
    sender = b.AddNamedSystem("status_sender", IiwaStatusSender(6))
    b.Connect(q_port, sender.GetInputPort("position_measured"))
    b.Connect(receiver.GetOutputPort("position"), sender.GetInputPort("position_commanded"))
    zeros = b.AddNamedSystem("zero_torque", ConstantVectorSource(np.zeros(6)))
    b.Connect(zeros.get_output_port(), sender.GetInputPort("torque_commanded"))
    status_pub = b.AddNamedSystem(
        "status_publisher",
        LcmPublisherSystem.Make(
            ch["status"], lcmt_iiwa_status, lcm, publish_period=status_period, use_cpp_serializer=True
        ),
    )
    b.Connect(sender.get_output_port(), status_pub.get_input_port())
    diagram = b.Build()
    diagram.set_name(f"ptp_lcm_cell_{run.arm_mode}")
    return LcmCell(diagram, arm, q0, camera_fk, joints, ch, status_period)


def _AddCellCamera(b: DiagramBuilder, run: RunConfig, arm: ArmModel, camera_fk, plant, scene_graph, lcm, channel,
                   compression: str) -> None:  # fmt: skip
    """Panel, lasers, the rendered scene (the arm's links hide spots), the formed frame and its publisher."""
    scenario = run.scenario
    plane = b.AddNamedSystem("plane", SurfaceSystem(make_surface(scenario.surface, arm.X_WP)))
    check_rendered_surface(plane.surface)
    lasers = b.AddNamedSystem("laser_cross", laser_cross_system(scenario.cross, plane.surface))
    b.Connect(camera_fk.GetOutputPort("X_WC"), lasers.GetInputPort("X_WC"))
    b.Connect(plane.GetOutputPort("X_WS"), lasers.GetInputPort("X_WS"))
    rendered = arm_rendering(plant, scene_graph, arm.X_WP, camera_frame=arm.config.camera_frame)
    scene = AddSpotScene(
        b, scenario, camera_fk.GetOutputPort("X_WC"), lasers.GetOutputPort("p_CS"), rendered["scene_graph"],
        rendered["camera_frame_id"], arm.X_WP,
    )  # fmt: skip
    formation = _AddFormation(b, run, scene)
    w, h = scenario.intrinsics.width, scenario.intrinsics.height
    encoder = b.AddNamedSystem("image_encoder", ImageEncoder(w, h, compression))
    b.Connect(formation, encoder.get_input_port())
    publisher = b.AddNamedSystem(
        "image_publisher",
        LcmPublisherSystem.Make(channel, lcmt_image_array, lcm, publish_period=scenario.period),
    )
    b.Connect(encoder.get_output_port(), publisher.get_input_port())


def _AddFormation(b: DiagramBuilder, run: RunConfig, scene: dict):
    """The formed frame's port: as the rendered loop forms it (sensing/diagrams.py), the windows around the
    epipolar segments of the run's sensor model rendered and formed (black elsewhere), or the whole frame
    (``sensing.look_region`` full). Returns the ``image`` output port (ImageGrey8U)."""
    scenario = run.scenario
    model = make_sensor_model(scenario, run.features, sensor_of_run(run), run.desired).epipolar()
    look = look_windows(model, scenario.sensing, scenario.intrinsics)
    if look.full:
        formation = b.AddNamedSystem("formation", ImageFormation(scenario))
        b.Connect(scene["camera"].color_image_output_port(), formation.GetInputPort("rendered"))
        return formation.GetOutputPort("image")
    camera = b.AddNamedSystem("look_camera", WindowedCamera(scenario.intrinsics, look, scene["camera_frame_id"]))
    b.Connect(scene["scene_graph"].get_query_output_port(), camera.GetInputPort("query_object"))
    formation = b.AddNamedSystem("formation", WindowFormation(scenario, look))
    b.Connect(camera.GetOutputPort("windows"), formation.GetInputPort("windows"))
    return formation.GetOutputPort("image")
