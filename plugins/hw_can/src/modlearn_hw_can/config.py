"""Config models of the CAN drive (pydantic only; nothing heavy is imported here)."""

from __future__ import annotations

from typing import Literal

from modlearn import ComponentConfig, StrictModel
from modlearn.hardware import DriveLimits
from pydantic import Field, model_validator


_Strict = StrictModel  # modlearn's one strict config base: unknown keys rejected, frozen


class KinematicsConfig(_Strict):
    """An omni-wheel base with 3 or 4 wheels on a circle. Wheel i sits at angle
    ``wheel_angles_deg[i]`` (from the robot's x axis, counter-clockwise) and rolls tangentially
    (positive = counter-clockwise about the centre)."""

    wheel_angles_deg: tuple[float, ...] = Field((60.0, 180.0, 300.0), description="3 or 4 angles [deg]")
    wheel_distance: float = Field(0.17, gt=0, description="wheel contact point to robot centre [m]")
    wheel_radius: float = Field(0.03, gt=0, description="[m]")
    gear_ratio: float = Field(1.0, gt=0, description="motor turns per wheel turn")
    invert: tuple[bool, ...] | None = Field(None, description="per wheel: the motor turns the other way")

    @model_validator(mode="after")
    def _shape(self) -> KinematicsConfig:
        n = len(self.wheel_angles_deg)
        if n not in (3, 4):
            raise ValueError(f"wheel_angles_deg: 3 or 4 wheels, got {n}")
        if self.invert is not None and len(self.invert) != n:
            raise ValueError(f"invert has {len(self.invert)} entries for {n} wheels")
        return self


class LimitsConfig(DriveLimits):
    """Command limits applied before the inverse kinematics."""

    max_motor_speed: float = Field(
        60.0, gt=0, le=1e4, allow_inf_nan=False,
        description="motor-shaft speed limit [rad/s]; a faster wheel scales all wheels down together",
    )


class ODriveConfig(_Strict):
    """ODrive CAN Simple: one node per wheel axis, in wheel order."""

    node_ids: tuple[int, ...] = Field((0, 1, 2), description="CAN node id of each wheel's axis (0..63)")
    input_mode: int = Field(1, ge=0, description="1 passthrough, 2 velocity ramp")

    @model_validator(mode="after")
    def _ids(self) -> ODriveConfig:
        if any(not 0 <= n < 64 for n in self.node_ids) or len(set(self.node_ids)) != len(self.node_ids):
            raise ValueError("node_ids must be distinct, in 0..63")
        return self


class KickerConfig(_Strict):
    """The kick solenoid: the generic controller's KICK message, or a GPIO/relay board's RELAY
    message at a configurable id (for ODrive setups)."""

    message: Literal["kick", "relay"] = "kick"
    frame_id: int | None = Field(None, ge=0, lt=0x800, description="override the message's 11-bit id")
    relay_channel: int = Field(0, ge=0, le=255)
    pulse_ms: int = Field(20, ge=1, le=1000)
    power: int = Field(100, ge=0, le=100)
    min_interval_s: float = Field(0.5, ge=0, description="at most one kick request per this many seconds")


class CanDriveConfig(ComponentConfig):
    """The CAN drive: bus, controller profile, kinematics, limits and safety timings."""

    interface: str = Field("virtual", description="python-can interface (virtual, socketcan, pcan, ...)")
    channel: str = Field("modlearn0", description="bus channel (vcan0, can0, or any name on 'virtual')")
    bitrate: int = Field(1_000_000, gt=0)
    profile: Literal["generic", "odrive"] = Field("generic", description="the motor controllers' protocol")
    kinematics: KinematicsConfig = KinematicsConfig()
    limits: LimitsConfig = LimitsConfig()
    odrive: ODriveConfig = ODriveConfig()
    kicker: KickerConfig = KickerConfig()
    watchdog_s: float = Field(0.1, gt=0, description="host watchdog: zero velocity if write() stalls this long")
    heartbeat_timeout_s: float = Field(0.5, gt=0, description="a device heartbeat older than this: DEAD")
    startup_timeout_s: float = Field(1.0, gt=0, description="activate() waits this long for every heartbeat")
    send_timeout_s: float = Field(0.0, ge=0, description="per-frame send timeout; a full tx queue never blocks")
    rx_queue: int = Field(1024, ge=16, description="received frames held between cycles; the oldest drop first")
    max_retries: int = Field(3, ge=0, description="bus re-open attempts before DEAD")
    retry_backoff_s: float = Field(0.05, ge=0, description="wait before a re-open, doubled each attempt")
    estop_repeats: int = Field(3, ge=1, description="each sending of the e-stop puts its frames on the bus this many times")
    estop_timeout_s: float = Field(0.5, gt=0, description="a node that has not confirmed an e-stop this long: DEAD "
                                   "(the e-stop is re-sent every 0.05 s until every node confirms)")  # fmt: skip
    error_frame_limit: int = Field(20, ge=1, description="error frames per second that make health DEGRADED")

    @model_validator(mode="after")
    def _wheels(self) -> CanDriveConfig:
        n = len(self.kinematics.wheel_angles_deg)
        if self.profile == "odrive" and len(self.odrive.node_ids) != n:
            raise ValueError(f"odrive.node_ids has {len(self.odrive.node_ids)} ids for {n} wheels")
        kick_id = self.kicker.frame_id if self.kicker.frame_id is not None else (0x101 if self.kicker.message == "kick" else 0x300)
        if self.profile == "odrive" and kick_id >> 5 in self.odrive.node_ids:
            raise ValueError(f"kicker frame id 0x{kick_id:03x} falls in ODrive node {kick_id >> 5}'s ids; set kicker.frame_id")
        return self


class EmulatorConfig(_Strict):
    """The motor-controller emulator's own behaviour."""

    feedback_period_s: float = Field(0.01, gt=0, description="wheel feedback / encoder estimates period")
    heartbeat_period_s: float = Field(0.05, gt=0)
    watchdog_s: float = Field(0.25, gt=0, description="device watchdog: no velocity command this long -> stop")
    max_motor_accel: float = Field(400.0, gt=0, description="motor speed slew [rad/s^2]")
