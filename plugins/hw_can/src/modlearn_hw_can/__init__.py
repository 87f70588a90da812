"""modlearn-hw_can: drive an omni-wheel robot over CAN (generic controller or ODrive CAN Simple).

Importing the package is light: python-can and cantools are imported when a drive is configured
or the emulator is built.
"""

from __future__ import annotations

from modlearn_hw_can.config import CanDriveConfig, EmulatorConfig, KickerConfig, KinematicsConfig, LimitsConfig

__all__ = ["CanDriveConfig", "EmulatorConfig", "KickerConfig", "KinematicsConfig", "LimitsConfig"]
