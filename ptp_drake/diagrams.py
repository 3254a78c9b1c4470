"""Diagram builders: assemble the servo loop from the LeafSystems."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from pydrake.common import RandomDistribution
from pydrake.math import RollPitchYaw
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, RandomSource, ZeroOrderHold

from .choices import DESIRED, SENSING, check_choice
from .config import Intrinsics, LaserCross, Scenario
from .config.run import RunConfig
from .control import ServoLaw
from .errors import ConfigError, ServoTermination
from .features import FeatureContext, FeatureSet, as_feature_set
from .features.base import is_paper_cross
from .geometry import intersect_plane
from .poses import initial_camera_pose
from .sensor import Sensor
from .surfaces import Pose, Surface, make_surface
from .systems import (
    CameraProjection,
    DiscreteFreeCameraPlant,
    FeatureExtractor,
    FreeCameraPlant,
    LaserCrossSystem,
    ServoController,
    SurfaceSystem,
    check_in_image,
    normalize,
    pose_to_vector,
    project,
)
from .validation import check_number

if TYPE_CHECKING:
    from .sensing.identify import EpipolarModel

#: Camera model of a sampled free-camera loop when ``discrete_camera`` is None (MakeFreeCameraServoDiagram,
#: simulate): True = DiscreteFreeCameraPlant, the exact zero-order-hold motion (and 1.3-1.6x faster);
#: False = the mixed diagram (continuous camera + discrete controller), which agrees with it to its
#: integrator error (~1e-8 relative at the default accuracy, docs/sampled.md).
DISCRETE_CAMERA_DEFAULT = True


@dataclass
class SensorModel:
    """Everything the sensor side needs: cross geometry, features, s* and the estimated sensor.

    ``p_CO``, ``u_C`` are the actual (world) lasers; the estimated sensor the extractor side uses (a Sensor: the
    paper's ideal model, Sensor.ideal, when none is given) is held once, by the features' context ``ctx.sensor``:
    :attr:`estimate` and the :attr:`intrinsics` the extractor normalizes with come from it, and so does the
    detector's identification (:meth:`epipolar`) in a rendered loop.
    """

    scenario: Scenario
    features: FeatureSet
    ctx: FeatureContext
    s_star: np.ndarray
    p_CO: np.ndarray
    u_C: np.ndarray
    x_star_pixels: np.ndarray
    desired: str = "image"

    @property
    def estimate(self) -> Sensor:
        """The estimated sensor (``ctx.sensor``)."""
        return self.ctx.sensor

    @property
    def intrinsics(self) -> Intrinsics:
        """The estimated intrinsics the feature extractor normalizes with (the estimate's)."""
        return self.estimate.intrinsics

    def epipolar(self) -> EpipolarModel:
        """The identification's model: the estimate with the scenario's depth range (what a rendered loop's
        detector identifies the spots with)."""
        from .sensing.identify import EpipolarModel

        z = self.scenario.sensing.depth_range
        return EpipolarModel(self.estimate, (float(z[0]), float(z[1])))


def make_sensor_model(
    scenario: Scenario, features: str | FeatureSet, model: Sensor | None = None, desired: str = "image"
) -> SensorModel:
    """Desired image and s*: measured with the actual sensor at the desired pose (Section 4.1, ``desired="image"``)
    or predicted by the sensor model alone (``desired="model"``; ``model`` None: the scenario's nominal cross).

    ``model`` None with ``desired="image"``: the paper's ideal model (Sensor.ideal). The feature extractor
    normalizes with the model's intrinsics, the ideal model of the interaction matrices takes its baseline, and,
    when its lines are known, the plane is triangulated from them (FeatureContext.sensor).
    """
    check_choice(desired, DESIRED, "desired")
    fs = as_feature_set(features)
    cross = scenario.cross
    fs.check_layout(cross)
    paper_cross = is_paper_cross(cross)
    model = estimated_sensor(scenario, model, desired, paper_cross)
    p_CO, u_C = cross.rays_C()
    n_star, D_star = np.array([0.0, 0.0, 1.0]), -scenario.depth
    try:
        if desired == "image":
            image_intrinsics = scenario.intrinsics
            pixels = project(image_intrinsics, intersect_plane(n_star, D_star, p_CO, u_C))
            x_star = normalize(model.intrinsics, pixels.reshape(-1, 2))
        else:
            image_intrinsics = model.intrinsics
            pixels = project(image_intrinsics, model.spots(n_star, D_star))
            x_star = model.desired_points(scenario.depth)
        if scenario.image_bounds:
            check_in_image(image_intrinsics, pixels)
    except ServoTermination as exc:
        raise ConfigError(f"depth/cross: no valid desired image at Z* = {scenario.depth} m: {exc.detail}") from None
    # The ideal model uses the nominal baseline L (or the model's); x* carries the actual sensor (or the model).
    ctx = FeatureContext(
        L=model.ideal_baseline(), Z_star=scenario.depth, x_star=x_star, sensor=model, paper_cross=paper_cross
    )
    # The laser direction is identified once from the first (noise-free) image.
    X_WC0 = initial_camera_pose(scenario)
    surface = make_surface(scenario.surface)  # posed in the frame of X_WC0 (the world, or the arm's panel)
    try:
        pixels0 = project(scenario.intrinsics, surface.intersect(surface.pose(0.0), Pose.from_rigid(X_WC0), p_CO, u_C))
    except ServoTermination as exc:
        raise ServoTermination(exc.reason, f"at the initial pose: {exc.detail}") from None
    ctx.first_image = normalize(model.intrinsics, pixels0.reshape(-1, 2))
    fs.prepare(ctx)
    try:
        s_star = np.asarray(fs.value(x_star, ctx), float)
    except ServoTermination as exc:
        raise ServoTermination(exc.reason, f"at the desired image (Z* = {scenario.depth} m): {exc.detail}") from None
    return SensorModel(scenario, fs, ctx, s_star, p_CO, u_C, pixels.reshape(-1), desired)


def estimated_sensor(scenario: Scenario, model: Sensor | None, desired: str, paper_cross: bool) -> Sensor:
    """The estimated sensor of make_sensor_model: ``model``, or without one the paper's ideal model (Sensor.ideal) of
    the cross, the nominal sensor (Sensor.from_scenario ``nominal``, its plane from its lines) of any other layout or
    with ``desired="model"``. ConfigError when ``model`` has another number of lasers than the scenario's sensor."""
    if model is None:
        if desired == "model" or not paper_cross:
            return Sensor.from_scenario(scenario, "nominal")
        return Sensor.ideal(scenario)
    n = scenario.cross.n_lasers
    if model.n_lasers != n:
        raise ConfigError(
            f"sensor ({model.name}): has {model.n_lasers} lasers, the scenario's sensor {n}; give a model of its lasers"
        )
    if not (paper_cross or model.plane_from_lines):
        raise ConfigError(f"sensor ({model.name}): eq. 52's plane is the cross's; this layout needs the model's lines")
    return model


def laser_cross_system(cross: LaserCross, surface: Surface) -> LaserCrossSystem:
    """The LaserCrossSystem of a cross (its rays in C) meeting ``surface``."""
    X_CL = cross.X_CL()
    return LaserCrossSystem(
        cross.baseline, X_CL.rotation().matrix(), X_CL.translation(), cross.direction_errors(), surface,
        layout=cross.layout_arrays(),
    )  # fmt: skip


def check_rendered_surface(surface: Surface) -> None:
    """ConfigError unless the rendered scene can draw ``surface``: the still reference plane (its panel) or a still
    curved part (its shape, part_shape.py)."""
    if surface.is_planar and not surface.is_reference_plane():
        raise ConfigError("surface: the rendered scene draws the still reference plane only (default pose, no motion)")
    if surface.moving:
        raise ConfigError("surface: the rendered scene draws a still part only (no motion)")


def AddSensorAndController(
    builder: DiagramBuilder,
    scenario: Scenario,
    sensor: SensorModel,
    servo_law: ServoLaw,
    X_WC_port,
    surface,
    with_noise: bool = True,
    controller_period: float | None = None,
    sensing: str = "analytic",
    rendered: dict | None = None,
) -> dict:
    """The sensor chain laser_cross -> projection -> features -> controller (+ seeded pixel noise).

    Args:
        X_WC_port: output port giving the camera pose X_WC.
        surface: the SurfaceSystem: its Surface meets the lasers, its ``X_WS`` port poses it.
        with_noise: add the Gaussian pixel noise (RandomSource at the control period) when the scenario has noise.
        controller_period: period of the ServoController (None: ``scenario.period``, a zero-order hold when
            > 0; 0: direct feedthrough, used when the plant itself is sampled). The noise keeps ``scenario.period``.
        sensing: ``analytic`` (pixels from the projection) or ``rendered`` (sensing.diagrams.AddRenderedSensing:
            rendered, formed and detected frames, identified with the sensor model's rays and intrinsics; the
            projection stays, noise-free, as the true pixels).
        rendered: keyword arguments of AddRenderedSensing (scene_graph, camera_frame_id, X_WP, save_frames, ...).
    Returns:
        The added systems by name: laser_cross, projection, features, controller and, with noise,
        pixel_noise; with ``scenario.faults`` the fault systems (faults/systems.py: frame_drop between
        the projection and the features, command_delay after the controller); with the law's feedforward,
        ``feedforward`` (feedforward.py, fed by e and the applied twist, read by the controller); ``V_C``: the output port
        of the command the plant receives (the controller's, or the delay line's); rendered: the systems of
        AddRenderedSensing; ``pixels_port``: the sensor's pixels (the projection's, or the detector's).
    """
    check_choice(sensing, SENSING, "sensing")
    b = builder
    lasers = b.AddNamedSystem("laser_cross", laser_cross_system(scenario.cross, surface.surface))
    noise_std = scenario.pixel_noise_std if with_noise and sensing == "analytic" else 0.0
    camera = b.AddNamedSystem(
        "projection", CameraProjection(scenario.intrinsics, noise_std, scenario.image_bounds, scenario.cross.n_lasers)
    )
    extractor = b.AddNamedSystem(
        "features",
        FeatureExtractor(sensor.features, sensor.ctx, sensor.intrinsics, sensor.s_star),
    )
    period = scenario.period if controller_period is None else controller_period
    controller = b.AddNamedSystem("controller", ServoController(servo_law, period))
    b.Connect(X_WC_port, lasers.GetInputPort("X_WC"))
    b.Connect(surface.GetOutputPort("X_WS"), lasers.GetInputPort("X_WS"))
    b.Connect(lasers.GetOutputPort("p_CS"), camera.GetInputPort("p_CS"))
    pixels = camera.GetOutputPort("pixels")
    chain = {}
    if sensing == "rendered":
        from .sensing.diagrams import AddRenderedSensing

        check_rendered_surface(surface.surface)
        chain = AddRenderedSensing(
            b, scenario, sensor.x_star_pixels, X_WC_port, lasers.GetOutputPort("p_CS"), **(rendered or {}),
            with_noise=with_noise, model=sensor.epipolar(),
        )  # fmt: skip
        pixels = chain.pop("pixels")
    sensed = pixels
    faults = {}
    if scenario.faults.drop_rate > 0:
        from .faults.systems import AddFrameDrop

        faults = AddFrameDrop(b, scenario, pixels)
        pixels = faults.pop("pixels")
    b.Connect(pixels, extractor.GetInputPort("pixels"))
    for name in ("x", "s", "e"):
        b.Connect(extractor.GetOutputPort(name), controller.GetInputPort(name))
    parts = {"laser_cross": lasers, "projection": camera, "features": extractor, "controller": controller}
    parts.update(chain, pixels_port=sensed)
    if noise_std > 0:
        n_px = 2 * scenario.cross.n_lasers
        rnd = b.AddNamedSystem("pixel_noise", RandomSource(RandomDistribution.kGaussian, n_px, scenario.period))
        b.Connect(rnd.get_output_port(0), camera.GetInputPort("pixel_noise"))
        parts["pixel_noise"] = rnd
    parts.update(faults, V_C=controller.GetOutputPort("V_C"))
    if scenario.faults.latency_frames > 0:
        from .faults.systems import AddCommandDelay

        parts.update(AddCommandDelay(b, scenario, parts["V_C"]))
    if servo_law.feedforward != "none":  # the estimate of de/dt from e and the twist the plant receives
        from .feedforward import make_feedforward

        ff = make_feedforward(servo_law.feedforward, servo_law.L_star, scenario.period, servo_law.gain)
        ff = parts["feedforward"] = b.AddNamedSystem("feedforward", ff)
        b.Connect(extractor.GetOutputPort("e"), ff.GetInputPort("e"))
        b.Connect(parts["V_C"], ff.GetInputPort("V_C"))
        b.Connect(ff.GetOutputPort("r_hat"), controller.GetInputPort("r_hat"))
    return parts


@dataclass
class ServoDiagram:
    """A built servo loop and its named parts."""

    diagram: Diagram
    sensor: SensorModel
    law: ServoLaw
    plant: Any
    extractor: Any
    controller: Any
    loggers: dict
    #: True when the camera is the DiscreteFreeCameraPlant with a feedthrough controller.
    discrete_camera: bool = False
    #: Logs sampled at the control updates (see AddServoLoggers): run_servo shifts them by one sample.
    held_logs: tuple = ()
    #: The sensor chain's systems (AddSensorAndController), e.g. spot_sensor and frame_recorder when rendered.
    parts: dict = field(default_factory=dict)
    #: The run the diagram was built from.
    run: RunConfig | None = None

    def histories(self, root_context) -> tuple[np.ndarray, dict]:
        """(t, {"e", "v", "X_WC", "pixels": arrays}) aligned on the control instants (aligned_histories)."""
        return aligned_histories(self.loggers, self.held_logs, root_context)


def aligned_histories(loggers: dict, held: tuple, root_context) -> tuple[np.ndarray, dict]:
    """(t, {key: (n, size) array}) from the loggers of a servo diagram, row k being the control instant t_k.

    Logs in ``held`` (AddServoLoggers) show at t_k+1 what the controller used at t_k: they are
    shifted by one sample, the others truncated to the same length.
    """
    logs = {k: lg.FindLog(root_context) for k, lg in loggers.items()}
    n = min(len(log.sample_times()) for log in logs.values())
    t = logs["e"].sample_times()[:n]
    hist = {k: log.data()[:, :n].T for k, log in logs.items()}
    if held and n >= 1:
        hist = {k: (v[1:] if k in held else v[:-1]) for k, v in hist.items()}
        t = t[:-1]
    return t, hist


def AddServoLoggers(
    builder: DiagramBuilder, scenario: Scenario, log_period: float | None, ports: dict, feedthrough_twist: bool
) -> tuple[dict, tuple]:
    """LogVectorOutput of each port in ``ports`` (``e``, ``v``, ``pixels``, ``X_WC``, ...); returns (loggers, held).

    In a sampled loop the controller acts at t_k on the image taken at t_k, whose pixel noise the
    RandomSource draws at t_k before the discrete updates, while a logger publishing at t_k still
    sees the previous draw. So ``e`` and ``pixels`` (and ``v`` when it is a feedthrough output) are
    logged through a ZeroOrderHold at the control period, updated with the controller: row k of
    the shifted logs holds the image, the error and the twist of the control instant t_k. The
    mixed diagram's ``v`` is the controller's own held state already. ``held`` names the logs that
    run_servo shifts by one sample.
    """
    if log_period is None:
        return {}, ()
    check_number(log_period, "log_period", 0.0)  # a negative period aborts the process inside Drake
    held = []
    if scenario.period > 0:
        for key in ("e", "pixels") + (("v",) if feedthrough_twist else ()):
            size = ports[key].size()
            hold = builder.AddNamedSystem(f"logged_{key}", ZeroOrderHold(scenario.period, size))
            builder.Connect(ports[key], hold.get_input_port(0))
            ports = {**ports, key: hold.get_output_port(0)}
        held = ["e", "pixels", "v"]
    return {key: LogVectorOutput(port, builder, log_period) for key, port in ports.items()}, tuple(held)


def BuildFreeCameraServo(
    run: RunConfig, sensor: SensorModel, servo_law: ServoLaw, *, log: bool = True, with_noise: bool = True
) -> ServoDiagram:
    """The closed loop plane -> laser cross -> projection -> features -> controller -> free camera.

    Two plant models of the sampled loop (period T = ``scenario.period`` > 0), same e(t) to
    integration accuracy (tests/test_sampled.py, docs/sampled.md):

    * ``run.discrete_camera=False`` (mixed): continuous FreeCameraPlant (RPY state, integrated) driven by
      the zero-order-hold ServoController (discrete state, period T).
    * ``run.discrete_camera=True`` (purely discrete): DiscreteFreeCameraPlant at period T, the exact
      zero-order-hold motion X_WC(k+1) = X_WC(k) exp(T [V, Omega]^), driven by the feedthrough
      (period 0) ServoController: the twist applied on [t_k, t_k+1) is computed from X_WC(t_k),
      as in the mixed loop, with no extra delay. Without noise it can be linearized (stability.py).
    * None (default): DISCRETE_CAMERA_DEFAULT when sampled, the continuous camera at period 0.

    ``run`` is validated (servo.MakeServoDiagram is the entry point); ``log``: add the loggers at
    ``run.resolved_log_period()``; ``with_noise``: the seeded Gaussian pixel noise when the scenario has noise.
    """
    scenario = run.scenario
    discrete_camera = run.discrete_camera
    if discrete_camera is None:
        discrete_camera = DISCRETE_CAMERA_DEFAULT and scenario.period > 0
    X_WC0 = initial_camera_pose(scenario)
    q0 = np.concatenate([X_WC0.translation(), RollPitchYaw(X_WC0.rotation()).vector()])

    b = DiagramBuilder()
    plane = b.AddNamedSystem("plane", SurfaceSystem(make_surface(scenario.surface)))
    if discrete_camera:
        X0 = pose_to_vector(X_WC0.rotation().matrix(), X_WC0.translation())
        plant = b.AddNamedSystem("camera", DiscreteFreeCameraPlant(X0, scenario.period))
    else:
        plant = b.AddNamedSystem("camera", FreeCameraPlant(q0))
    rendered = run.sensing == "rendered"
    parts = AddSensorAndController(
        b, scenario, sensor, servo_law, plant.GetOutputPort("X_WC"), plane, with_noise,
        controller_period=0.0 if discrete_camera else None, sensing=run.sensing,
        rendered={"save_frames": run.save_frames} if rendered else None,
    )  # fmt: skip
    extractor, controller, camera = parts["features"], parts["controller"], parts["projection"]
    b.Connect(parts["V_C"], plant.GetInputPort("V_C"))
    ports = {
        "e": extractor.GetOutputPort("e"),
        "v": parts["V_C"],
        "X_WC": plant.GetOutputPort("X_WC"),
        "pixels": parts["pixels_port"] if rendered else camera.GetOutputPort("pixels"),
        **rendered_log_ports(parts),
    }
    loggers, held = AddServoLoggers(
        b, scenario, run.resolved_log_period() if log else None, ports, feedthrough_twist=discrete_camera
    )
    diagram = b.Build()
    diagram.set_name("ptp_servo_free_camera")
    return ServoDiagram(
        diagram, sensor, servo_law, plant, extractor, controller, loggers, discrete_camera, held, parts, run
    )


def rendered_log_ports(parts: dict) -> dict:
    """Extra logged ports of a rendered sensor chain: the true (projected) pixels and the detector's valid flags."""
    if "spot_sensor" not in parts:
        return {}
    return {"true_pixels": parts["projection"].GetOutputPort("pixels"), "valid": parts["valid"]}
