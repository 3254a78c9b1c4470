"""Exceptions shared by the package."""

from __future__ import annotations

#: Reasons a servo run can end, as written in ``summary.json``.
REASONS = (
    "converged",
    "diverged",
    "laser_missed_plane",
    "spot_left_image",
    "singular_features",
    "time_limit",
    "joint_limit",
    "integrator_failed",
    "interrupted",
    #: --sensing rendered: a spot stayed undetected longer than --spot-timeout (sensing/loop.py).
    "spot_lost",
    #: A moving surface reached the camera or a laser of the cross (systems.LaserCrossSystem).
    "surface_reached_camera",
    #: --sensing rendered: no frame had all four spots before the timeout, so no error was ever measured.
    "never_measured",
    #: ptp-drake servo (hardware/loop.py): no good joint status / camera frame for longer than its timeout.
    "status_lost",
    "image_lost",
)


class ServoTermination(RuntimeError):
    """The loop cannot go on (a laser misses the plane, a spot leaves the image, ...).

    Raised inside Drake system callbacks and caught by the runner, which stops
    the simulation cleanly with ``reason``.
    """

    def __init__(self, reason: str, message: str):
        assert reason in REASONS, reason
        super().__init__(f"{reason}: {message}")
        self.reason = reason
        self.detail = message


class ConfigError(ValueError):
    """Invalid user input: names the parameter and its valid range."""
