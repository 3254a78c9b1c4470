"""One source for every enumerated choice: the ``Literal`` type, its tuple of values, one check.

The config dataclasses validate their fields with :func:`check_choice` and the command line takes
its ``choices=`` from the tuples, so a new value is added here once.
"""

from __future__ import annotations

from typing import Literal, get_args

from .errors import ConfigError
from .validation import show

Law = Literal["constant", "current"]
Plant = Literal["camera", "arm"]
ArmMode = Literal["kinematic", "dynamic"]
OnLimit = Literal["stop", "saturate"]
Sensing = Literal["analytic", "rendered"]
#: Image channel the spots are detected in (sensing/detect.py).
Channel = Literal["red", "green", "gray", "red-excess", "green-excess"]
StabilityRoute = Literal["linearize", "direct"]
#: Sensor-model parametrisations of ``ptp-drake calibrate`` (sensor.py, config/sensor.py).
SensorParametrisation = Literal["cross", "lines"]
#: Where the plane of a calibration view comes from: the camera pose (the robot's kinematics) or a PnP of a target.
PlaneSource = Literal["kinematics", "target"]
#: Where s* comes from: the image at the desired pose (the paper) or the sensor model alone.
Desired = Literal["image", "model"]
CampaignRoute = Literal["batched", "drake"]
#: Estimate of the target-motion term de/dt added to the constant law (feedforward.py): none, a
#: constant-velocity Kalman filter, or an integral of e.
Feedforward = Literal["none", "kalman", "integral"]
#: Objectives of ``ptp-drake design``: success rate (maximised), worst local stability margin (maximised), 95th
#: percentile of the final depth error (minimised).
DesignObjective = Literal["success", "margin", "accuracy"]

LAWS: tuple[str, ...] = get_args(Law)
PLANTS: tuple[str, ...] = get_args(Plant)
ARM_MODES: tuple[str, ...] = get_args(ArmMode)
ON_LIMIT: tuple[str, ...] = get_args(OnLimit)
SENSING: tuple[str, ...] = get_args(Sensing)
CHANNELS: tuple[str, ...] = get_args(Channel)
STABILITY_ROUTES: tuple[str, ...] = get_args(StabilityRoute)
SENSOR_PARAMETRISATIONS: tuple[str, ...] = get_args(SensorParametrisation)
DESIGN_OBJECTIVES: tuple[str, ...] = get_args(DesignObjective)
DESIRED: tuple[str, ...] = get_args(Desired)
PLANE_SOURCES: tuple[str, ...] = get_args(PlaneSource)
CAMPAIGN_ROUTES: tuple[str, ...] = get_args(CampaignRoute)
FEEDFORWARDS: tuple[str, ...] = get_args(Feedforward)


def check_choice(value: object, choices: tuple[str, ...], what: str) -> str:
    """``value`` if it is one of ``choices``, else ConfigError naming ``what`` and the choices."""
    if not isinstance(value, str) or value not in choices:
        raise ConfigError(f"{what}: {show(value)} is not one of {', '.join(choices)}")
    return value
