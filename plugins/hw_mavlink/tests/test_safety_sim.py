"""The MAVLink drive's safety on simulated time (SimClock), against an ArduPilot Rover written
from its documented behaviour (conftest.SimRover) over an in-memory link: the whole command
path and the feedback path as property tests, and the fault tests of the found items."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from modlearn.hardware import BodyVelocity, HardwareError, Health, SimClock, within_limits
from modlearn_hw_mavlink import protocol as p
from modlearn_hw_mavlink.config import MavlinkDriveConfig
from modlearn_hw_mavlink.drive import MavlinkDrive

any_float = st.one_of(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True),
                      st.sampled_from([math.inf, -math.inf, math.nan, 1e308, -1e308, 1.7e308, 5e-324]))  # fmt: skip
f32 = st.one_of(st.floats(width=32, allow_nan=True, allow_infinity=True),
                st.sampled_from([math.inf, -math.inf, math.nan, 3.4e38]))  # fmt: skip
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
SIM = dict(heartbeat_timeout_s=0.5, telemetry_rate_hz=0.0)


def make(sim_rover, activate: bool = True, rover: dict | None = None, **cfg):
    clock = SimClock(5.0)
    rover = sim_rover(clock, **(rover or {}))
    d = MavlinkDrive(MavlinkDriveConfig(**{**SIM, **cfg}), connection_factory=rover.factory, threads=False, clock=clock)
    d.configure()
    if activate:
        d.activate()
    return clock, rover, d


def cycle(d: MavlinkDrive, clock: SimClock, v: BodyVelocity = BodyVelocity(), dt: float = 0.02) -> None:
    clock.advance(dt)
    d.read()
    d.command(v)
    d.write()


def run_io(d: MavlinkDrive, rover, clock: SimClock, seconds: float) -> None:
    """The I/O thread on simulated time, with the control loop stalled: it polls when its wait
    ends (``io_wait_s``) or input arrives (the rover's next heartbeat)."""
    end = clock() + seconds
    while clock() < end:
        d.poll(clock())
        clock.advance(max(min(d.io_wait_s(clock()), rover._next_hb - clock()), 1e-6))


def channels(m) -> list[int]:
    return [getattr(m, f"chan{i}_raw") for i in range(1, 19)]


# --- the whole command path ------------------------------------------------------------------------


@settings(max_examples=50, **SETTINGS)
@given(cmds=st.lists(st.tuples(any_float, any_float, any_float, st.floats(0, 0.3)), min_size=1, max_size=20),
       motion=st.sampled_from(["rc_override", "guided_velocity"]))  # fmt: skip
def test_command_path_sends_only_finite_in_limit_setpoints(sim_rover, cmds, motion):
    """command -> limits -> encoder -> MAVLink bytes, parsed back by the rover."""
    clock, rover, d = make(sim_rover, motion=motion)
    try:
        since = clock()
        for vx, vy, w, dt in cmds:
            clock.advance(dt)
            d.read()
            v = BodyVelocity(vx, vy, w)
            if v.is_finite():
                d.command(v)
            d.write()
            assert within_limits(d._vel, d.config.limits)
        lim, rc = d.config.limits, d.config.rc
        if motion == "rc_override":
            sent = rover.messages("RC_CHANNELS_OVERRIDE", since)
            assert len(sent) >= len(cmds)
            ours = {rc.throttle_channel, rc.lateral_channel, rc.steering_channel}
            for _, m in sent:
                for c, v in enumerate(channels(m), 1):
                    if c in ours:
                        assert rc.pwm_min <= v <= rc.pwm_max
                    else:
                        assert p.rc_meaning(c, v) == "ignore"
        else:
            sent = rover.messages("SET_POSITION_TARGET_LOCAL_NED", since)
            assert len(sent) >= len(cmds)
            for _, m in sent:
                assert all(math.isfinite(x) for x in (m.vx, m.vy, m.yaw_rate))
                assert math.hypot(m.vx, m.vy) <= lim.max_speed * (1 + 1e-6) and abs(m.yaw_rate) <= lim.max_omega * (1 + 1e-6)
    finally:
        d.close()


@settings(max_examples=50, **SETTINGS)
@given(cmds=st.lists(st.tuples(any_float, any_float, any_float), min_size=1, max_size=10))
def test_guided_on_ardupilot_rover_drives_the_asked_vx_and_never_turns_vy_into_speed(sim_rover, cmds):
    """Rover's GUIDED makes velocity + yaw rate a speed of |(vx, vy)| signed by vx
    (handle_set_position_target_local_ned): a lateral request sent to it drove the rover ahead or
    back at its magnitude. The rover's speed must be the vx the drive commands, its turn rate the
    (FRD) negative of omega."""
    clock, rover, d = make(sim_rover, motion="guided_velocity", limits={"max_accel": 1e3, "max_angular_accel": 1e3})
    try:
        assert rover.mode == rover.GUIDED
        for vx, vy, w in cmds:
            v = BodyVelocity(vx, vy, w)
            cycle(d, clock, v if v.is_finite() else BodyVelocity())
            speed, rate = rover.guided
            assert speed == pytest.approx(d._vel[0], abs=1e-5) and rate == pytest.approx(-d._vel[2], abs=1e-5)
    finally:
        d.close()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_encoders_refuse_non_finite_values(bad):
    rc, mc = MavlinkDriveConfig().rc, MavlinkDriveConfig(firmware="px4", motion="manual_control").manual_control
    for encode in (lambda: p.rc_override_channels(bad, 0, 0, rc), lambda: p.manual_control_axes(0, bad, 0, mc),
                   lambda: p.position_target_fields(0, 0, bad)):  # fmt: skip
        with pytest.raises(ValueError, match="non-finite"):
            encode()


def test_item1_a_huge_command_gives_no_strafe_and_zero_commands_bring_the_sticks_back(sim_rover):
    """Found: BodyVelocity(1.7e308, 0, 0) gave RC (1900, 1900, 1500), still sent after 0.5 s of zeros."""
    clock, rover, d = make(sim_rover)
    try:
        since = clock()
        cycle(d, clock, BodyVelocity(1.7e308, 0, 0))
        (_, m), = rover.messages("RC_CHANNELS_OVERRIDE", since + 1e-9)[-1:]
        ch = channels(m)
        assert ch[2] > 1500 and ch[3] == 1500 and ch[0] == 1500  # throttle only: no strafe, no turn
        t = clock()
        for _ in range(30):
            cycle(d, clock, BodyVelocity())
        ch = channels(rover.messages("RC_CHANNELS_OVERRIDE", t + 0.5)[-1][1])
        assert (ch[0], ch[2], ch[3]) == (1500, 1500, 1500)
    finally:
        d.close()


# --- RC override as ArduPilot Rover reads it (review finding 1) -----------------------------------


def rover_reading(sim_rover, ch: list[int], **rover_kw) -> tuple[int, int, int]:
    """The RC override ``ch`` packed as MAVLink from the GCS id and read by a SimRover in MANUAL."""
    rover = sim_rover(SimClock(0.0), mode=0, **rover_kw)
    rover.receive(bytes(rover.link.mav.rc_channels_override_encode(1, 1, *ch).pack(rover.link.mav)))
    return rover.pilot_input()


@settings(max_examples=300, **SETTINGS)
@given(vx=st.one_of(st.floats(-1.2, 1.2), st.sampled_from([0.0, -0.0, 1e-9, -1e-9, 0.005, -0.006, 1.2, -1.2])),
       vy=st.floats(-1.2, 1.2), omega=st.one_of(st.floats(-3.0, 3.0), st.sampled_from([0.0, 1e-6, -1e-6, 3.0, -3.0])),
       steer_type=st.sampled_from([0, 2, 3]))  # fmt: skip
def test_rc_override_round_trips_through_ardupilots_reading(sim_rover, vx, vy, omega, steer_type):
    """The encoder's PWM gives, in ArduPilot's reading (the conftest rover, independent of the
    plugin's decoder), the control_in nearest the asked fraction, and the vehicle turns the way
    omega asks for vx < 0, vx = 0 and vx > 0 (an omni frame yaws clockwise for positive steering)."""
    rc = MavlinkDriveConfig(rc={"pilot_steer_type": steer_type}).rc
    ch = p.rc_override_channels(vx, vy, omega, rc)
    steering, throttle, lateral = rover_reading(sim_rover, ch, pilot_steer_type=steer_type)
    assert abs(-lateral - vy / 1.2 * 100) <= 0.5 + 1e-9  # lateral positive right; no dead zone
    # control_in: integer percent / centidegrees; the nearest one the PWM grid allows
    assert abs(throttle - vx / 1.2 * 100) <= 0.5 + 1e-9  # 370 us for 100 %: every percent reachable
    assert abs(-steering - omega / 3.0 * 4500) <= 4500 / 370 / 2 + 1  # 12.2 cd per us, and truncation
    yaw_rate = -steering / 4500 * 3.0  # counter-clockwise positive, as omega
    assert yaw_rate * omega >= 0  # never the wrong way
    if abs(omega / 3.0 * 4500) >= 4500 / 370:  # at least one microsecond past the dead zone: it turns
        assert yaw_rate * omega > 0
    # the plugin's decoder (the fake vehicle's) reads what the rover reads
    assert p.rc_pilot_input(ch, rc) == (throttle, lateral, steering)


@pytest.mark.parametrize("drive_type, turns_right_way", [(0, True), (3, False)])
def test_a_drive_set_for_pilot_steer_type_3_turns_a_default_vehicle_the_wrong_way_reversing(
        sim_rover, drive_type, turns_right_way):  # fmt: skip
    """Why rc.pilot_steer_type must be the vehicle's: an ArduPilot Rover with its default
    PILOT_STEER_TYPE 0 reverses the steering while backing up; a drive configured for 3 does not
    pre-negate it, and the robot turns clockwise when asked to turn counter-clockwise."""
    clock, rover, d = make(sim_rover, rover={"pilot_steer_type": 0}, rc={"pilot_steer_type": drive_type})
    try:
        for _ in range(30):  # past the slew limits
            cycle(d, clock, BodyVelocity(-0.6, 0.0, 1.5))
        steering, throttle, _ = rover.pilot_input()
        assert throttle == -50
        yaw_rate = -steering / 4500 * 3.0
        assert yaw_rate == pytest.approx(1.5 if turns_right_way else -1.5, abs=0.01)
    finally:
        d.close()


def test_a_vehicle_with_larger_dead_zones_than_configured_reads_less(sim_rover):
    """The dead zone is the vehicle's RCn_DZ: configured 30 for a vehicle with 60, 10 % throttle
    (1567) reads 100 * (1567 - 1560) / 340 = 2 %."""
    ch = p.rc_override_channels(0.12, 0.0, 0.0, MavlinkDriveConfig().rc)
    assert ch[2] == 1567 and rover_reading(sim_rover, ch)[1] == 10
    assert rover_reading(sim_rover, ch, dead_zones={3: 60})[1] == 2


# --- COMMAND_ACK addressing (review finding 5) ------------------------------------------------------


@pytest.mark.parametrize("target, ours", [((255, 191), True), ((0, 0), True), ((255, 0), True),
                                          ((42, 191), False), ((255, 190), False)])  # fmt: skip
def test_command_ack_for_another_gcs_is_ignored(sim_rover, target, ours):
    clock, rover, d = make(sim_rover, activate=False, command_retries=0)
    rover.ack_target = target
    try:
        if ours:
            d.activate()
            assert rover.mode == 0 and rover.armed and not d.status().counters.get("ignored_ack_for_other")
        else:
            with pytest.raises(HardwareError, match="set mode MANUAL: no COMMAND_ACK after 1 attempt"):
                d.activate()
            assert d.status().counters["ignored_ack_for_other"] >= 1
    finally:
        d.close()


@settings(max_examples=150, **SETTINGS)
@given(ts=st.integers(0, 255), tc=st.integers(0, 255), result=st.sampled_from([0, 1, 2, 3, 4]))
def test_any_ack_addressing_completes_our_command_only_if_addressed_to_us_or_anyone(sim_rover, ts, tc, result):
    clock, rover, d = make(sim_rover, activate=False)
    try:
        done: list = []
        d.command_async(p.CMD_DO_SET_SERVO, 9, 1900, name="kick", on_done=done.append)
        rover.link.inbox.clear()  # the rover's own ACK (to us) is dropped
        rover.send(rover.mav.command_ack_encode(p.CMD_DO_SET_SERVO, result, 0, 0, ts, tc))
        d.poll(clock())
        ours = ts in (0, 255) and tc in (0, 191)
        assert done == ([result] if ours else [])
        assert d.status().counters.get("ignored_ack_for_other", 0) == (0 if ours else 1)
    finally:
        d.close()


def test_an_estop_is_not_confirmed_by_another_gcs_disarm_ack(sim_rover):
    clock, rover, d = make(sim_rover, estop_repeats=1)
    try:
        cycle(d, clock, BodyVelocity(0.5, 0, 0))
        rover.ignore_disarm = True  # no ACK of its own, stays armed
        d.estop("button")
        rover.send(rover.mav.command_ack_encode(p.CMD_COMPONENT_ARM_DISARM, p.RESULT_ACCEPTED, 0, 0, 42, 191))
        run_io(d, rover, clock, 0.1)
        assert not d.estop_confirmed and d.status().counters["ignored_ack_for_other"] == 1
        rover.send(rover.mav.command_ack_encode(p.CMD_COMPONENT_ARM_DISARM, p.RESULT_ACCEPTED, 0, 0, 255, 191))
        run_io(d, rover, clock, 0.1)
        assert d.estop_confirmed
    finally:
        d.close()


# --- ArduPilot specifics (review findings 9-11) ------------------------------------------------------


@pytest.mark.parametrize("firmware, arm_magic", [("ardupilot_rover", 2989), ("px4", 21196)])
def test_force_arm_uses_the_firmwares_magic_value(sim_rover, firmware, arm_magic):
    clock, rover, d = make(sim_rover, activate=False, firmware=firmware, motion="guided_velocity")
    try:
        rover.mode = 0
        d.set_armed(True, force=True)
        d.set_armed(False, force=True)
        arm = [(m.param1, m.param2) for _, m in rover.messages("COMMAND_LONG")
               if m.command == p.CMD_COMPONENT_ARM_DISARM]  # fmt: skip
        assert arm == [(1.0, arm_magic), (0.0, 21196.0)]  # ArduPilot GCS.h magic_force_arm/disarm_value
    finally:
        d.close()


@pytest.mark.parametrize("mav_type, autopilot, warned", [(10, 3, False), (11, 3, False), (2, 3, True), (10, 12, True)])
def test_a_vehicle_that_is_not_an_ardupilot_rover_is_warned_about_once(sim_rover, mav_type, autopilot, warned):
    clock, rover, d = make(sim_rover, activate=False)
    rover.mav_type, rover.autopilot = mav_type, autopilot
    try:
        run_io(d, rover, clock, 0.5)
        st_ = d.status()
        assert st_.counters.get("vehicle_type_mismatch", 0) == int(warned) and st_.counters["vehicle_heartbeats"] >= 4
        text = f"type {mav_type}, autopilot {autopilot} is not an ArduPilot Rover"
        assert any(text in e for e in st_.errors) == warned
        assert st_.health is Health.OK  # a warning, not a fault
    finally:
        d.close()


def test_ardupilot_messages_are_parsed_not_counted_unknown():
    enc = p.mavlink2().MAVLink(None, srcSystem=1, srcComponent=1)
    ahrs2 = bytes(enc.ahrs2_encode(0.1, 0.2, 0.3, 1.0, 2, 3).pack(enc))  # ardupilotmega id 178
    assert [m.get_type() for m in p.FrameReader(datagrams=True).feed(ahrs2)] == ["AHRS2"]


# --- the feedback path ---------------------------------------------------------------------------


@settings(max_examples=60, **SETTINGS)
@given(chunks=st.lists(st.one_of(
    st.binary(max_size=80),
    st.tuples(*[f32] * 6).map(lambda t: ("ATTITUDE", t)),
    st.tuples(*[f32] * 6).map(lambda t: ("LOCAL_POSITION_NED", t)),
), min_size=1, max_size=20))  # fmt: skip
def test_any_bytes_or_telemetry_values_never_raise_and_bad_values_degrade(sim_rover, chunks):
    clock, rover, d = make(sim_rover)
    try:
        bad = 0
        for c in chunks:
            if isinstance(c, bytes):
                rover.link.inbox.append(c)
            else:
                kind, vals = c
                if kind == "ATTITUDE":
                    rover.send(rover.mav.attitude_encode(0, *vals))
                    ok = all(math.isfinite(v) for v in vals) and max(map(abs, vals[:3])) <= 4 * math.pi \
                        and max(map(abs, vals[3:])) <= 100
                else:
                    rover.send(rover.mav.local_position_ned_encode(0, *vals))
                    ok = all(math.isfinite(v) for v in vals) and max(map(abs, vals[:3])) <= 1e6 \
                        and max(map(abs, vals[3:])) <= 100
                bad += not ok
            cycle(d, clock, BodyVelocity(0.1, 0, 0))  # read() must not raise
            st_ = d.status()
            assert all(math.isfinite(v) for v in (st_.odometry.x, st_.odometry.y, st_.odometry.theta,
                                                  *st_.odometry.velocity.as_tuple()))  # fmt: skip
        rover.link.inbox.append(b"\x00" * 300)  # a stream: a frame cut short waits for its length; then rescanned
        cycle(d, clock, BodyVelocity(0.1, 0, 0))
        assert d.status().counters.get("ignored_bad_value", 0) == bad
        if bad:
            assert d.health in (Health.DEGRADED, Health.DEAD)
    finally:
        d.close()


# --- found item 6: release values, the vehicle left as found ----------------------------------------


@pytest.mark.parametrize("lateral", [4, 10])
def test_item6_deactivate_releases_each_channel_with_its_release_value(sim_rover, lateral):
    clock, rover, d = make(sim_rover, rc={"lateral_channel": lateral})
    try:
        cycle(d, clock, BodyVelocity(0.2, 0.2, 0))
        t = clock()
        d.deactivate()
        ch = channels(rover.messages("RC_CHANNELS_OVERRIDE", t)[-1][1])
        assert ch[lateral - 1] == (0 if lateral <= 8 else 65534)  # MAVLink: chan9..18 release is UINT16_MAX-1
        assert ch[0] == ch[2] == 0
        assert all(p.rc_meaning(c, v) == "ignore" for c, v in enumerate(ch, 1) if c not in (1, 3, lateral))
        assert all(p.rc_meaning(c, ch[c - 1]) == "release" for c in (1, 3, lateral))
    finally:
        d.close()


def test_item6_an_arm_denial_leaves_the_vehicle_in_the_mode_it_was_found_in(sim_rover):
    clock, rover, d = make(sim_rover, activate=False)
    rover.mode = 5  # LOITER, as the drive found it
    rover.deny_arm = True
    try:
        with pytest.raises(HardwareError, match="arm rejected by the vehicle: MAV_RESULT_FAILED"):
            d.activate()
        assert rover.mode == 5 and not rover.armed
        modes = [int(m.param2) for _, m in rover.messages("COMMAND_LONG") if m.command == p.CMD_DO_SET_MODE]
        assert modes == [0, 5]  # MANUAL for arming, then back
    finally:
        d.close()


# --- heartbeat loss, watchdog and e-stop on simulated time -----------------------------------------


def test_our_heartbeat_goes_out_every_heartbeat_period(sim_rover):
    clock, rover, d = make(sim_rover, heartbeat_period_s=0.25)
    try:
        t0 = clock()
        run_io(d, rover, clock, 2.0)
        times = [t for t, m in rover.messages("HEARTBEAT", t0) if m.get_srcSystem() == 255]
        assert len(times) == 8
        assert all(b - a == pytest.approx(0.25, abs=0.011) for a, b in zip(times, times[1:], strict=False))
    finally:
        d.close()



def test_heartbeat_loss_stops_at_the_timeout_while_the_loop_is_stalled(sim_rover):
    clock, rover, d = make(sim_rover)
    try:
        cycle(d, clock, BodyVelocity(0.5, 0, 0))
        rover.silent = True
        last_hb = d._hb_last  # when the last heartbeat came in
        run_io(d, rover, clock, 1.0)
        assert d.health is Health.DEAD and any("lost the vehicle's heartbeat" in e for e in d.status().errors)
        cmds = [t for t, m in rover.messages("COMMAND_LONG", last_hb) if m.command == p.CMD_DO_SET_MODE]
        stop_s = cmds[0] - last_hb
        print(f"vehicle heartbeat loss: HOLD requested {stop_s * 1000:.1f} ms after the last heartbeat (timeout 500 ms)")
        assert 0.5 < stop_s <= 0.5 + 0.0011
        zero = [t for t, m in rover.messages("RC_CHANNELS_OVERRIDE", last_hb + 0.5)]
        assert zero and zero[0] <= cmds[0]
    finally:
        d.close()


def test_the_watchdog_zeroes_at_its_timeout_whatever_the_loop_does(sim_rover):
    clock, rover, d = make(sim_rover)
    try:
        for _ in range(10):
            cycle(d, clock, BodyVelocity(0.5, 0, 0))
        last_write = clock()
        run_io(d, rover, clock, 0.5)
        zeros = [t for t, m in rover.messages("RC_CHANNELS_OVERRIDE", last_write + 1e-9) if channels(m)[2] == 1500]
        stop_s = zeros[0] - last_write
        print(f"stalled loop: zero setpoint {stop_s * 1000:.1f} ms after the last write (watchdog 200 ms)")
        assert 0.2 < stop_s <= 0.2 + 0.0011 and d.status().counters["watchdog_trips"] == 1
    finally:
        d.close()


def test_estop_is_confirmed_by_the_disarm_and_resent_until_then_dead(sim_rover):
    clock, rover, d = make(sim_rover, estop_repeats=1, estop_timeout_s=1.0)
    try:
        cycle(d, clock, BodyVelocity(0.5, 0, 0))
        rover.ignore_disarm = True
        t0 = clock()
        d.estop("button")
        run_io(d, rover, clock, 0.5)
        forced = [t for t, m in rover.messages("COMMAND_LONG", t0)
                  if m.command == p.CMD_COMPONENT_ARM_DISARM and m.param2 == p.FORCE_ARM_DISARM]  # fmt: skip
        assert forced[0] == t0 and len(forced) >= 3 and not d.estop_confirmed
        assert all(b - a == pytest.approx(0.2, abs=1e-3) for a, b in zip(forced, forced[1:], strict=False))
        assert d.health is not Health.DEAD
        run_io(d, rover, clock, 0.6)
        assert d.health is Health.DEAD and any("e-stop not confirmed by 1" in e for e in d.status().errors)
        rover.ignore_disarm = False
        run_io(d, rover, clock, 0.5)
        assert d.estop_confirmed and not rover.armed
    finally:
        d.close()


def test_no_heartbeat_at_activation_says_what_came_instead(sim_rover):
    clock, rover, d = make(sim_rover, activate=False, target_system=7)  # the rover is system 1
    try:
        with pytest.raises(HardwareError, match=r"a HEARTBEAT from system 7 .*ignored meanwhile: \d+ other system"):
            d.activate()
    finally:
        d.close()
