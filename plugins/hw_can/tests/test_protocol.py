"""Golden byte vectors of both profiles, DBC round trips, frame classification."""

from __future__ import annotations

import math

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError
from modlearn_hw_can.config import CanDriveConfig, KickerConfig, ODriveConfig
from modlearn_hw_can.protocol import DEVICE, HOST, GenericCodec, Ignored, ODriveCodec, load_dbc


def odrive(**kw) -> ODriveCodec:
    return ODriveCodec(CanDriveConfig(profile="odrive", odrive=ODriveConfig(node_ids=(0, 1, 2)), **kw))


def test_odrive_set_input_vel_golden():
    codec = odrive()
    msg = codec.frame(1, "Set_Input_Vel", {"Input_Vel": -2.5, "Input_Torque_FF": 0.25})
    assert msg.arbitration_id == 0x02D and not msg.is_extended_id
    assert bytes(msg.data) == bytes.fromhex("00 00 20 c0 00 00 80 3e")


def test_odrive_command_ids_are_node_shift_5_or_cmd():
    codec = odrive()
    ids = {name: codec.frame(2, name, sig).arbitration_id for name, sig in [
        ("Heartbeat", {"Axis_Error": 0, "Axis_State": 8, "Procedure_Result": 0, "Trajectory_Done_Flag": 0}),
        ("Estop", {}), ("Set_Axis_State", {"Axis_Requested_State": 8}),
        ("Get_Encoder_Estimates", {"Pos_Estimate": 0.0, "Vel_Estimate": 0.0}),
        ("Set_Controller_Mode", {"Control_Mode": 2, "Input_Mode": 1}),
        ("Set_Input_Vel", {"Input_Vel": 0.0, "Input_Torque_FF": 0.0}), ("Clear_Errors", {"Identify": 0}),
    ]}  # fmt: skip
    assert ids == {"Heartbeat": 0x41, "Estop": 0x42, "Set_Axis_State": 0x47, "Get_Encoder_Estimates": 0x49,
                   "Set_Controller_Mode": 0x4B, "Set_Input_Vel": 0x4D, "Clear_Errors": 0x58}  # fmt: skip
    assert codec.estop()[0].dlc == 0


def test_odrive_wheels_in_rev_per_s_and_golden_arm():
    codec = odrive()
    msgs = codec.wheels([2 * math.pi, -math.pi, 0.0])
    assert [m.arbitration_id for m in msgs] == [0x00D, 0x02D, 0x04D]
    assert bytes(msgs[0].data) == bytes.fromhex("0000803f 00000000")  # 1.0 rev/s
    arm = codec.arm(True)
    assert (arm[0].arbitration_id, bytes(arm[0].data)) == (0x00B, bytes.fromhex("02000000 01000000"))
    assert (arm[1].arbitration_id, bytes(arm[1].data)) == (0x00D, bytes.fromhex("00000000 00000000"))  # input 0
    assert (arm[2].arbitration_id, bytes(arm[2].data)) == (0x007, bytes.fromhex("08000000 00000000"))


def test_odrive_heartbeat_and_encoder_decode():
    codec = odrive()
    hb = can.Message(arbitration_id=0x021, data=bytes.fromhex("01000080 08 00 01 00"), is_extended_id=False)
    f = codec.decode(hb, HOST)
    assert (f.name, f.node, f.signals["Axis_Error"], f.signals["Axis_State"]) == ("Heartbeat", 1, 0x80000001, 8)
    enc = can.Message(arbitration_id=0x049, data=bytes.fromhex("0000c03f 000020c0"), is_extended_id=False)
    f = codec.decode(enc, HOST)
    assert (f.node, f.signals["Pos_Estimate"], f.signals["Vel_Estimate"]) == (2, 1.5, -2.5)


def test_generic_golden_vectors():
    codec = GenericCodec(CanDriveConfig())
    m = codec.wheels([1.0, -2.5, 0.25])[0]
    assert (m.arbitration_id, bytes(m.data)) == (0x100, bytes.fromhex("6400 06ff 1900 0000"))
    assert (codec.estop()[0].arbitration_id, bytes(codec.estop()[0].data)) == (0x001, b"\x01")
    hb = codec.host_heartbeat(7, True)[0]
    assert (hb.arbitration_id, bytes(hb.data)) == (0x102, b"\x07\x01")
    k = codec.kick(3)
    assert (k.arbitration_id, bytes(k.data)) == (0x101, bytes.fromhex("1400 64 03"))  # 20 ms, 100 %, seq 3
    st = codec.status(1, 0x0001, 5, 9, 2)
    assert (st.arbitration_id, bytes(st.data)) == (0x180, bytes.fromhex("01 0100 05 09 02"))


def test_relay_kicker_at_configured_id():
    codec = odrive(kicker=KickerConfig(message="relay", frame_id=0x7F0, relay_channel=3, pulse_ms=30))
    k = codec.kick(1)
    assert (k.arbitration_id, bytes(k.data)) == (0x7F0, bytes.fromhex("03 01 1e00"))
    assert codec.decode(k, DEVICE).name == "KICK"


def test_kicker_id_must_not_collide_with_odrive_nodes():
    match = r"kicker.frame_id 0x101 is one of ODrive node 8's CAN Simple ids \(8 << 5 \| 0x001\)"
    with pytest.raises(ValueError, match=match):
        CanDriveConfig(profile="odrive", odrive=ODriveConfig(node_ids=(8, 9, 10)), kicker=KickerConfig(frame_id=0x101))


@settings(max_examples=300, deadline=None)
@given(frame_id=st.integers(0, 0x7FF), message=st.sampled_from(["kick", "relay"]))
def test_odrive_kicker_ids_refused_where_any_odrive_sends_cyclically(frame_id, message):
    """Under the odrive profile a kicker id is refused when it is our nodes' (any command) or the
    Heartbeat (0x001) / Get_Encoder_Estimates (0x009) id of any node 0..63, which every ODrive
    sends cyclically by default (node 8's Heartbeat is 0x101, the generic KICK id)."""
    node, cmd = frame_id >> 5, frame_id & 0x1F
    kw = dict(profile="odrive", kicker=KickerConfig(message=message, frame_id=frame_id))
    if node in (0, 1, 2) or cmd in (0x01, 0x09):
        with pytest.raises(ValidationError) as info:
            CanDriveConfig(**kw)
        (err,) = info.value.errors()
        assert f"kicker.frame_id 0x{frame_id:03x} is" in err["msg"] and f"node {node}" in err["msg"]
        assert "e.g. 0x7fe" in err["msg"]
    else:
        assert CanDriveConfig(**kw).kick_frame_id == frame_id
    generic = CanDriveConfig(profile="generic", kicker=KickerConfig(message=message, frame_id=frame_id))
    assert generic.kick_frame_id == frame_id


def test_default_kicker_ids():
    assert CanDriveConfig().kick_frame_id == 0x101
    assert CanDriveConfig(kicker=KickerConfig(message="relay")).kick_frame_id == 0x300
    for message in ("kick", "relay"):  # odrive profile: node 63, cmd 0x1E
        cfg = CanDriveConfig(profile="odrive", kicker=KickerConfig(message=message))
        assert cfg.kick_frame_id == 0x7FE and ODriveCodec(cfg).kick(1).arbitration_id == 0x7FE
    assert CanDriveConfig(profile="odrive", odrive=ODriveConfig(node_ids=(8, 9, 10))).kick_frame_id == 0x7FE


def test_bitrate_defaults_per_profile():
    """ODrive ships at 250 kbit/s (Firmware/communication/can/odrive_can.hpp CAN_BAUD_250K)."""
    assert CanDriveConfig(profile="odrive").bitrate == 250_000
    assert CanDriveConfig(profile="odrive", bitrate=None).bitrate == 250_000
    assert CanDriveConfig().bitrate == 1_000_000 and CanDriveConfig(profile="generic").bitrate == 1_000_000
    assert CanDriveConfig(profile="odrive", bitrate=500_000).bitrate == 500_000
    with pytest.raises(ValidationError, match="bitrate"):
        CanDriveConfig(profile="odrive", bitrate=0)


def test_odrive_encoder_request_is_a_remote_frame_under_the_node_id():
    (m,) = ODriveCodec.request_encoder((5,))
    assert (m.arbitration_id, m.is_remote_frame, m.is_extended_id, m.dlc, bytes(m.data)) == (0x0A9, True, False, 8, b"")


@pytest.mark.parametrize(
    "msg, reason",
    [
        (can.Message(arbitration_id=0x181, data=b"\x00" * 5, is_extended_id=False), "bad_length"),
        (can.Message(arbitration_id=0x555, data=b"\x00" * 8, is_extended_id=False), "unknown_id"),
        (can.Message(arbitration_id=0x181, data=b"\x00" * 8, is_extended_id=True), "extended_id"),
        (can.Message(arbitration_id=0x181, is_remote_frame=True, dlc=8, is_extended_id=False), "remote"),
        (can.Message(arbitration_id=0x040, is_error_frame=True, data=b"\x00" * 8), "error_frame"),
        (can.Message(arbitration_id=0x100, data=b"\x00" * 8, is_extended_id=False), "unknown_id"),  # a host frame
    ],
)
def test_generic_host_ignores_foreign_frames(msg, reason):
    with pytest.raises(Ignored) as info:
        GenericCodec(CanDriveConfig()).decode(msg, HOST)
    assert info.value.reason == reason


def test_odrive_wrong_node_and_unknown_cmd():
    codec = odrive()
    with pytest.raises(Ignored, match="foreign_node"):
        codec.decode(can.Message(arbitration_id=(9 << 5) | 1, data=b"\x00" * 8, is_extended_id=False), HOST)
    with pytest.raises(Ignored, match="unknown_id"):
        codec.decode(can.Message(arbitration_id=(1 << 5) | 0x1F, data=b"\x00" * 8, is_extended_id=False), HOST)


def test_dbcs_ship_as_package_data():
    assert {m.name for m in load_dbc("odrive").messages} >= {"Heartbeat", "Set_Input_Vel", "Clear_Errors"}
    assert load_dbc("generic").get_message_by_name("ESTOP").frame_id == 0x001


@given(mode=st.integers(-(2**31), 2**31 - 1))
def test_only_the_input_modes_that_follow_set_input_vel_are_accepted(mode):
    """ODrive InputMode under velocity control: PASSTHROUGH 1 and VEL_RAMP 2 follow Set_Input_Vel;
    INACTIVE 0 keeps the last setpoint ("Setpoints retain their last value", odrive-interface.yaml)
    and the others take it from a filter, a trajectory or another axis: a zero would not stop."""
    if mode in (1, 2):
        assert ODriveConfig(input_mode=mode).input_mode == mode
    else:
        with pytest.raises(ValidationError):
            ODriveConfig(input_mode=mode)
