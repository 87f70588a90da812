"""The drive against the fake vehicle on 127.0.0.1: heartbeats, mode and arming with ACKs,
motion messages, kick, telemetry, and the safety behaviour."""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time

import pytest
from modlearn.hardware import BodyVelocity, HardwareError, Health, LifecycleError, LifecycleState
from modlearn_hw_mavlink import protocol as p
from modlearn_hw_mavlink.config import MavlinkDriveConfig


def run(drive, velocity, cycles: int, dt: float = 0.02, kick_at: int | None = None) -> None:
    """The control loop: read, command, write every ``dt``."""
    for i in range(cycles):
        drive.read()
        drive.command(velocity, kick=(i == kick_at))
        drive.write()
        time.sleep(dt)


def wait_for(pred, timeout: float = 2.0, step: float = 0.005) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


def test_heartbeats_both_ways(rig):
    v, d = rig.pair(activate=False)
    assert wait_for(lambda: d.status().counters.get("vehicle_heartbeats", 0) >= 3)
    assert wait_for(lambda: v.gcs_heartbeats >= 3)  # ours at heartbeat_period_s = 0.1
    t = d.telemetry()
    assert t.mode == "HOLD" and not t.armed and t.heartbeat_age_s is not None
    # the period of our heartbeats is checked on simulated time (test_safety_sim.py)


def test_activate_sets_mode_and_arms_with_acks(rig):
    v, d = rig.pair()
    assert d.lifecycle is LifecycleState.ACTIVE
    cmds = [(c, prm[:3]) for c, prm, _ in v.commands if c != p.CMD_SET_MESSAGE_INTERVAL]
    assert cmds[0] == (p.CMD_DO_SET_MODE, (1.0, 0.0, 0.0))  # custom mode MANUAL
    assert cmds[1] == (p.CMD_COMPONENT_ARM_DISARM, (1.0, 0.0, 0.0))
    assert v.mode == 0 and v.armed
    assert d.status().health is Health.OK and d.telemetry().mode == "MANUAL"
    d.deactivate()
    assert v.mode == 4 and not v.armed  # HOLD, disarmed
    def released():
        last = v.last_motion("RC_CHANNELS_OVERRIDE")
        return last["chan1_raw"] == last["chan3_raw"] == last["chan4_raw"] == 0

    assert wait_for(released)  # the channels are handed back to the RC receiver


def test_rejected_ack_fails_activation(rig):
    v, d = rig.pair(activate=False)
    v.reject[p.CMD_COMPONENT_ARM_DISARM] = p.RESULT_DENIED
    with pytest.raises(HardwareError, match="arm rejected by the vehicle: MAV_RESULT_DENIED"):
        d.activate()
    assert d.lifecycle is LifecycleState.INACTIVE and not v.armed
    v.reject.clear()
    d.activate()
    assert v.armed


def test_missing_ack_is_retried_then_fails(rig):
    v, d = rig.pair(activate=False)
    v.no_ack.add(p.CMD_DO_SET_MODE)
    with pytest.raises(HardwareError, match="no COMMAND_ACK after 3 attempt"):
        d.activate()
    conf = [c for cmd, _, c in v.commands if cmd == p.CMD_DO_SET_MODE]
    assert conf == [0, 1, 2]  # the confirmation field counts the re-sends


def test_no_vehicle_heartbeat_fails_activation(rig):
    v, d = rig.pair(activate=False)
    v.silent = True
    time.sleep(0.45)
    with pytest.raises(HardwareError, match="HEARTBEAT"):
        d.activate()


# --- motion ----------------------------------------------------------------------------------

VEL = BodyVelocity(0.3, -0.2, 0.5)


def test_rc_override_message_fields(rig):
    v, d = rig.pair(motion="rc_override", limits={"max_accel": 100.0, "max_angular_accel": 100.0})
    run(d, VEL, 5)
    m = v.last_motion("RC_CHANNELS_OVERRIDE")
    assert (m["target_system"], m["target_component"]) == (1, 1)
    # ArduPilot's control_in (pwm_to_angle_dz_trim, C++ integer division), hand-computed:
    assert m["chan3_raw"] == 1623  # throttle 25 %: 100 * (1623 - 1530) / 370 = 25.1 -> 25 (1622: 24)
    assert m["chan4_raw"] == 1568  # lateral right 0.2 / 1.2 = 16.7 %: 100 * 68 / 400 = 17 (1567: 16)
    assert m["chan1_raw"] == 1408  # steering left -750 cd: 4500 * (1408 - 1470) / 370 = -754 (1409: -741)
    assert m["chan2_raw"] == 0xFFFF


@pytest.mark.parametrize("firmware, mode, vy", [("ardupilot_rover", 15, 0.0), ("px4", 6 << 16, 0.2)])
def test_guided_velocity_message_fields(rig, firmware, mode, vy):
    """vy 0 to ArduPilot Rover, whose GUIDED would drive ahead at |(vx, vy)|; PX4 gets the lateral."""
    fast = {"max_accel": 100.0, "max_angular_accel": 100.0}
    v, d = rig.pair(firmware=firmware, motion="guided_velocity", limits=fast)
    assert v.mode == mode  # GUIDED / OFFBOARD
    run(d, VEL, 5)
    m = v.last_motion("SET_POSITION_TARGET_LOCAL_NED")
    assert m["coordinate_frame"] == 8 and m["type_mask"] == 0x05C7
    assert (m["vx"], m["vy"], m["vz"], m["yaw_rate"]) == pytest.approx((0.3, vy, 0.0, -0.5))
    assert (m["target_system"], m["target_component"]) == (1, 1)


def test_manual_control_message_fields(rig):
    v, d = rig.pair(motion="manual_control", firmware="px4", limits={"max_accel": 100.0, "max_angular_accel": 100.0})
    assert v.mode == 1 << 16  # PX4 MANUAL
    run(d, VEL, 5)
    m = v.last_motion("MANUAL_CONTROL")
    assert (m["target"], m["x"], m["y"], m["z"], m["r"]) == (1, 250, 167, 0, -167)


@pytest.mark.parametrize(
    "firmware,motion,strafes",
    [("ardupilot_rover", "rc_override", True), ("ardupilot_rover", "guided_velocity", False),
     ("px4", "guided_velocity", True),
     ("px4", "manual_control", True)],
)  # fmt: skip
def test_lateral_motion_per_firmware_and_mode(rig, firmware, motion, strafes):
    v, d = rig.pair(firmware=firmware, motion=motion)
    run(d, BodyVelocity(0.0, 0.5, 0.0), 25)
    vel = d.status().odometry.velocity
    if strafes:
        assert vel.vy == pytest.approx(0.5, abs=0.03) and abs(vel.vx) < 0.03
    else:  # ArduPilot Rover cannot strafe in GUIDED, and a lateral request must not drive it ahead either
        assert abs(vel.vy) < 0.03 and abs(vel.vx) < 0.03


@pytest.mark.parametrize("drive_type, omega", [(0, 1.5), (3, -1.5)])
def test_the_fake_vehicle_reverses_steering_when_backing_up_as_ardupilot(rig, drive_type, omega):
    """The fake vehicle has ArduPilot's PILOT_STEER_TYPE 0: a drive set for 3 turns it the wrong
    way while reversing (vx -0.6, omega +1.5 asked)."""
    v, d = rig.pair(vehicle={"pilot_steer_type": 0}, rc={"pilot_steer_type": drive_type},
                    limits={"max_accel": 100.0, "max_angular_accel": 100.0})  # fmt: skip
    run(d, BodyVelocity(-0.6, 0.0, 1.5), 5)
    assert v.target == pytest.approx((-0.6, 0.0, omega))


def test_default_connection_listens_where_sitl_and_routers_send():
    cfg = MavlinkDriveConfig()
    assert cfg.connection == "udpin:127.0.0.1:14550"  # MAVProxy --out 127.0.0.1:14550, mavlink-router
    from modlearn_hw_mavlink.vehicle import vehicle_address

    assert vehicle_address(cfg.connection) == "udpout:127.0.0.1:14550"  # the fake vehicle sends there
    assert vehicle_address("tcp:127.0.0.1:5760") == "tcpin:127.0.0.1:5760"  # bare SITL listens on 5760


def test_manual_control_on_ardupilot_rover_is_refused_with_the_reason():
    """Found item 6: Rover reads MANUAL_CONTROL y as steering; it cannot strafe that way."""
    with pytest.raises(ValueError, match="manual_control cannot strafe on ardupilot_rover.*rc_override"):
        MavlinkDriveConfig(firmware="ardupilot_rover", motion="manual_control")
    assert MavlinkDriveConfig(firmware="px4", motion="manual_control").motion == "manual_control"


def test_odometry_follows_the_vehicle(rig):
    v, d = rig.pair()
    run(d, BodyVelocity(0.5, 0.0, 0.0), 40)
    st = d.status()
    assert st.odometry.x == pytest.approx(v.north, abs=0.05) and st.odometry.x > 0.2
    assert abs(st.odometry.y) < 0.02
    t = d.telemetry()
    assert t.velocity_ned[0] == pytest.approx(0.5, abs=0.02) and t.battery_v == pytest.approx(12.6, abs=0.01)


def test_limits_and_slew(rig):
    v, d = rig.pair(motion="guided_velocity", limits={"max_speed": 0.5, "max_omega": 1.0, "max_accel": 2.0,
                                                      "max_angular_accel": 100.0})  # fmt: skip
    d.read()
    d.command(BodyVelocity(5.0, 0.0, -10.0))
    time.sleep(0.05)
    d.write()
    assert wait_for(lambda: v.last_motion() is not None and v.last_motion()["vx"] > 0)
    first = v.last_motion()
    assert 0 < first["vx"] <= 2.0 * 0.15 + 1e-6  # slew: at most max_accel * dt (dt <= watchdog_s)
    run(d, BodyVelocity(5.0, 0.0, -10.0), 20)
    m = v.last_motion()
    assert m["vx"] == pytest.approx(0.5) and m["yaw_rate"] == pytest.approx(1.0)


def test_non_finite_commands_are_rejected(rig):
    v, d = rig.pair(motion="guided_velocity", limits={"max_accel": 100.0})
    run(d, BodyVelocity(0.2, 0, 0), 3)
    for bad in (BodyVelocity(math.nan, 0, 0), BodyVelocity(0, math.inf, 0), BodyVelocity(0, 0, -math.inf)):
        with pytest.raises(ValueError):
            d.command(bad)
    d.write()
    assert v.last_motion()["vx"] == pytest.approx(0.2)  # the previous target stays
    assert d.status().counters["rejected_commands"] == 3


def test_setpoints_are_sent_every_write(rig):
    v, d = rig.pair()
    n0 = v.received["RC_CHANNELS_OVERRIDE"]
    run(d, BodyVelocity(0.1, 0, 0), 20, dt=0.01)
    assert wait_for(lambda: v.received["RC_CHANNELS_OVERRIDE"] - n0 >= 20)


# --- kick --------------------------------------------------------------------------------------


def test_kick_by_servo_is_acknowledged_and_released(rig):
    v, d = rig.pair(kicker={"output": 10, "pwm_on": 2000, "pwm_off": 1000, "pulse_s": 0.05})
    run(d, BodyVelocity(), 3, kick_at=0)
    assert wait_for(lambda: v.servo.get(10) == 1000, 1.0)  # off again after the pulse
    assert v.kicks == 1
    sets = [prm[:2] for c, prm, _ in v.commands if c == p.CMD_DO_SET_SERVO]
    assert sets == [(10.0, 2000.0), (10.0, 1000.0)]
    assert d.status().kicks == 1
    run(d, BodyVelocity(), 3, kick_at=0)  # within min_interval_s: no second kick
    assert v.kicks == 1 and d.status().kicks == 1


def test_kick_by_relay(rig):
    v, d = rig.pair(kicker={"method": "relay", "relay": 2, "pulse_s": 0.03})
    run(d, BodyVelocity(), 3, kick_at=0)
    assert wait_for(lambda: v.relay.get(2) == 0, 1.0)
    assert v.kicks == 1 and d.status().kicks == 1


def test_rejected_kick_is_not_counted(rig):
    v, d = rig.pair()
    v.reject[p.CMD_DO_SET_SERVO] = p.RESULT_FAILED
    run(d, BodyVelocity(), 3, kick_at=0)
    assert wait_for(lambda: d.status().counters.get("kick_failures", 0) == 1)
    st = d.status()
    assert st.kicks == 0 and any("kick rejected: MAV_RESULT_FAILED" in e for e in st.errors)
    assert st.health is Health.DEGRADED


# --- safety ----------------------------------------------------------------------------------


def test_heartbeat_loss_stops_holds_and_disarms(rig):
    v, d = rig.pair()
    run(d, BodyVelocity(0.6, 0.3, 0.0), 10)
    assert v.velocity[0] > 0.1
    v.silent = True  # the stop time is measured on simulated time (test_safety_sim.py)
    assert wait_for(lambda: d.status().health is Health.DEAD, 1.5)
    assert any("lost the vehicle's heartbeat" in e for e in d.status().errors)
    assert wait_for(lambda: v.mode == 4 and not v.armed, 1.0)  # HOLD, disarmed
    m = v.last_motion()
    assert (m["chan1_raw"], m["chan3_raw"], m["chan4_raw"]) == (1500, 1500, 1500)  # zero setpoint
    run(d, BodyVelocity(0.6, 0.3, 0.0), 3)  # commands after DEAD stay zero
    m = v.last_motion()
    assert (m["chan3_raw"], m["chan4_raw"]) == (1500, 1500)
    assert wait_for(lambda: v.velocity == (0.0, 0.0, 0.0), 1.0)
    d.deactivate()
    v.silent = False
    d.activate()  # re-armed only by deactivate + activate
    assert d.status().health is Health.OK and v.armed


def test_stalled_loop_sends_zero_until_it_resumes(rig):
    v, d = rig.pair(motion="guided_velocity", limits={"max_accel": 100.0})
    run(d, BodyVelocity(0.5, 0, 0), 5)
    time.sleep(0.4)  # no write for > watchdog_s
    st = d.status()
    assert st.counters["watchdog_trips"] == 1 and st.health is Health.DEGRADED
    assert v.last_motion()["vx"] == 0.0
    n = v.received["SET_POSITION_TARGET_LOCAL_NED"]
    time.sleep(0.2)
    assert v.received["SET_POSITION_TARGET_LOCAL_NED"] > n  # the zero is re-sent while stalled
    run(d, BodyVelocity(0.5, 0, 0), 5)
    assert v.last_motion()["vx"] > 0 and d.status().health is not Health.DEAD


def test_stall_with_hold_action(rig):
    v, d = rig.pair(on_stall="hold")
    run(d, BodyVelocity(0.5, 0, 0), 5)
    time.sleep(0.3)
    assert d.status().health is Health.DEAD
    assert wait_for(lambda: v.mode == 4)
    assert v.armed  # hold only


def test_vehicle_mode_change_or_disarm_is_a_fault(rig):
    v, d = rig.pair()
    run(d, BodyVelocity(0.2, 0, 0), 3)
    v.set_mode_external("RTL")
    assert wait_for(lambda: d.status().health is Health.DEAD)
    assert any("left mode MANUAL for RTL" in e for e in d.status().errors)
    d.deactivate()
    d.activate()
    v.disarm_external()
    assert wait_for(lambda: d.status().health is Health.DEAD)
    assert any("disarmed" in e for e in d.status().errors)


def test_estop_force_disarms_and_latches(rig):
    v, d = rig.pair()
    run(d, BodyVelocity(0.5, 0, 0), 5)
    d.estop("test")
    assert wait_for(lambda: not v.armed)
    assert wait_for(lambda: d.status().counters["estop_confirmed"] == 1)
    forced = [prm for c, prm, _ in v.commands if c == p.CMD_COMPONENT_ARM_DISARM and prm[0] == 0.0]
    assert forced and forced[0][1] == p.FORCE_ARM_DISARM
    run(d, BodyVelocity(0.5, 0, 0), 3)
    assert v.last_motion()["chan3_raw"] == 1500
    with pytest.raises(LifecycleError):
        d.clear_estop()
    d.deactivate()
    with pytest.raises(LifecycleError, match="e-stop"):
        d.activate()
    d.clear_estop()
    d.activate()
    assert v.armed


def test_statustext_and_battery(rig):
    v, d = rig.pair(battery_min_v=13.0)
    assert wait_for(lambda: d.telemetry().battery_v is not None)
    assert d.status().health is Health.DEGRADED and d.status().counters["battery_mv"] == pytest.approx(12600, abs=5)
    v.statustext("PreArm: info only", severity=6)
    v.statustext("EKF failure", severity=2)
    assert wait_for(lambda: len(d.telemetry().status_texts) == 2)
    assert "vehicle: EKF failure" in d.status().errors
    assert not any("info only" in e for e in d.status().errors)


# --- bad input on the link -------------------------------------------------------------------


def test_garbage_and_foreign_datagrams_are_counted_and_harmless(rig):
    v, d = rig.pair()
    run(d, BodyVelocity(), 3)
    port = d.conn.port.getsockname()[1]
    mod = p.mavlink2()
    good = mod.MAVLink(None, srcSystem=1, srcComponent=1)
    other = mod.MAVLink(None, srcSystem=42, srcComponent=1)
    att = bytes(good.attitude_encode(1, 0, 0, 1.0, 0, 0, 0).pack(good))
    bad = bytearray(att)
    bad[14] ^= 0x5A
    junk = [os.urandom(64), b"\xfd\xff\x00\x00\x00\x01\x01", bytes(bad), att[:-5], b"",
            bytes(other.heartbeat_encode(10, 3, 0, 11, 4).pack(other)),
            bytes(other.attitude_encode(1, 0, 0, 2.0, 0, 0, 0).pack(other))]  # fmt: skip
    vsock = v.conn.port  # garbage from the vehicle's own address is parsed (and rejected)
    for _ in range(50):
        for j in junk:
            vsock.sendto(j, ("127.0.0.1", port))
        time.sleep(0.002)  # paced: the socket's receive buffer is not what is tested
    # a good frame straight after the garbage is not lost
    vsock.sendto(b"\xfd\xff\x00" + bytes(good.statustext_encode(2, b"after the garbage").pack(good)), ("127.0.0.1", port))
    # valid frames of the vehicle's system id from another address are not taken (found item 6)
    spoof = [bytes(good.heartbeat_encode(10, 3, 1, 11, 4).pack(good)), bytes(good.attitude_encode(1, 0, 0, 2.0, 0, 0, 0).pack(good))]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _ in range(20):
            for j in spoof:
                s.sendto(j, ("127.0.0.1", port))
    run(d, BodyVelocity(0.1, 0, 0), 10)
    c = d.status().counters
    assert c["ignored_bad_crc"] >= 50 and c["ignored_truncated"] >= 50 and c["ignored_garbage"] >= 50
    assert c["ignored_other_system"] == 100 and c["ignored_other_address"] == 40
    assert "vehicle: after the garbage" in d.status().errors
    assert d.status().health is not Health.DEAD and v.mode == 0  # mode 11 of the others was ignored
    assert d.telemetry().attitude[2] == pytest.approx(0.0, abs=1e-6)  # yaw from the vehicle, not the others
    n = d.status().counters["vehicle_heartbeats"]
    assert wait_for(lambda: d.status().counters["vehicle_heartbeats"] > n + 2)


def test_plugin_import_is_light_and_registered():
    code = ("import sys, modlearn_hw_mavlink.plugin; assert 'pymavlink' not in sys.modules; "
            "from modlearn.plugins import get_plugins; "
            "r = get_plugins().registry; assert 'mavlink' in r.kinds('drive'); assert 'pymavlink' not in sys.modules")  # fmt: skip
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_udpin_locks_on_the_vehicle_address(rig):
    """With ``udpin`` the drive learns the vehicle's address from its first autopilot HEARTBEAT and
    then takes (and sends to) that address only; a spoofer with the vehicle's system id is ignored."""
    from modlearn_hw_mavlink.config import VehicleConfig
    from modlearn_hw_mavlink.drive import MavlinkDrive
    from modlearn_hw_mavlink.vehicle import FakeVehicle

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = MavlinkDriveConfig(connection=f"udpin:127.0.0.1:{port}", heartbeat_period_s=0.1, heartbeat_timeout_s=0.4,
                             watchdog_s=0.15, startup_timeout_s=2.0, command_timeout_s=0.1, confirm_timeout_s=0.5)  # fmt: skip
    d = MavlinkDrive(cfg)
    rig.drives.append(d)
    d.configure()
    v = FakeVehicle(cfg, VehicleConfig(heartbeat_period_s=0.05), address=f"udpout:127.0.0.1:{port}")
    v.start()
    rig.vehicles.append(v)
    d.activate()
    run(d, BodyVelocity(0.2, 0, 0), 5)
    mod = p.mavlink2()
    spoof = mod.MAVLink(None, srcSystem=1, srcComponent=1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _ in range(10):
            s.sendto(bytes(spoof.heartbeat_encode(10, 3, 1, 11, 4).pack(spoof)), ("127.0.0.1", port))
        run(d, BodyVelocity(0.2, 0, 0), 10)
        st = d.status()
        assert st.counters["ignored_other_address"] == 10 and st.health is not Health.DEAD
        assert d.conn.clients == {d._peer} and d._peer[1] == v.conn.port.getsockname()[1]
        s.settimeout(0.0)
        with pytest.raises(BlockingIOError):
            s.recv(1024)  # nothing was sent to the spoofer
