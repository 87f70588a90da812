"""modlearn-hw_mavlink: drive an omni-wheel robot through a MAVLink autopilot (pymavlink).

Importing the package is light: pymavlink is imported when a drive is configured or the fake
vehicle is built.
"""

from __future__ import annotations

from modlearn_hw_mavlink.config import (
    KickerConfig,
    LimitsConfig,
    ManualControlConfig,
    MavlinkDriveConfig,
    RcOverrideConfig,
    VehicleConfig,
)

__all__ = [
    "KickerConfig",
    "LimitsConfig",
    "ManualControlConfig",
    "MavlinkDriveConfig",
    "RcOverrideConfig",
    "VehicleConfig",
]
