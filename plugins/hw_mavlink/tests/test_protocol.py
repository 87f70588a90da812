"""Golden vectors of the motion encoders, mode numbers, frame conversions and the frame reader."""

from __future__ import annotations

import math

import pytest
from modlearn_hw_mavlink import protocol as p
from modlearn_hw_mavlink.config import ManualControlConfig, MavlinkDriveConfig, RcOverrideConfig
from modlearn_hw_mavlink.modes import drive_mode, hold_mode, mode_name, resolve_mode
from pydantic import ValidationError


def test_position_target_is_body_velocity_and_yaw_rate():
    f = p.position_target_fields(0.3, 0.2, 1.0)
    assert f["coordinate_frame"] == 8  # MAV_FRAME_BODY_NED
    assert f["type_mask"] == 0x05C7 == 1479
    m = f["type_mask"]
    assert m & (p.TM_X | p.TM_Y | p.TM_Z) == 7 and m & (p.TM_AX | p.TM_AY | p.TM_AZ) == 448 and m & p.TM_YAW
    assert not m & (p.TM_VX | p.TM_VY | p.TM_VZ | p.TM_YAW_RATE | p.TM_FORCE)
    assert (f["vx"], f["vy"], f["vz"], f["yaw_rate"]) == (0.3, -0.2, 0.0, -1.0)  # FLU -> FRD


def test_rc_override_channels():
    rc = RcOverrideConfig()  # throttle 3, lateral 4, steering 1; 1100/1500/1900; 1.2 m/s, 3 rad/s
    ch = p.rc_override_channels(0.6, 0.3, -1.5, rc)
    assert len(ch) == 18
    assert ch[2] == 1700  # throttle: +half
    assert ch[3] == 1400  # lateral: 0.3 m/s left = a quarter to the left
    assert ch[0] == 1700  # steering: clockwise (right) half
    assert ch[1] == ch[4] == ch[7] == 0xFFFF and ch[8:] == [0] * 10
    vx, vy, w = p.rc_body_velocity(ch, rc)
    assert (vx, vy, w) == pytest.approx((0.6, 0.3, -1.5))
    # saturation at full stick, reversal, and release
    assert p.rc_override_channels(9.0, 0, 0, rc)[2] == 1900
    assert p.rc_override_channels(-9.0, 0, 0, rc)[2] == 1100
    rev = RcOverrideConfig(reverse_throttle=True)
    assert p.rc_override_channels(0.6, 0, 0, rev)[2] == 1300
    rel = p.rc_release_channels(rc)
    assert rel[0] == rel[2] == rel[3] == 0 and rel[1] == 0xFFFF


def test_rc_channels_must_differ():
    with pytest.raises(ValidationError, match="must differ"):
        RcOverrideConfig(lateral_channel=3)


def test_manual_control_axes():
    mc = ManualControlConfig()
    assert p.manual_control_axes(0.6, -0.6, 1.5, mc) == {"x": 500, "y": 500, "z": 0, "r": -500}
    assert p.manual_control_axes(0.6, 0, 0, ManualControlConfig(forward_axis="z"))["z"] == 500
    assert p.manual_control_axes(99, 0, 0, mc)["x"] == 1000


def test_frames_round_trip():
    for yaw in (0.0, 0.7, -2.5):
        vn, ve = p.body_to_ned(0.4, -0.3, yaw)
        assert p.ned_to_body(vn, ve, yaw, -1.2) == pytest.approx((0.4, -0.3, 1.2))
    vn, ve = p.body_to_ned(0.0, 1.0, 0.0)  # left while facing north = west
    assert (vn, ve) == pytest.approx((0.0, -1.0))


def test_modes():
    assert resolve_mode("ardupilot_rover", "guided").custom_mode == 15
    assert resolve_mode("ardupilot_rover", "MANUAL").param2 == 0
    assert resolve_mode("ardupilot_rover", 4).name == "HOLD"
    off = resolve_mode("px4", "OFFBOARD")
    assert (off.param2, off.param3, off.custom_mode) == (6, 0, 6 << 16)
    loiter = resolve_mode("px4", "AUTO.LOITER")
    assert (loiter.param2, loiter.param3, loiter.custom_mode) == (4, 3, (4 << 16) | (3 << 24))
    assert mode_name("px4", loiter.custom_mode) == "AUTO.LOITER"
    with pytest.raises(ValueError):
        resolve_mode("ardupilot_rover", "OFFBOARD")
    cfg = MavlinkDriveConfig()
    assert drive_mode(cfg).name == "MANUAL" and hold_mode(cfg).name == "HOLD"
    assert drive_mode(MavlinkDriveConfig(motion="guided_velocity")).name == "GUIDED"
    assert drive_mode(MavlinkDriveConfig(firmware="px4", motion="guided_velocity")).name == "OFFBOARD"


def test_config_errors():
    with pytest.raises(ValidationError, match="connection"):
        MavlinkDriveConfig(connection="127.0.0.1:14550")
    with pytest.raises(ValidationError, match="unknown ArduPilot Rover mode"):
        MavlinkDriveConfig(drive_mode="OFFBOARD")
    MavlinkDriveConfig(connection="/dev/ttyACM0", baud=921600)


def _frames():
    mod = p.mavlink2()
    enc = mod.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = bytes(enc.heartbeat_encode(10, 3, 129, 0, 4).pack(enc))
    att = bytes(enc.attitude_encode(1, 0, 0, 0.5, 0, 0, 0.1).pack(enc))
    return hb, att


def _kinds(items):
    return [x.reason if isinstance(x, p.Bad) else x.get_type() for x in items]


def test_reader_keeps_good_frames_after_bad_ones():
    hb, att = _frames()
    r = p.FrameReader(datagrams=True)
    assert _kinds(r.feed(hb)) == ["HEARTBEAT"]
    bad = bytearray(att)
    bad[12] ^= 0xFF
    assert _kinds(r.feed(bytes(bad) + hb)) == ["bad_crc", "garbage", "HEARTBEAT"]
    # a start marker announcing 255 bytes must not swallow the frame after it
    assert _kinds(r.feed(b"\xfd\xff\x00\x00" + hb))[-1] == "HEARTBEAT"
    assert "truncated" in _kinds(r.feed(att[:-4]))
    assert _kinds(r.feed(hb)) == ["HEARTBEAT"]  # nothing of the truncated datagram is left over
    assert _kinds(r.feed(b"\x00" * 40 + att)) == ["garbage", "ATTITUDE"]


def test_stream_reader_waits_for_the_rest_of_a_frame():
    hb, att = _frames()
    s = p.FrameReader(datagrams=False)
    assert s.feed(hb[:5]) == []
    assert _kinds(s.feed(hb[5:] + att)) == ["HEARTBEAT", "ATTITUDE"]
    bad = bytearray(att)
    bad[-1] ^= 0xFF
    assert _kinds(s.feed(bytes(bad) + hb))[-1] == "HEARTBEAT"
    assert math.isclose(s.feed(att)[0].yaw, 0.5, rel_tol=1e-6)
