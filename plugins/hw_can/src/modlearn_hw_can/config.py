"""Config models of the CAN drive (pydantic only; nothing heavy is imported here)."""

from __future__ import annotations

from typing import Any, Literal

from modlearn import ComponentConfig, StrictModel
from modlearn.hardware import DriveLimits
from pydantic import Field, model_validator

#: ODrive's factory bitrate (Firmware/communication/can/odrive_can.hpp ``CAN_BAUD_250K``; the docs'
#: ``<odrv>.can.config.baud_rate``); the generic controller's is ours
DEFAULT_BITRATE = {"generic": 1_000_000, "odrive": 250_000}
#: CAN Simple command ids that every ODrive sends cyclically by default, at its node id
#: (can_simple.cpp ``service_stack``: Heartbeat, Get_Encoder_Estimates)
ODRIVE_CYCLIC_CMDS = {0x001: "Heartbeat", 0x009: "Get_Encoder_Estimates"}
#: the kicker's default frame id under the odrive profile: node 63, cmd 0x1E, beyond the CAN Simple
#: table's 0x000-0x01C (0.5 docs/figures/can-protocol.csv); neither cyclic nor a command we send
ODRIVE_KICK_ID = 0x7FE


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
    # ODrive InputMode (same numbers in 0.5 and 0.6): under CONTROL_MODE_VELOCITY only PASSTHROUGH (1) and
    # VEL_RAMP (2) follow Set_Input_Vel. INACTIVE (0) leaves the setpoint where it was, and POS_FILTER (3),
    # MIX_CHANNELS (4), TRAP_TRAJ (5), TORQUE_RAMP (6), MIRROR (7), TUNING (8) take it from elsewhere (0.5
    # Controller::update), so a zero velocity would not stop the wheel.
    input_mode: Literal[1, 2] = Field(1, description="1 passthrough, 2 velocity ramp (the input modes that "
                                      "follow Set_Input_Vel)")
    request_encoder: bool = Field(
        False, description="each read() requests Get_Encoder_Estimates from every node by a remote frame (RTR), "
        "answered for the next read(): for axes whose cyclic encoder message is off (encoder_msg_rate_ms 0)",
    )

    @model_validator(mode="after")
    def _ids(self) -> ODriveConfig:
        if any(not 0 <= n < 64 for n in self.node_ids) or len(set(self.node_ids)) != len(self.node_ids):
            raise ValueError("node_ids must be distinct, in 0..63")
        return self


class KickerConfig(_Strict):
    """The kick solenoid: the generic controller's KICK message, or a GPIO/relay board's RELAY
    message at a configurable id (for ODrive setups)."""

    message: Literal["kick", "relay"] = "kick"
    frame_id: int | None = Field(None, ge=0, lt=0x800,
                                 description="the 11-bit id; none: the DBC's (generic), 0x7FE (odrive profile)")
    relay_channel: int = Field(0, ge=0, le=255)
    pulse_ms: int = Field(20, ge=1, le=1000)
    power: int = Field(100, ge=0, le=100)
    min_interval_s: float = Field(0.5, ge=0, description="at most one kick request per this many seconds")


class CanDriveConfig(ComponentConfig):
    """The CAN drive: bus, controller profile, kinematics, limits and safety timings."""

    interface: str = Field("virtual", description="python-can interface (virtual, socketcan, pcan, ...)")
    channel: str = Field("modlearn0", description="bus channel (vcan0, can0, or any name on 'virtual')")
    bitrate: int | None = Field(None, gt=0, description="none: the profile's (generic 1000000; odrive 250000, "
                                "ODrive's factory can.config.baud_rate)")  # fmt: skip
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
    feedback_period_s: float = Field(
        0.01, gt=0, allow_inf_nan=False, description="expected period of each node's wheel feedback (ODrive "
        "Get_Encoder_Estimates: encoder_msg_rate_ms, 10 ms by default; generic WHEEL_FB)",
    )
    feedback_stale_periods: float = Field(
        10.0, gt=1, allow_inf_nan=False,
        description="feedback older than this many periods is stale: health DEGRADED, the node's speed not used",
    )

    @model_validator(mode="before")
    @classmethod
    def _profile_bitrate(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("bitrate") is None:
            data = {**data, "bitrate": DEFAULT_BITRATE.get(data.get("profile", "generic"), DEFAULT_BITRATE["generic"])}
        return data

    @property
    def kick_frame_id(self) -> int:
        """The kicker's 11-bit frame id (``kicker.frame_id``, else the profile's default)."""
        if self.kicker.frame_id is not None:
            return self.kicker.frame_id
        if self.profile == "odrive":
            return ODRIVE_KICK_ID
        return 0x101 if self.kicker.message == "kick" else 0x300  # dbc/generic.dbc KICK, RELAY

    @model_validator(mode="after")
    def _wheels(self) -> CanDriveConfig:
        n = len(self.kinematics.wheel_angles_deg)
        if self.profile == "odrive" and len(self.odrive.node_ids) != n:
            raise ValueError(f"odrive.node_ids has {len(self.odrive.node_ids)} ids for {n} wheels")
        kick_id = self.kick_frame_id
        node, cmd = kick_id >> 5, kick_id & 0x1F
        if self.profile == "odrive" and node in self.odrive.node_ids:
            raise ValueError(f"kicker.frame_id 0x{kick_id:03x} is one of ODrive node {node}'s CAN Simple ids "
                             f"({node} << 5 | 0x{cmd:03x}); choose another, e.g. 0x{ODRIVE_KICK_ID:03x}")  # fmt: skip
        if self.profile == "odrive" and cmd in ODRIVE_CYCLIC_CMDS:
            raise ValueError(f"kicker.frame_id 0x{kick_id:03x} is ODrive node {node}'s {ODRIVE_CYCLIC_CMDS[cmd]} id "
                             f"({node} << 5 | 0x{cmd:03x}), which an ODrive at node {node} sends cyclically; choose an "
                             f"id whose low 5 bits are not 0x01 or 0x09, e.g. 0x{ODRIVE_KICK_ID:03x}")  # fmt: skip
        return self


class EmulatorConfig(_Strict):
    """The motor-controller emulator's own behaviour."""

    feedback_period_s: float = Field(0.01, ge=0, description="cyclic wheel feedback / encoder estimates period; 0: "
                                     "off (ODrive encoder_msg_rate_ms 0), ODrive nodes then answer RTR requests only")
    heartbeat_period_s: float = Field(0.05, gt=0)
    watchdog_s: float = Field(0.25, gt=0, description="device watchdog: no velocity command this long -> stop")
    max_motor_accel: float = Field(400.0, gt=0, description="motor speed slew [rad/s^2]")
