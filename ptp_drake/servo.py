"""One builder for the servo loop: :func:`MakeServoDiagram` (free camera or arm) from a :class:`RunConfig`.

``MakeServoDiagram(run, *, meshcat=None, ...)`` resolves the run's sensor model and s* once
(diagrams.make_sensor_model), makes the control law and builds the free-camera loop (diagrams.BuildFreeCameraServo)
or the arm loop (arm.diagrams.BuildArmServo). :func:`MakeFreeCameraServoDiagram` and :func:`MakeArmServoDiagram`
are thin wrappers taking the scenario and the run's fields as arguments.
"""

from __future__ import annotations

import dataclasses as dc

from .config import ArmConfig, Scenario
from .config.run import RunConfig
from .control import ServoLaw
from .diagrams import BuildFreeCameraServo, ServoDiagram, make_sensor_model
from .errors import ConfigError
from .features import FeatureSet, make_feature_set
from .sensor import Sensor, sensor_of_run


def MakeServoDiagram(
    run: RunConfig,
    *,
    meshcat=None,
    model: Sensor | None = None,
    feature_set: FeatureSet | None = None,
    log: bool = True,
    with_noise: bool = True,
    with_scene_graph: bool = True,
    q0=None,
) -> ServoDiagram:
    """The closed servo loop of ``run`` (validated here, ConfigError naming the field).

    Keyword-only handles (objects a YAML file cannot hold): ``meshcat`` (arm: a pydrake Meshcat, adds the
    visualizer and the laser rays/spots), ``model`` (an estimated sensor model object, instead of ``run.sensor``),
    ``feature_set`` (a FeatureSet instance, instead of the registered ``run.features``), ``log`` (False: no
    loggers, e.g. to Linearize), ``with_noise`` (False: no pixel noise), ``with_scene_graph`` (kinematic arm:
    False leaves out the float-only scene graph so the loop converts to AutoDiffXd), ``q0`` (arm: initial joints).
    Returns a :class:`ServoDiagram` (an ``ArmServoDiagram`` on the arm).
    """
    if not isinstance(run, RunConfig):
        raise ConfigError(f"run: expected a RunConfig (ptp_drake.config.run), got {run!r}")
    run.validate()
    if meshcat is not None and run.plant != "arm":
        raise ConfigError("meshcat: the Meshcat view needs plant arm")
    if feature_set is not None and feature_set.name != run.features:
        raise ConfigError(f"feature_set: {feature_set.name!r} given, but the run names {run.features!r}")
    (feature_set or make_feature_set(run.features)).check_layout(run.scenario.cross)  # before the sensor is read
    sensor = make_sensor_model(
        run.desired_scenario(), feature_set or run.features, model if model is not None else sensor_of_run(run),
        run.desired,
    )  # fmt: skip
    law = ServoLaw(sensor.features, sensor.ctx, run.law, run.scenario.gain, run.feedforward)
    if run.plant == "camera":
        return BuildFreeCameraServo(run, sensor, law, log=log, with_noise=with_noise)
    from .arm.diagrams import BuildArmServo

    return BuildArmServo(
        run, sensor, law, log=log, with_noise=with_noise, with_scene_graph=with_scene_graph, meshcat=meshcat, q0=q0
    )


def run_of(scenario: Scenario, features: str | FeatureSet, law: str = "constant", **fields) -> RunConfig:
    """The RunConfig of a scenario and the run's fields (``features`` a name or a FeatureSet: its name)."""
    if not isinstance(scenario, Scenario):
        raise ConfigError(f"scenario: expected a Scenario (config.load_scenario), got {scenario!r}")
    name = features.name if isinstance(features, FeatureSet) else features
    try:
        return RunConfig(scenario=scenario, features=name, law=law, **fields)
    except TypeError as exc:  # an unknown keyword
        raise ConfigError(f"run: {exc}") from None


def _handles(features, model) -> dict:
    return {"feature_set": features if isinstance(features, FeatureSet) else None, "model": model}


def MakeFreeCameraServoDiagram(
    scenario: Scenario,
    features: str | FeatureSet,
    law: str = "constant",
    log_period: float | None = None,
    with_noise: bool = True,
    discrete_camera: bool | None = None,
    model: Sensor | None = None,
    desired: str = "image",
    sensing: str = "analytic",
    save_frames: int = 0,
) -> ServoDiagram:
    """MakeServoDiagram of the free camera; ``log_period`` None: no loggers (the rest: RunConfig's fields)."""
    run = run_of(
        scenario, features, law, log_period=log_period, discrete_camera=discrete_camera, desired=desired,
        sensing=sensing, save_frames=save_frames,
    )  # fmt: skip
    return MakeServoDiagram(run, log=log_period is not None, with_noise=with_noise, **_handles(features, model))


def MakeArmServoDiagram(
    scenario: Scenario,
    features: str | FeatureSet,
    law: str = "constant",
    arm_config: ArmConfig | None = None,
    mode: str = "kinematic",
    log_period: float | None = None,
    with_noise: bool = True,
    with_scene_graph: bool = True,
    meshcat=None,
    q0=None,
    model: Sensor | None = None,
    desired: str = "image",
    sensing: str = "analytic",
    save_frames: int = 0,
):
    """MakeServoDiagram on the arm; ``log_period`` None: no loggers (the rest: RunConfig's fields)."""
    run = run_of(
        scenario, features, law, plant="arm", arm_mode=mode, arm=dc.replace(arm_config or ArmConfig()),
        log_period=log_period, desired=desired, sensing=sensing, save_frames=save_frames,
    )  # fmt: skip
    return MakeServoDiagram(
        run, log=log_period is not None, with_noise=with_noise, with_scene_graph=with_scene_graph, meshcat=meshcat,
        q0=q0, **_handles(features, model),
    )  # fmt: skip
