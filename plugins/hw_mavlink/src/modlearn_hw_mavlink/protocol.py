"""MAVLink on the wire: constants, the frame reader, and the motion-message encoders.

Message, command and enum numbers are from the MAVLink common message set
(https://mavlink.io/en/messages/common.html). Frames are MAVLink 2 (pymavlink's v20
``ardupilotmega`` dialect, which includes ``common``).

Frame conventions: modlearn's body velocity is x ahead, y left, omega counter-clockwise (FLU);
MAVLink's body frame is x ahead, y right, z down (FRD), so y and the yaw rate change sign.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from modlearn_hw_mavlink.config import ManualControlConfig, RcOverrideConfig

# message ids
MSG_HEARTBEAT = 0
MSG_SYS_STATUS = 1
MSG_ATTITUDE = 30
MSG_LOCAL_POSITION_NED = 32
MSG_MANUAL_CONTROL = 69
MSG_RC_CHANNELS_OVERRIDE = 70
MSG_COMMAND_LONG = 76
MSG_COMMAND_ACK = 77
MSG_SET_POSITION_TARGET_LOCAL_NED = 84
MSG_STATUSTEXT = 253

# MAV_CMD
CMD_DO_SET_MODE = 176
CMD_DO_SET_RELAY = 181
CMD_DO_SET_SERVO = 183
CMD_COMPONENT_ARM_DISARM = 400
CMD_SET_MESSAGE_INTERVAL = 511
FORCE_ARM_DISARM = 21196  #: MAV_CMD_COMPONENT_ARM_DISARM param2: force (MAVLink; the e-stop's forced disarm)
#: ArduPilot skips its arming checks only for this param2 (GCS.h ``magic_force_arm_value``); its
#: ``magic_force_disarm_value`` is 21196, as MAVLink's
ARDUPILOT_FORCE_ARM = 2989

# MAV_RESULT
RESULT_ACCEPTED = 0
RESULT_TEMPORARILY_REJECTED = 1
RESULT_DENIED = 2
RESULT_UNSUPPORTED = 3
RESULT_FAILED = 4
RESULT_IN_PROGRESS = 5
RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                5: "IN_PROGRESS", 6: "CANCELLED"}  # fmt: skip

# HEARTBEAT fields
MAV_TYPE_GROUND_ROVER = 10
MAV_TYPE_SURFACE_BOAT = 11
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_STATE_CRITICAL = 5
MAV_STATE_EMERGENCY = 6

# SET_POSITION_TARGET_LOCAL_NED
MAV_FRAME_BODY_NED = 8  #: velocities in the body frame (x ahead, y right), yaw rate about down
TM_X, TM_Y, TM_Z = 1, 2, 4  #: POSITION_TARGET_TYPEMASK ..._IGNORE bits
TM_VX, TM_VY, TM_VZ = 8, 16, 32
TM_AX, TM_AY, TM_AZ = 64, 128, 256
TM_FORCE = 512
TM_YAW = 1024
TM_YAW_RATE = 2048
#: velocity and yaw rate used; position, acceleration and yaw ignored (0x05C7)
TYPE_MASK_VELOCITY_YAW_RATE = TM_X | TM_Y | TM_Z | TM_AX | TM_AY | TM_AZ | TM_YAW

# RC_CHANNELS_OVERRIDE (https://mavlink.io/en/messages/common.html#RC_CHANNELS_OVERRIDE): "note carefully
# the semantic differences between the first 8 channels and the subsequent channels":
# chan1..8: UINT16_MAX = ignore, 0 = release back to the RC radio;
# chan9..18: 0 or UINT16_MAX = ignore, UINT16_MAX-1 = release.
RC_IGNORE = 0xFFFF  #: chan1..18: leave this channel alone
RC_IGNORE_HIGH = 0  #: chan9..18: also "ignore"
RC_RELEASE = 0  #: chan1..8: hand the channel back to the RC receiver
RC_RELEASE_HIGH = 0xFFFE  #: chan9..18: hand the channel back to the RC receiver
N_RC = 18


def rc_release_value(channel: int) -> int:
    """The value that releases RC ``channel`` (1..18) back to the RC radio."""
    return RC_RELEASE if channel <= 8 else RC_RELEASE_HIGH


def rc_meaning(channel: int, value: int) -> str:
    """``"ignore"``, ``"release"`` or ``"pwm"``: what ``value`` on RC ``channel`` (1..18) asks."""
    if channel <= 8:
        return "ignore" if value == RC_IGNORE else ("release" if value == RC_RELEASE else "pwm")
    return "ignore" if value in (RC_IGNORE, RC_IGNORE_HIGH) else ("release" if value == RC_RELEASE_HIGH else "pwm")


def _finite(name: str, *values: float) -> None:
    """Encoders refuse a non-finite value (``ValueError``) instead of mapping it: ``min(1.0, nan)``
    is 1.0, full stick."""
    for v in values:
        if not math.isfinite(float(v)):
            raise ValueError(f"{name}: non-finite value {v!r}")


def mavlink2() -> Any:
    """pymavlink's MAVLink 2 ``ardupilotmega`` dialect module (a superset of ``common``: ArduPilot
    streams its own messages, AHRS2, EKF_STATUS_REPORT, ..., which ``common`` cannot parse), or
    ``common`` where pymavlink was built without it."""
    try:
        from pymavlink.dialects.v20 import ardupilotmega as dialect
    except ImportError:
        from pymavlink.dialects.v20 import common as dialect
    return dialect


# --- motion encoders (pure functions, golden-tested) ---------------------------------------------


def position_target_fields(vx: float, vy: float, omega: float, *, strafe: bool = True) -> dict[str, Any]:
    """SET_POSITION_TARGET_LOCAL_NED fields for a body velocity (FLU in, FRD out).

    ``strafe=False`` (ArduPilot Rover) sends vy = 0: Rover's GUIDED takes velocity + yaw rate as
    ``set_desired_turn_rate_and_speed(rate, speed_dir * |(vx, vy)|)`` with ``speed_dir`` the sign
    of vx (Rover/GCS_MAVLink_Rover.cpp ``handle_set_position_target_local_ned``), so a lateral
    request would drive the vehicle ahead (or back) at its magnitude instead."""
    _finite("SET_POSITION_TARGET_LOCAL_NED", vx, vy, omega)
    return {"coordinate_frame": MAV_FRAME_BODY_NED, "type_mask": TYPE_MASK_VELOCITY_YAW_RATE,
            "x": 0.0, "y": 0.0, "z": 0.0, "vx": float(vx), "vy": -float(vy) if strafe else 0.0, "vz": 0.0,
            "afx": 0.0, "afy": 0.0, "afz": 0.0, "yaw": 0.0, "yaw_rate": -float(omega)}  # fmt: skip


# Rover's RC input channels are "angle" channels (Rover/radio.cpp ``set_control_channels``:
# ``channel_steer->set_angle(SERVO_MAX)``, ``channel_throttle->set_angle(100)``,
# ``channel_lateral->set_angle(100)``): their control_in is an integer in -high_in..high_in.
RC_HIGH_STEERING = 4500  #: centidegrees (SERVO_MAX)
RC_HIGH_THROTTLE = 100  #: percent
RC_HIGH_LATERAL = 100  #: percent
PILOT_STEER_DIR_UNCHANGED = 3  #: PILOT_STEER_TYPE that does not reverse the steering when backing up


def rc_control_in(pwm: int, rc: RcOverrideConfig, dz: int, high: int, reversed_: bool = False) -> int:
    """The vehicle's control_in of an angle channel, as ArduPilot's RC_Channel
    ``pwm_to_angle_dz_trim(dz, trim)`` computes it: the PWM clipped to pwm_min..pwm_max; above
    trim + dz: high * (pwm - (trim + dz)) / (max - (trim + dz)); below trim - dz:
    high * (pwm - (trim - dz)) / ((trim - dz) - min); otherwise 0. The division is C++ int32
    division (truncates toward zero); ``reversed_`` is RCn_REVERSED (the sign)."""
    r = max(rc.pwm_min, min(rc.pwm_max, int(pwm)))
    high_edge, low_edge = rc.pwm_trim + dz, rc.pwm_trim - dz
    if r > high_edge:
        num, den = high * (r - high_edge), rc.pwm_max - high_edge
    elif r < low_edge:
        num, den = high * (r - low_edge), low_edge - rc.pwm_min
    else:
        return 0
    q = abs(num) // den if num >= 0 else -(abs(num) // den)  # truncation toward zero
    return -q if reversed_ else q


def _pwm(fraction: float, rc: RcOverrideConfig, dz: int, high: int, reverse: bool) -> int:
    """The PWM whose control_in (:func:`rc_control_in`) is nearest ``fraction * high`` (clipped to
    full stick); 0 and anything that rounds to a control_in of 0 is the trim exactly."""
    _finite("RC_CHANNELS_OVERRIDE", fraction)
    target = max(-1.0, min(1.0, fraction)) * high
    k = round(target)
    if k == 0:
        return rc.pwm_trim
    side = (1 if k > 0 else -1) * (-1 if reverse else 1)  # which side of the trim the PWM is on
    edge = rc.pwm_trim + side * dz
    span = rc.pwm_max - edge if side > 0 else edge - rc.pwm_min
    d = -(-abs(k) * span // high)  # ceil: the smallest offset from the dead zone's edge that reaches |k|
    return min((edge + side * (d - 1), edge + side * d),
               key=lambda pwm: abs(rc_control_in(pwm, rc, dz, high, reverse) - target))  # fmt: skip


def rc_override_channels(vx: float, vy: float, omega: float, rc: RcOverrideConfig) -> list[int]:
    """The 18 RC_CHANNELS_OVERRIDE values: throttle (vx), lateral (right = -vy), steering
    (right = -omega); every other channel ignored. Each PWM makes the vehicle's control_in the
    asked fraction through its dead zone (``rc.*_dz``); with PILOT_STEER_TYPE 0 or 2
    (``rc.pilot_steer_type``) the vehicle negates the steering while its throttle control_in is
    negative (Rover/mode.cpp ``Mode::get_pilot_input``: ``steering_dir = is_negative(throttle_out)
    ? -1 : 1``), so it is sent negated then."""
    _finite("RC_CHANNELS_OVERRIDE", vx, vy, omega)
    ch = [RC_IGNORE] * 8 + [RC_IGNORE_HIGH] * 10
    throttle = _pwm(vx / rc.full_speed, rc, rc.throttle_dz, RC_HIGH_THROTTLE, rc.reverse_throttle)
    steering = -omega / rc.full_omega
    if (rc.pilot_steer_type != PILOT_STEER_DIR_UNCHANGED
            and rc_control_in(throttle, rc, rc.throttle_dz, RC_HIGH_THROTTLE, rc.reverse_throttle) < 0):  # fmt: skip
        steering = -steering
    ch[rc.throttle_channel - 1] = throttle
    ch[rc.lateral_channel - 1] = _pwm(-vy / rc.full_speed, rc, rc.lateral_dz, RC_HIGH_LATERAL, rc.reverse_lateral)
    ch[rc.steering_channel - 1] = _pwm(steering, rc, rc.steering_dz, RC_HIGH_STEERING, rc.reverse_steering)
    return ch


def rc_release_channels(rc: RcOverrideConfig) -> list[int]:
    """Our three channels released back to the RC radio, every other one ignored."""
    ch = [RC_IGNORE] * 8 + [RC_IGNORE_HIGH] * 10
    for c in (rc.throttle_channel, rc.lateral_channel, rc.steering_channel):
        ch[c - 1] = rc_release_value(c)
    return ch


def rc_pilot_input(channels: list[int], rc: RcOverrideConfig) -> tuple[int | None, int | None, int | None]:
    """ArduPilot Rover's side of an RC override (``rc`` describes the vehicle: its channels, PWM
    range, RCn_DZ, RCn_REVERSED and PILOT_STEER_TYPE): the throttle, lateral and steering
    control_in that MANUAL uses (None: the channel ignored or released). The steering is negated
    while the throttle is negative unless PILOT_STEER_TYPE is 3 (``Mode::get_pilot_input``; an
    ignored or released throttle counts as 0)."""

    def get(c: int, dz: int, high: int, reverse: bool) -> int | None:
        v = channels[c - 1]
        return rc_control_in(v, rc, dz, high, reverse) if rc_meaning(c, v) == "pwm" else None

    throttle = get(rc.throttle_channel, rc.throttle_dz, RC_HIGH_THROTTLE, rc.reverse_throttle)
    lateral = get(rc.lateral_channel, rc.lateral_dz, RC_HIGH_LATERAL, rc.reverse_lateral)
    steering = get(rc.steering_channel, rc.steering_dz, RC_HIGH_STEERING, rc.reverse_steering)
    if steering is not None and throttle is not None and throttle < 0 \
            and rc.pilot_steer_type != PILOT_STEER_DIR_UNCHANGED:  # fmt: skip
        steering = -steering
    return throttle, lateral, steering


def rc_body_velocity(channels: list[int], rc: RcOverrideConfig) -> tuple[float | None, float | None, float | None]:
    """The body velocity a vehicle described by ``rc`` drives for an RC override (None: channel
    ignored or released): :func:`rc_pilot_input` scaled by full stick (an omni frame takes the
    steering as its yaw, positive clockwise)."""
    t, lat, st = rc_pilot_input(channels, rc)
    return (None if t is None else t / RC_HIGH_THROTTLE * rc.full_speed,
            None if lat is None else -lat / RC_HIGH_LATERAL * rc.full_speed,
            None if st is None else -st / RC_HIGH_STEERING * rc.full_omega)  # fmt: skip


def _axis(fraction: float) -> int:
    _finite("MANUAL_CONTROL", fraction)
    return int(round(max(-1.0, min(1.0, fraction)) * 1000))


def manual_control_axes(vx: float, vy: float, omega: float, mc: ManualControlConfig) -> dict[str, int]:
    """MANUAL_CONTROL x, y, z, r for a body velocity (y right, r clockwise)."""
    fwd, lat, yaw = _axis(vx / mc.full_speed), _axis(-vy / mc.full_speed), _axis(-omega / mc.full_omega)
    if mc.forward_axis == "x":
        return {"x": fwd, "y": lat, "z": 0, "r": yaw}
    return {"x": 0, "y": lat, "z": fwd, "r": yaw}


def manual_control_velocity(msg: Any, mc: ManualControlConfig) -> tuple[float, float, float]:
    fwd = msg.x if mc.forward_axis == "x" else msg.z
    return fwd / 1000 * mc.full_speed, -msg.y / 1000 * mc.full_speed, -msg.r / 1000 * mc.full_omega


# --- frame conversions -----------------------------------------------------------------------------


def ned_to_body(vn: float, ve: float, yaw: float, yawspeed: float) -> tuple[float, float, float]:
    """NED ground velocity and yaw (ATTITUDE) -> modlearn body velocity (FLU)."""
    c, s = math.cos(yaw), math.sin(yaw)
    fwd, right = c * vn + s * ve, -s * vn + c * ve
    return fwd, -right, -yawspeed


def body_to_ned(vx: float, vy: float, yaw: float) -> tuple[float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    right = -vy
    return c * vx - s * right, s * vx + c * right


# --- the frame reader ------------------------------------------------------------------------------


@dataclass
class Bad:
    """A rejected piece of input: ``reason`` is a counter key."""

    reason: str
    size: int


class FrameReader:
    """Parses MAVLink 2/1 frames out of received bytes without ever losing a later good frame.

    pymavlink's parser, on a frame whose CRC fails, skips the whole length its (corrupt) header
    announced, which can swallow the good frames after it. Here a bad frame makes the reader
    rescan from the byte after its start marker; with ``datagrams=True`` (UDP) every datagram is
    parsed on its own, and a frame cut off by the datagram's end is counted as truncated and the
    rest of the datagram rescanned, so a short or garbage datagram never joins the next one. A
    stream (serial, TCP) keeps an incomplete frame until more bytes come.
    """

    def __init__(self, *, datagrams: bool) -> None:
        mod = mavlink2()
        self.mav = mod.MAVLink(None)
        self.mav.robust_parsing = True
        self.datagrams = datagrams
        self.buf = bytearray()

    def feed(self, data: bytes) -> list[Any]:
        """Messages and :class:`Bad` items found in ``data`` (for a stream, with what was left
        of the previous call)."""
        out: list[Any] = []
        mav = self.mav
        buf = self.buf
        buf.extend(data)
        pos, n = 0, len(buf)
        while pos < n:
            mav.buf = bytearray(buf[pos:])
            mav.buf_index = 0
            mav.expected_length = 8  # HEADER_LEN_V1 + 2, as pymavlink starts
            try:
                m = mav.parse_char(b"")
            except Exception:  # a parser error must not end the reader
                out.append(Bad("parser_error", n - pos))
                pos = n
                break
            used = n - pos if not mav.buf else mav.buf_index
            if m is None:
                if not self.datagrams:
                    break  # wait for the rest of the frame
                out.append(Bad("truncated", n - pos))
                pos += 1  # the datagram ended inside a frame: rescan after its start marker
                continue
            if m.get_type() == "BAD_DATA":
                reason = str(getattr(m, "reason", ""))
                if reason.startswith("Bad prefix"):
                    out.append(Bad("garbage", used))
                    pos += max(used, 1)
                    continue
                key = "bad_crc" if "CRC" in reason else ("unknown_message" if "unknown" in reason else "bad_frame")
                out.append(Bad(key, used))
                pos += 1  # rescan from the byte after this frame's start marker
                continue
            if m.get_type().startswith("UNKNOWN_"):  # an unknown id: no CRC_EXTRA, so its CRC was never checked
                out.append(Bad("unknown_message", used))
                pos += 1  # rescan: it may be garbage in front of a good frame
                continue
            out.append(m)
            pos += max(used, 1)
        self.buf = bytearray() if self.datagrams else bytearray(buf[pos:])
        return out


def open_connection(connection: str, *, baud: int, source_system: int, source_component: int) -> Any:
    """A pymavlink ``mavutil`` connection speaking MAVLink 2 with ``source_system/component``."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(connection, baud=baud, source_system=source_system,
                                      source_component=source_component, autoreconnect=False)  # fmt: skip
    mod = mavlink2()
    conn.mav = mod.MAVLink(conn, srcSystem=source_system, srcComponent=source_component)
    conn.mav.robust_parsing = True
    conn.WIRE_PROTOCOL_VERSION = "2.0"
    conn.first_byte = False
    return conn


def is_datagram(conn: Any) -> bool:
    from pymavlink import mavutil

    return isinstance(conn, mavutil.mavudp)
