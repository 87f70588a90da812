"""Flight-mode numbers of the supported firmware and the defaults per motion mode.

ArduPilot Rover: ``Mode::Number`` in Rover/mode.h (https://ardupilot.org/rover/docs/parameters.html
#mode1, MODE1..6 values): the HEARTBEAT ``custom_mode`` is the number, and MAV_CMD_DO_SET_MODE
takes it in param2.

PX4: ``px4_custom_mode`` (src/modules/commander/px4_custom_mode.h): the HEARTBEAT ``custom_mode``
is ``main_mode << 16 | sub_mode << 24``; MAV_CMD_DO_SET_MODE takes main_mode in param2 and
sub_mode in param3.
"""

from __future__ import annotations

from dataclasses import dataclass

ROVER_MODES = {
    "MANUAL": 0,
    "ACRO": 1,
    "STEERING": 3,
    "HOLD": 4,
    "LOITER": 5,
    "FOLLOW": 6,
    "SIMPLE": 7,
    "DOCK": 8,
    "CIRCLE": 9,
    "AUTO": 10,
    "RTL": 11,
    "SMART_RTL": 12,
    "GUIDED": 15,
    "INITIALISING": 16,
}

PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7}
PX4_AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}

DEFAULT_DRIVE_MODE = {
    ("ardupilot_rover", "rc_override"): "MANUAL",
    ("ardupilot_rover", "manual_control"): "MANUAL",
    ("ardupilot_rover", "guided_velocity"): "GUIDED",
    ("px4", "rc_override"): "MANUAL",
    ("px4", "manual_control"): "MANUAL",
    ("px4", "guided_velocity"): "OFFBOARD",
}
DEFAULT_HOLD_MODE = {"ardupilot_rover": "HOLD", "px4": "AUTO.LOITER"}


@dataclass(frozen=True)
class Mode:
    """A resolved mode: the DO_SET_MODE parameters and the HEARTBEAT custom_mode it shows as."""

    name: str
    param2: int
    param3: int
    custom_mode: int


def resolve_mode(firmware: str, mode: str | int) -> Mode:
    """``mode`` by name (``GUIDED``, ``AUTO.LOITER``) or number (ArduPilot number; PX4 the
    HEARTBEAT custom_mode); ``ValueError`` if unknown."""
    if firmware == "ardupilot_rover":
        if isinstance(mode, int):
            names = {v: k for k, v in ROVER_MODES.items()}
            return Mode(names.get(mode, str(mode)), mode, 0, mode)
        key = mode.upper()
        if key not in ROVER_MODES:
            raise ValueError(f"unknown ArduPilot Rover mode {mode!r}; known: {', '.join(ROVER_MODES)}")
        n = ROVER_MODES[key]
        return Mode(key, n, 0, n)
    if firmware == "px4":
        if isinstance(mode, int):
            main, sub = (mode >> 16) & 0xFF, (mode >> 24) & 0xFF
            return Mode(str(mode), main, sub, mode)
        main_name, _, sub_name = mode.upper().partition(".")
        if main_name not in PX4_MAIN:
            raise ValueError(f"unknown PX4 mode {mode!r}; known: {', '.join(PX4_MAIN)} (AUTO.LOITER, ...)")
        sub = 0
        if sub_name:
            if main_name != "AUTO" or sub_name not in PX4_AUTO_SUB:
                raise ValueError(f"unknown PX4 sub-mode {mode!r}; AUTO has {', '.join(PX4_AUTO_SUB)}")
            sub = PX4_AUTO_SUB[sub_name]
        main = PX4_MAIN[main_name]
        return Mode(mode.upper(), main, sub, (main << 16) | (sub << 24))
    raise ValueError(f"unknown firmware {firmware!r}")


def drive_mode(cfg) -> Mode:
    return resolve_mode(cfg.firmware, cfg.drive_mode if cfg.drive_mode is not None else
                        DEFAULT_DRIVE_MODE[(cfg.firmware, cfg.motion)])  # fmt: skip


def hold_mode(cfg) -> Mode:
    return resolve_mode(cfg.firmware, cfg.hold_mode if cfg.hold_mode is not None else DEFAULT_HOLD_MODE[cfg.firmware])


def mode_name(firmware: str, custom_mode: int) -> str:
    if firmware == "ardupilot_rover":
        return {v: k for k, v in ROVER_MODES.items()}.get(custom_mode, str(custom_mode))
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    mn = {v: k for k, v in PX4_MAIN.items()}.get(main, str(main))
    if sub and mn == "AUTO":
        subs = {v: k for k, v in PX4_AUTO_SUB.items()}
        return "AUTO." + subs.get(sub, str(sub))
    return mn
