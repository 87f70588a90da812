"""Golden vectors of the motion encoders, mode numbers, frame conversions and the frame reader."""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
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
    rc = RcOverrideConfig()  # throttle 3, lateral 4, steering 1; 1100/1500/1900; DZ 30/0/30; 1.2 m/s, 3 rad/s
    ch = p.rc_override_channels(0.6, 0.3, -1.5, rc)
    assert len(ch) == 18
    assert ch[2] == 1715  # throttle +50 %: trim + DZ + 0.5 * (1900 - 1530) = 1530 + 185
    assert ch[3] == 1400  # lateral 0.3 m/s left = 25 % to the left, no dead zone: 1500 - 0.25 * 400
    assert ch[0] == 1715  # steering clockwise (right) half: +2250 cd = 1530 + 185
    assert ch[1] == ch[4] == ch[7] == 0xFFFF and ch[8:] == [0] * 10
    vx, vy, w = p.rc_body_velocity(ch, rc)
    assert (vx, vy, w) == pytest.approx((0.6, 0.3, -1.5))
    # saturation at full stick, zero at the trim exactly, reversal, and release
    assert p.rc_override_channels(9.0, 0, 0, rc)[2] == 1900
    assert p.rc_override_channels(-9.0, 0, 0, rc)[2] == 1100
    assert p.rc_override_channels(0.0, 0.0, 0.0, rc)[:4] == [1500, 0xFFFF, 1500, 1500]
    rev = RcOverrideConfig(reverse_throttle=True)
    assert p.rc_override_channels(0.6, 0, 0, rev)[2] == 1285  # 1470 - 185: RC3_REVERSED reads it as +50 %
    rel = p.rc_release_channels(rc)
    assert rel[0] == rel[2] == rel[3] == 0 and rel[1] == 0xFFFF


def test_control_in_is_ardupilots_pwm_to_angle_dz_trim():
    """Hand-computed from RC_Channel::pwm_to_angle_dz_trim (trim 1500, min 1100, max 1900; C++
    int32 division truncates toward zero)."""
    rc = RcOverrideConfig()
    cases = [  # (pwm, dz, high_in, control_in)
        (1600, 30, 100, 18),  # 100 * (1600 - 1530) / 370 = 18.9
        (1400, 30, 100, -18),  # 100 * (1400 - 1470) / 370 = -18.9, toward zero
        (1520, 30, 100, 0), (1480, 30, 100, 0), (1530, 30, 100, 0),  # inside / on the dead zone's edge
        (1531, 30, 4500, 12),  # 4500 * 1 / 370 = 12.2
        (1600, 30, 4500, 851),  # 4500 * 70 / 370 = 851.4
        (1600, 0, 100, 25),  # no dead zone: 100 * 100 / 400
        (1900, 30, 4500, 4500), (1100, 30, 4500, -4500), (2100, 30, 100, 100), (900, 30, 100, -100),  # clipped
    ]  # fmt: skip
    for pwm, dz, high, want in cases:
        assert p.rc_control_in(pwm, rc, dz, high) == want, (pwm, dz, high)
    assert p.rc_control_in(1600, rc, 30, 100, reversed_=True) == -18  # RCn_REVERSED


def test_encoder_hits_the_control_in_through_the_dead_zone():
    rc = RcOverrideConfig()
    # 25 % throttle: 92.5 us past the edge; 1622 would read 24 (100 * 92 / 370 = 24.9), 1623 reads 25
    assert p.rc_override_channels(0.3, 0, 0, rc)[2] == 1623
    assert p.rc_override_channels(0.01, 0, 0, rc)[2] == 1534  # 0.83 % -> 1 %: 100 * 4 / 370 = 1.08
    assert p.rc_override_channels(0.005, 0, 0, rc)[2] == 1500  # 0.42 % rounds to 0: the trim
    # a vehicle without a dead zone: the plain linear map
    assert p.rc_override_channels(0.6, 0, 0, RcOverrideConfig(throttle_dz=0))[2] == 1700


@pytest.mark.parametrize("steer_type, steering", [(0, 1715), (2, 1715), (3, 1285)])
def test_steering_is_sent_negated_while_reversing_unless_pilot_steer_type_3(steer_type, steering):
    """vx -0.6 m/s, omega +1.5 rad/s (counter-clockwise, steering -2250 cd). ArduPilot
    (Rover/mode.cpp Mode::get_pilot_input) with PILOT_STEER_TYPE 0/2 reads the steering negated
    while the throttle control_in is negative, so the drive sends +2250 cd (1715) to get -2250."""
    rc = RcOverrideConfig(pilot_steer_type=steer_type)
    ch = p.rc_override_channels(-0.6, 0, 1.5, rc)
    assert ch[2] == 1285 and ch[0] == steering  # throttle -50 %: 1470 - 185
    assert p.rc_pilot_input(ch, rc) == (-50, 0, -2250)  # what the vehicle's MANUAL uses
    assert p.rc_body_velocity(ch, rc) == pytest.approx((-0.6, 0.0, 1.5))
    # a throttle inside its dead zone is not negative: no reversal
    assert p.rc_override_channels(-0.005, 0, 1.5, rc)[0] == 1285


def test_pilot_steer_type_and_dead_zone_checks():
    with pytest.raises(ValidationError, match="PILOT_STEER_TYPE 1 \\(two paddles\\)"):
        RcOverrideConfig(pilot_steer_type=1)
    with pytest.raises(ValidationError, match="PILOT_STEER_TYPE 7 unknown"):
        RcOverrideConfig(pilot_steer_type=7)
    with pytest.raises(ValidationError, match="rc.steering_dz 400: the dead zone must leave room"):
        RcOverrideConfig(steering_dz=400)
    from modlearn_hw_mavlink.config import VehicleConfig

    with pytest.raises(ValidationError, match="pilot_steer_type: PILOT_STEER_TYPE 1"):
        VehicleConfig(pilot_steer_type=1)
    v = VehicleConfig()
    assert (v.pilot_steer_type, v.throttle_dz, v.steering_dz, v.lateral_dz) == (0, 30, 30, 0)  # ArduPilot's defaults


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


@given(throttle=st.integers(1, 18), lateral=st.integers(1, 18), steering=st.integers(1, 18),
       firmware=st.sampled_from(["ardupilot_rover", "px4"]))
def test_rc_channels_above_16_are_refused_on_ardupilot(throttle, lateral, steering, firmware):
    """ArduPilot takes chan1..chan16 of RC_CHANNELS_OVERRIDE (NUM_RC_CHANNELS 16): a drive on channel
    17 or 18 would send overrides the vehicle never reads. MAVLink (and PX4) have 18."""
    chans = (throttle, lateral, steering)
    assume(len(set(chans)) == 3)
    rc = {"throttle_channel": throttle, "lateral_channel": lateral, "steering_channel": steering}
    if firmware == "ardupilot_rover" and max(chans) > 16:
        with pytest.raises(ValidationError, match="ArduPilot overrides RC channels 1..16 only"):
            MavlinkDriveConfig(firmware=firmware, rc=rc)
    else:
        assert MavlinkDriveConfig(firmware=firmware, rc=rc).rc.throttle_channel == throttle
