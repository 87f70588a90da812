"""Config models of the MAVLink drive and its fake vehicle (pydantic only; no pymavlink here)."""

from __future__ import annotations

from typing import Any, Literal

from modlearn import ComponentConfig, StrictModel
from modlearn.hardware import DriveLimits
from pydantic import Field, field_validator, model_validator

Firmware = Literal["ardupilot_rover", "px4"]
Motion = Literal["rc_override", "manual_control", "guided_velocity"]
FaultAction = Literal["zero", "hold", "disarm", "hold_disarm"]

CONNECTION_PREFIXES = ("udpout:", "udpin:", "udp:", "tcp:", "tcpin:", "/dev/", "COM")


_Strict = StrictModel  # modlearn's one strict config base: unknown keys rejected, frozen


class LimitsConfig(DriveLimits):
    """Command limits applied in ``write()`` before a motion message is encoded."""


#: ArduPilot Rover PILOT_STEER_TYPE (Rover/mode.cpp ``Mode::get_pilot_input``): 0 default and 2 "direction
#: reversed when backing up" negate the steering input while the throttle input is negative; 3 "direction
#: unchanged when backing up" passes it through; 1 "two paddles" reads the two channels as left and right
#: throttle, which an omni drive cannot use.
PILOT_STEER_TYPES = (0, 2, 3)
#: Rover's default RCn_DZ of its throttle and steering channels (Rover/radio.cpp ``init_rc_in``:
#: ``channel_steer->set_default_dead_zone(30)``, ``channel_throttle->set_default_dead_zone(30)``); the
#: lateral channel keeps RC_Channel's default 0.
ROVER_DEFAULT_DZ = 30
#: RC channels ArduPilot has, and takes from RC_CHANNELS_OVERRIDE (libraries/RC_Channel/RC_Channel.h
#: ``NUM_RC_CHANNELS 16``; GCS_Common.cpp ``handle_rc_channels_override`` reads chan1_raw..chan16_raw)
ARDUPILOT_RC_CHANNELS = 16


def check_pilot_steer_type(v: int, where: str) -> int:
    if v == 1:
        raise ValueError(f"{where}: PILOT_STEER_TYPE 1 (two paddles) reads the steering and throttle channels as "
                         "left and right throttle, which this drive cannot command; set PILOT_STEER_TYPE 0, 2 or 3 "
                         "on the vehicle and here")  # fmt: skip
    if v not in PILOT_STEER_TYPES:
        raise ValueError(f"{where}: PILOT_STEER_TYPE {v} unknown: ArduPilot Rover has 0 (default), 1 (two paddles), "
                         "2 (direction reversed when backing up), 3 (direction unchanged when backing up)")  # fmt: skip
    return v


def _dz(channel: str, default: int) -> Any:
    return Field(default, ge=0, le=500, description=f"the vehicle's RCn_DZ of the {channel} channel [us] (Rover "
                 f"default {default}: Rover/radio.cpp init_rc_in" + (" set_default_dead_zone(30))"
                                                                     if default else "; RC_Channel DZ default 0)"))


class RoverRcParameters(_Strict):
    """The vehicle's parameters an RC override depends on: the drive's RC settings say what it
    assumes (``rc``), the fake vehicle's what it has (``emulator``)."""

    pilot_steer_type: int = Field(0, description="the vehicle's PILOT_STEER_TYPE: 0 (ArduPilot's default) or 2 "
                                  "reverse the steering input while the throttle input is negative, so the drive "
                                  "negates it then; 3 leaves it; 1 (two paddles) is refused (Rover/mode.cpp "
                                  "Mode::get_pilot_input)")  # fmt: skip
    throttle_dz: int = _dz("throttle", ROVER_DEFAULT_DZ)
    steering_dz: int = _dz("steering", ROVER_DEFAULT_DZ)
    lateral_dz: int = _dz("lateral", 0)

    @field_validator("pilot_steer_type")
    @classmethod
    def _steer_type(cls, v: int) -> int:
        return check_pilot_steer_type(v, "pilot_steer_type")


class RcOverrideConfig(RoverRcParameters):
    """RC_CHANNELS_OVERRIDE in a manual-style mode (ArduPilot Rover MANUAL on an omni frame).

    ArduPilot Rover reads steering from RCMAP_ROLL (default channel 1), throttle from
    RCMAP_THROTTLE (3) and lateral from RCMAP_YAW (4) (Rover/radio.cpp ``set_control_channels``;
    https://ardupilot.org/rover/docs/common-rcmap.html). MANUAL is open loop: full stick is the
    speed the vehicle reaches at full throttle, measured on the robot (``full_speed``,
    ``full_omega``). Rover steering and lateral are positive to the right; modlearn's vy and
    omega are positive to the left / counter-clockwise, so they are negated (``reverse_*`` flips
    a channel on top of that, as the vehicle's RCn_REVERSED does).

    The PWM is chosen so that the vehicle's ``control_in`` of each channel is the asked fraction:
    ArduPilot's RC_Channel ``pwm_to_angle_dz_trim`` leaves a dead zone of RCn_DZ around the trim
    (``*_dz``, Rover's defaults 30/30/0), and Rover's ``Mode::get_pilot_input`` reverses the steering
    while the throttle is negative unless PILOT_STEER_TYPE is 3 (``pilot_steer_type``). Both must
    be the vehicle's values."""

    throttle_channel: int = Field(3, ge=1, le=18)
    lateral_channel: int = Field(4, ge=1, le=18)
    steering_channel: int = Field(1, ge=1, le=18)
    pwm_min: int = Field(1100, ge=800, le=2200)
    pwm_trim: int = Field(1500, ge=800, le=2200)
    pwm_max: int = Field(1900, ge=800, le=2200)
    full_speed: float = Field(1.2, gt=0, description="vx or vy at full stick [m/s]")
    full_omega: float = Field(3.0, gt=0, description="omega at full steering [rad/s]")
    reverse_throttle: bool = False
    reverse_lateral: bool = False
    reverse_steering: bool = False

    @model_validator(mode="after")
    def _check(self) -> RcOverrideConfig:
        chans = (self.throttle_channel, self.lateral_channel, self.steering_channel)
        if len(set(chans)) != 3:
            raise ValueError(f"throttle, lateral and steering channels must differ, got {chans}")
        if not self.pwm_min < self.pwm_trim < self.pwm_max:
            raise ValueError("need pwm_min < pwm_trim < pwm_max")
        for name in ("throttle_dz", "steering_dz", "lateral_dz"):
            dz = getattr(self, name)
            if not (self.pwm_min < self.pwm_trim - dz and self.pwm_trim + dz < self.pwm_max):
                raise ValueError(f"rc.{name} {dz}: the dead zone must leave room between pwm_min and pwm_max "
                                 f"({self.pwm_min}..{self.pwm_trim}..{self.pwm_max})")  # fmt: skip
        return self


class ManualControlConfig(_Strict):
    """MANUAL_CONTROL (joystick axes, -1000..1000) for firmware whose manual input has a lateral
    axis. MAVLink's convention is x forward (pitch stick), y right (roll stick), r yaw (clockwise),
    z thrust (https://mavlink.io/en/messages/common.html#MANUAL_CONTROL). ``forward_axis: z`` puts
    the forward speed on the thrust axis instead (a throttle-stick drive). ArduPilot Rover maps
    only y to steering and z to throttle (Rover/GCS_Mavlink.cpp ``handle_manual_control_axes``),
    so MANUAL_CONTROL cannot strafe there: use ``rc_override``."""

    forward_axis: Literal["x", "z"] = "x"
    full_speed: float = Field(1.2, gt=0, description="vx or vy at full stick [m/s]")
    full_omega: float = Field(3.0, gt=0, description="omega at full yaw stick [rad/s]")


class KickerConfig(_Strict):
    """The kick: MAV_CMD_DO_SET_SERVO (183) on an output, or MAV_CMD_DO_SET_RELAY (181) on a
    relay, switched on for ``pulse_s`` and off again; a kick counts when the vehicle ACKs it."""

    method: Literal["servo", "relay"] = "servo"
    output: int = Field(9, ge=1, le=32, description="servo output number (SERVOn), for 'servo'")
    pwm_on: int = Field(1900, ge=500, le=2500)
    pwm_off: int = Field(1100, ge=500, le=2500)
    relay: int = Field(0, ge=0, le=15, description="relay number, for 'relay'")
    pulse_s: float = Field(0.05, gt=0, le=2.0)
    min_interval_s: float = Field(0.5, ge=0, description="at most one kick per this many seconds")


class VehicleConfig(RoverRcParameters):
    """The fake vehicle (``make_emulator``, tests): an autopilot that integrates the commanded
    body velocity with limits and reports it back as telemetry."""

    system_id: int | None = Field(None, ge=1, le=255, description="default: the drive's target_system")
    component_id: int | None = Field(None, ge=1, le=255, description="default: the drive's target_component")
    heartbeat_period_s: float = Field(1.0, gt=0)
    telemetry_period_s: float = Field(0.02, gt=0, description="ATTITUDE + LOCAL_POSITION_NED period")
    setpoint_timeout_s: float = Field(0.5, gt=0, description="no motion message this long: the vehicle stops")
    max_speed: float = Field(2.0, gt=0)
    max_omega: float = Field(6.0, gt=0)
    max_accel: float = Field(6.0, gt=0)
    max_angular_accel: float = Field(30.0, gt=0)
    guided_strafes: bool | None = Field(
        None, description="GUIDED/OFFBOARD body velocity moves sideways (default: px4 yes, ardupilot_rover no)"
    )
    battery_v: float = Field(12.6, gt=0)


class MavlinkDriveConfig(ComponentConfig):
    """The MAVLink drive: link, ids, firmware and motion mode, limits, kicker, safety timings."""

    connection: str = Field("udpin:127.0.0.1:14550", description="pymavlink connection string or serial device "
                            "(default: listen where SITL/MAVProxy --out and mavlink-router send; bare SITL: "
                            "tcp:127.0.0.1:5760)")  # fmt: skip
    baud: int = Field(57600, gt=0, description="serial baud rate")
    source_system: int = Field(255, ge=1, le=255, description="our system id (the vehicle's SYSID_MYGCS)")
    source_component: int = Field(191, ge=0, le=255, description="our component id (191: onboard computer)")
    target_system: int = Field(1, ge=1, le=255)
    target_component: int = Field(1, ge=0, le=255)
    firmware: Firmware = "ardupilot_rover"
    motion: Motion = Field("rc_override", description="how (vx, vy, omega) is sent; see the README")
    drive_mode: str | int | None = Field(None, description="mode while ACTIVE (default: per firmware and motion)")
    hold_mode: str | int | None = Field(None, description="mode of a stop (default: HOLD / AUTO.LOITER)")
    arm: bool = Field(True, description="arm on activate")
    disarm_on_deactivate: bool = True
    hold_on_deactivate: bool = True
    on_heartbeat_loss: FaultAction = Field("hold_disarm", description="after the zero setpoint")
    on_stall: FaultAction = Field("zero", description="control loop stalled: zero setpoint, then this")
    limits: LimitsConfig = LimitsConfig()
    rc: RcOverrideConfig = RcOverrideConfig()
    manual_control: ManualControlConfig = ManualControlConfig()
    kicker: KickerConfig = KickerConfig()
    heartbeat_period_s: float = Field(1.0, gt=0, description="our HEARTBEAT period")
    heartbeat_timeout_s: float = Field(3.0, gt=0, description="no vehicle heartbeat this long: stop, DEAD")
    watchdog_s: float = Field(0.2, gt=0, description="no write() this long: zero setpoint (re-sent)")
    startup_timeout_s: float = Field(3.0, gt=0, description="activate() waits this long for a heartbeat")
    command_timeout_s: float = Field(0.5, gt=0, description="COMMAND_ACK wait per attempt")
    command_retries: int = Field(2, ge=0, description="re-sends of an unacknowledged command")
    confirm_timeout_s: float = Field(2.5, gt=0, description="the vehicle's HEARTBEAT must show an accepted mode/arming this soon")
    telemetry_rate_hz: float = Field(30.0, ge=0, description="requested ATTITUDE/LOCAL_POSITION_NED rate; 0: none")
    battery_min_v: float = Field(0.0, ge=0, description="below this: DEGRADED (0: no check)")
    statustext_severity: int = Field(3, ge=0, le=7, description="STATUSTEXT at or below this severity is an error")
    estop_repeats: int = Field(3, ge=1, description="each sending of the e-stop's forced disarm is this many messages")
    estop_timeout_s: float = Field(2.5, gt=0, description="the vehicle has not confirmed an e-stop this long: DEAD "
                                   "(the forced disarm is re-sent every 0.2 s until a HEARTBEAT shows it disarmed)")  # fmt: skip
    emulator: VehicleConfig = Field(VehicleConfig(), description="the fake vehicle of --emulate")

    @field_validator("connection")
    @classmethod
    def _connection(cls, v: str) -> str:
        if not v.startswith(CONNECTION_PREFIXES):
            raise ValueError(f"connection {v!r}: expected udpout:/udpin:/udp:/tcp:/tcpin:HOST:PORT or a serial device")
        return v

    @model_validator(mode="after")
    def _modes(self) -> MavlinkDriveConfig:
        from modlearn_hw_mavlink.modes import resolve_mode

        for m in (self.drive_mode, self.hold_mode):
            if m is not None:
                resolve_mode(self.firmware, m)
        if self.firmware == "ardupilot_rover" and self.motion == "manual_control":
            raise ValueError("motion: manual_control cannot strafe on ardupilot_rover: Rover reads MANUAL_CONTROL y as "
                             "steering and z as throttle and has no lateral axis (Rover/GCS_Mavlink.cpp "
                             "handle_manual_control_axes); use motion: rc_override with rc.lateral_channel")  # fmt: skip
        rc_chans = {"throttle": self.rc.throttle_channel, "lateral": self.rc.lateral_channel,
                    "steering": self.rc.steering_channel}  # fmt: skip
        over = {k: c for k, c in rc_chans.items() if c > ARDUPILOT_RC_CHANNELS}
        if self.firmware == "ardupilot_rover" and self.motion == "rc_override" and over:
            raise ValueError(f"rc channel(s) {over}: ArduPilot overrides RC channels 1..{ARDUPILOT_RC_CHANNELS} only "
                             "(GCS_Common.cpp handle_rc_channels_override reads chan1..chan16; RC_Channel.h "
                             "NUM_RC_CHANNELS 16), so chan17/chan18 of RC_CHANNELS_OVERRIDE would be ignored")  # fmt: skip
        if self.kicker.method == "servo" and self.kicker.pwm_on == self.kicker.pwm_off:
            raise ValueError("kicker.pwm_on equals kicker.pwm_off")
        return self
