"""Run configuration as data: the bottom layer of the project (dataclasses loadable with ``yaml_load_typed``).

Nothing here builds a system or runs anything; every other layer reads these types. Each class validates its
own fields (``validate()`` raises ConfigError naming the field and its range).

* :mod:`.camera` ``Intrinsics``; :mod:`.cross` ``LaserCross``; :mod:`.layout` ``LaserLayout`` (N lasers in L); :mod:`.sensor` ``SensorFile`` (a calibrated
  sensor: intrinsics and each laser's line);
* :mod:`.sensing` ``SensingConfig`` (rendered scene, image formation, detector); :mod:`.faults` ``FaultConfig``;
* :mod:`.scenario` ``Scenario`` and the built-in scenarios; :mod:`.arm` ``ArmConfig``;
* :mod:`.run` ``RunConfig``: one run (scenario, features, law, plant, arm, sensing, sensor, ...).
"""

from .arm import ArmConfig
from .camera import FOCAL_PX, Intrinsics
from .cross import LaserCross
from .faults import MAX_LATENCY_FRAMES, FaultConfig
from .layout import Laser, LaserLayout, cross_layout, ring_layout
from .run import RunConfig, apply_overrides, load_run
from .scenario import MAX_SAMPLES, SCENARIO_NAMES, Scenario, load_scenario
from .sensing import SensingConfig
from .sensor import SensorFile

__all__ = [
    "FOCAL_PX",
    "MAX_LATENCY_FRAMES",
    "MAX_SAMPLES",
    "SCENARIO_NAMES",
    "ArmConfig",
    "FaultConfig",
    "Intrinsics",
    "Laser",
    "LaserCross",
    "LaserLayout",
    "RunConfig",
    "Scenario",
    "SensingConfig",
    "SensorFile",
    "apply_overrides",
    "cross_layout",
    "load_run",
    "load_scenario",
    "ring_layout",
]
