"""The CAN drive's safety on simulated time (SimClock), against ODrive CAN Simple axes written
from the public protocol (conftest.SimODrive): the whole command path and the feedback path as
property tests, and one fault test per item found in the drive (issue: hardware safety)."""

from __future__ import annotations

import math
import struct

import can
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from modlearn.hardware import BodyVelocity, HardwareError, Health, SafeDrive, SimClock, within_limits
from modlearn_hw_can import protocol as proto
from modlearn_hw_can.config import CanDriveConfig
from modlearn_hw_can.drive import FEEDBACK_MARGIN, CanDrive

NODES = (0, 1, 2)
HB, ESTOP, SET_STATE, ENC, VEL = 1, 2, 7, 9, 13

any_float = st.one_of(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True),
                      st.sampled_from([math.inf, -math.inf, math.nan, 1e308, -1e308, 1.7e308, 5e-324]))  # fmt: skip
f32 = st.one_of(st.floats(width=32, allow_nan=True, allow_infinity=True, allow_subnormal=True),
                st.sampled_from([math.inf, -math.inf, math.nan, 3.4e38, -3.4e38, 1.4e-45]))
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def make(sim_odrive, profile: str = "odrive", sim_kw: dict | None = None, **cfg):
    clock = SimClock(10.0)
    sim = sim_odrive(clock, NODES, **(sim_kw or {}))
    config = CanDriveConfig(profile=profile, **cfg)
    d = CanDrive(config, bus_factory=sim.bus, threads=False, clock=clock)
    d.configure()
    d.activate()
    return clock, sim, d


def make_generic(sim_generic):
    """The generic profile's drive on its simulated controller, configured and active, at time 0."""
    clock = SimClock()
    cfg = CanDriveConfig(profile="generic")
    sim = sim_generic(clock, cfg)
    d = CanDrive(cfg, bus_factory=sim.bus, threads=False, clock=clock)
    d.configure()
    d.activate()
    return clock, cfg, sim, d


def cycle(d: CanDrive, clock: SimClock, v: BodyVelocity = BodyVelocity(), dt: float = 0.01) -> None:
    clock.advance(dt)
    d.read()
    d.command(v)
    d.write()


def run_threads(d: CanDrive, clock: SimClock, seconds: float, step: float = 0.0001) -> None:
    """The drive's two threads on simulated time: the receive thread takes each frame as it
    comes (every ``step``), the supervisor runs when :meth:`CanDrive.supervisor_pass` says;
    no control loop (it is stalled)."""
    end, next_pass = clock() + seconds, clock()
    while clock() < end:
        d._on_frames_now()
        if clock() >= next_pass:
            next_pass = clock() + d.supervisor_pass()
        clock.advance(step)


def motor_limit(d: CanDrive) -> float:
    return d.config.limits.max_motor_speed * (1 + 1e-9)


# --- the whole command path --------------------------------------------------------------------


@settings(max_examples=60, **SETTINGS)
@given(cmds=st.lists(st.tuples(any_float, any_float, any_float, st.floats(0, 0.2)), min_size=1, max_size=25))
def test_odrive_command_path_sends_only_finite_in_limit_speeds(sim_odrive, cmds):
    """command -> limits -> IK -> encoder -> frame bytes, decoded back as an axis would."""
    clock, sim, d = make(sim_odrive)
    try:
        since = clock()
        for vx, vy, w, dt in cmds:
            clock.advance(dt)
            d.read()
            v = BodyVelocity(vx, vy, w)
            if v.is_finite():
                d.command(v)
            else:
                with pytest.raises(ValueError):
                    d.command(v)
            d.write()
            assert within_limits(d._vel, d.config.limits)
        frames = sim.velocities(since)
        assert len(frames) >= len(cmds) * len(NODES)  # every cycle sent a command to every axis
        for _, node, rev_s, torque in frames:
            assert node in NODES and torque == 0.0
            assert math.isfinite(rev_s) and abs(rev_s * 2 * math.pi) <= motor_limit(d) * (1 + 1e-6)  # f32 rounding
        assert d.health is not Health.DEAD
    finally:
        d.close()


@settings(max_examples=40, **SETTINGS)
@given(cmds=st.lists(st.tuples(any_float, any_float, any_float, st.floats(0, 0.2)), min_size=1, max_size=15))
def test_generic_command_path_sends_only_finite_in_limit_speeds(sim_generic, cmds):
    """The generic controller's WHEEL_CMD, decoded with its DBC as the controller does."""
    clock, cfg, sim, d = make_generic(sim_generic)
    try:
        for vx, vy, w, dt in cmds:
            clock.advance(dt)
            d.read()
            v = BodyVelocity(vx, vy, w)
            if v.is_finite():
                d.command(v)
            d.write()
        assert len(sim.commands) >= len(cmds)
        lim = cfg.limits.max_motor_speed + 0.01  # the DBC's 0.01 rad/s resolution
        assert all(math.isfinite(x) and abs(x) <= lim for _, speeds in sim.commands for x in speeds)
    finally:
        d.close()


@pytest.mark.parametrize("profile", ["generic", "odrive"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e308, 61.0])
def test_encoders_refuse_non_finite_or_over_limit_speeds(profile, bad):
    codec = proto.make_codec(CanDriveConfig(profile=profile))
    with pytest.raises(ValueError, match="not finite or above the limit"):
        codec.wheels([0.0, bad, 0.0])


# --- the feedback path ---------------------------------------------------------------------------

ids = st.one_of(st.integers(0, 0x7FF), st.sampled_from([n << 5 | c for n in (*NODES, 5) for c in (HB, ENC, ESTOP, VEL)]))
payloads = st.one_of(
    st.binary(max_size=8),
    st.tuples(f32, f32).map(lambda t: struct.pack("<ff", *t)),
    st.tuples(st.integers(0, 2**32 - 1), st.integers(0, 255)).map(lambda t: struct.pack("<IBBBB", t[0], t[1], 0, 0, 0)),
)
frames = st.tuples(ids, payloads, st.sampled_from(["data"] * 8 + ["extended", "remote", "error"]))


def classify(fid: int, data: bytes, kind: str, d: CanDrive) -> tuple[str, bool, bool]:
    """What a correct host does with a frame: (counter, degrades, kills) -- written from the
    protocol, independently of the drive's decoder."""
    if kind == "error":
        return "ignored_error_frame", bool(fid & proto.CAN_ERR_BUSOFF), False
    if kind == "extended":
        return "ignored_extended_id", False, False
    if kind == "remote":
        return "ignored_remote", False, False
    node, cmd = fid >> 5, fid & 0x1F
    if cmd not in (HB, ENC):
        return "ignored_unknown_id", False, False
    if node not in NODES:
        return "ignored_foreign_node", False, False
    if len(data) != 8:
        return "ignored_bad_length", True, False
    if cmd == ENC:
        pos, vel = struct.unpack("<ff", data)
        ok = math.isfinite(pos) and math.isfinite(vel) and abs(vel) * 2 * math.pi <= FEEDBACK_MARGIN * 60.0
        return ("feedback", False, False) if ok else ("ignored_bad_value", True, False)
    err, state = struct.unpack_from("<IB", data)  # any uint8 state: only 8 (closed loop) is running
    return "heartbeat", False, err != 0 or state != 8


def message(fid: int, data: bytes, kind: str) -> can.Message:
    if kind == "remote":
        return can.Message(arbitration_id=fid, is_remote_frame=True, dlc=len(data), is_extended_id=False)
    return can.Message(arbitration_id=fid | (0x10000000 if kind == "extended" else 0), data=data,
                       is_extended_id=kind == "extended", is_error_frame=kind == "error")  # fmt: skip


@settings(max_examples=80, **SETTINGS)
@given(batch=st.lists(st.lists(frames, max_size=6), min_size=1, max_size=12))
def test_any_frame_under_any_id_never_raises_and_health_says_what_happened(sim_odrive, batch):
    clock, sim, d = make(sim_odrive)
    try:
        expect: dict[str, int] = {}
        degraded = dead = False
        before = dict(d.status().counters)
        since = clock()
        for group in batch:
            for fid, data, kind in group:
                key, deg, kill = classify(fid, data, kind, d)
                expect[key] = expect.get(key, 0) + 1
                degraded |= deg
                dead |= kill
                sim.to_host.append(message(fid, data, kind))
            cycle(d, clock, BodyVelocity(0.2, 0.1, 0.3))  # read() must not raise
            st_ = d.status()
            assert all(math.isfinite(v) for v in (st_.odometry.x, st_.odometry.y, st_.odometry.theta,
                                                  *st_.odometry.velocity.as_tuple(), *st_.wheel_speeds))  # fmt: skip
        c = d.status().counters
        for key, n in expect.items():
            if key.startswith("ignored_"):
                assert c.get(key, 0) - before.get(key, 0) == n, key
        assert (d.health is Health.DEAD) == dead, d.status().errors
        if degraded and not dead:
            assert d.health is Health.DEGRADED
        if not degraded and not dead:
            assert d.health is Health.OK, d.status().errors
        assert len({t for t, *_ in sim.velocities(since)}) == len(batch)  # every cycle sent its commands
    finally:
        d.close()


# --- one fault test per item found -------------------------------------------------------------


def test_item1_a_huge_command_is_clamped_and_zero_commands_bring_the_wheels_back(sim_odrive):
    clock, sim, d = make(sim_odrive)
    try:
        cycle(d, clock, BodyVelocity(1.5e308, 0, 0))
        cycle(d, clock, BodyVelocity(1.7e308, 0, 0))
        assert all(math.isfinite(v) for _, _, v, _ in sim.velocities())
        t = clock()
        for _ in range(50):
            cycle(d, clock, BodyVelocity())
        assert all(v == 0.0 for _, _, v, _ in sim.velocities(t + 0.1))
    finally:
        d.close()


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan, 1e30])
def test_item2_a_non_finite_encoder_estimate_is_ignored_counted_and_degrades(sim_odrive, bad):
    clock, sim, d = make(sim_odrive)
    try:
        for _ in range(3):
            cycle(d, clock, BodyVelocity(0.3, 0, 0.5))
        sim.inject(1 << 5 | ENC, struct.pack("<ff", 0.0, bad))
        for _ in range(20):
            cycle(d, clock, BodyVelocity(0.3, 0, 0.5))
        st_ = d.status()
        assert st_.counters["ignored_bad_value"] == 1 and st_.health is Health.DEGRADED
        assert all(math.isfinite(v) for v in (st_.odometry.x, st_.odometry.theta, *st_.wheel_speeds))
        assert st_.odometry.velocity.vx == pytest.approx(0.3, abs=1e-3)  # the good frames after it are used
    finally:
        d.close()


def test_item3_estop_is_resent_to_the_node_that_drops_it_then_dead(sim_odrive):
    clock, sim, d = make(sim_odrive, estop_repeats=1)
    try:
        cycle(d, clock, BodyVelocity(0.3, 0, 0))
        sim.drop_estop = {2}
        t0 = clock()
        d.estop("test")
        run_threads(d, clock, 0.2)
        assert not d.estop_confirmed and d.status().counters["estop_unconfirmed_nodes"] == 1
        assert sorted(n for t, n in sim.sent(ESTOP, t0) if t == t0) == [0, 1, 2]  # at once, to every node
        resent = [t for t, n in sim.sent(ESTOP, t0 + 1e-9)]
        assert {n for t, n in sim.sent(ESTOP, t0 + 1e-9)} == {2}  # then only to the one that has not confirmed
        gaps = [b - a for a, b in zip([t0, *resent], resent, strict=False)]
        assert all(g == pytest.approx(d.estop_resend_s, abs=3e-4) for g in gaps)
        assert d.health is not Health.DEAD
        run_threads(d, clock, 0.35)
        assert d.health is Health.DEAD and "e-stop not confirmed by 2 within 0.5 s" in d.status().errors
        assert all(v == 0.0 for _, _, v, _ in sim.velocities(t0 + 1e-9))
    finally:
        d.close()


def test_item3_estop_confirmed_only_when_every_node_shows_idle(sim_odrive):
    clock, sim, d = make(sim_odrive)
    try:
        t0 = clock()
        d.estop("test")
        run_threads(d, clock, 0.05)
        assert d.estop_confirmed and d.status().counters["estop_confirmed"] == 1
        confirmed_after = max(t for t, _ in sim.sent(ESTOP, t0))  # nothing re-sent once confirmed
        assert confirmed_after == t0
    finally:
        d.close()


def test_item4_activation_needs_every_axis_in_closed_loop(sim_odrive):
    clock = SimClock()
    sim = sim_odrive(clock, NODES)
    sim.refuse_closed_loop = {1}
    d = CanDrive(CanDriveConfig(profile="odrive"), bus_factory=sim.bus, threads=False, clock=clock)
    d.configure()
    try:
        with pytest.raises(HardwareError, match=r"node 1 \(axis state 1, error 0x0\) did not reach closed loop"):
            d.activate()
        assert all(sim.axes[n].state == 1 for n in NODES)  # every axis disarmed again
    finally:
        d.close()


def test_item4_an_axis_leaving_closed_loop_without_an_error_is_a_fault(sim_odrive):
    clock, sim, d = make(sim_odrive)
    try:
        cycle(d, clock, BodyVelocity(0.3, 0, 0))
        sim.set_state(2, 1)  # IDLE, no error
        t = clock()
        for _ in range(3):
            cycle(d, clock, BodyVelocity(0.3, 0, 0))
        assert d.health is Health.DEAD
        assert "node 2 left closed loop without an error (axis state 1)" in d.status().errors
        assert all(v == 0.0 for tt, _, v, _ in sim.velocities(t + 0.011))
        assert all(sim.axes[n].state == 1 for n in NODES)  # disarmed
    finally:
        d.close()


def test_item5_heartbeat_loss_stops_the_wheels_at_the_timeout_while_the_loop_is_stalled(sim_odrive):
    """The control loop stalls (no read, no write); the supervisor stops the wheels at the
    heartbeat timeout. Prints the stop time (the README's table)."""
    clock, sim, d = make(sim_odrive)
    try:
        cycle(d, clock, BodyVelocity(0.5, 0, 0))
        run_threads(d, clock, 0.05)  # the watchdog has stopped the wheels; now the heartbeats go
        sim.silent = {1}
        last_hb = max(t for t in _heartbeat_times(sim, 1))
        silent_at = clock()
        run_threads(d, clock, 0.7)
        stops = [t for t, n in sim.sent(SET_STATE, silent_at)]
        assert d.health is Health.DEAD and "lost heartbeat from node 1 (none for 0.5 s)" in d.status().errors
        stop_s = stops[0] - last_hb
        print(f"heartbeat loss: wheels stopped {stop_s * 1000:.1f} ms after the last heartbeat (timeout 500 ms)")
        assert 0.5 < stop_s <= 0.5 + 0.0011
    finally:
        d.close()


def _heartbeat_times(sim, node):
    # the simulated axes send a heartbeat every heartbeat_s from their start
    t, out = sim._next_hb - sim.heartbeat_s, []
    while t > sim._next_hb - 100 * sim.heartbeat_s:
        out.append(t)
        t -= sim.heartbeat_s
    return out


def test_item5_the_watchdog_zeroes_at_its_timeout_whatever_the_loop_does(sim_odrive):
    clock, sim, d = make(sim_odrive)
    try:
        for _ in range(20):
            cycle(d, clock, BodyVelocity(0.5, 0, 0))
        last_write = clock()
        run_threads(d, clock, 0.3)
        zero = [t for t, _, v, _ in sim.velocities(last_write + 1e-9) if v == 0.0]
        stop_s = zero[0] - last_write
        print(f"stalled loop: zero velocity {stop_s * 1000:.1f} ms after the last write (watchdog 100 ms)")
        assert 0.1 < stop_s <= 0.1 + 0.0011
        assert d.status().counters["watchdog_trips"] == 1
    finally:
        d.close()


# --- heartbeat axis states (review finding 7) ----------------------------------------------------


@settings(max_examples=120, **SETTINGS)
@given(node=st.sampled_from(NODES), state=st.integers(0, 255), error=st.integers(0, 2**32 - 1))
def test_any_uint8_axis_state_and_uint32_error_is_a_live_heartbeat_and_only_closed_loop_runs(sim_odrive, node, state,
                                                                                            error):  # fmt: skip
    """Newer firmware has states above 14 (0.6: 15, 16); every uint8 state keeps the node alive
    (no ``ignored_bad_value``, no lost heartbeat), and anything but closed loop without an error
    is a fault that names the state number."""
    clock, sim, d = make(sim_odrive)
    try:
        cycle(d, clock, BodyVelocity(0.2, 0, 0))
        sim.set_state(node, state, error)
        for _ in range(3):
            cycle(d, clock, BodyVelocity(0.2, 0, 0))
        st_ = d.status()
        assert st_.counters.get("ignored_bad_value", 0) == 0 and st_.counters.get("heartbeat_timeouts", 0) == 0
        if state == 8 and error == 0:
            assert st_.health is Health.OK and not st_.errors
        else:
            expect = (f"node {node}: axis error 0x{error:08x} (axis state {state})" if error else
                      f"node {node} left closed loop without an error (axis state {state})")  # fmt: skip
            assert st_.health is Health.DEAD and st_.errors == (expect,)
    finally:
        d.close()


@settings(max_examples=15, **SETTINGS)
@given(state=st.integers(0, 255).filter(lambda s: s != 8))
def test_activation_names_an_unknown_axis_state_instead_of_a_missing_heartbeat(sim_odrive, state):
    clock = SimClock()
    sim = sim_odrive(clock, NODES)
    sim.refuse_closed_loop = {1}
    sim.set_state(1, state)
    d = CanDrive(CanDriveConfig(profile="odrive", startup_timeout_s=0.05), bus_factory=sim.bus, threads=False,
                 clock=clock)  # fmt: skip
    d.configure()
    try:
        late = rf"^node 1 \(axis state {state}, error 0x0\) did not reach closed loop"
        with pytest.raises(HardwareError, match=late):
            d.activate()
    finally:
        d.close()


# --- the age of the wheel feedback (review finding 3) --------------------------------------------

LIMIT = 0.01 * 10  # feedback_period_s * feedback_stale_periods (the defaults)


def test_no_cyclic_encoder_messages_make_every_node_stale_after_ten_periods(sim_odrive):
    """An ODrive with encoder_msg_rate_ms = 0 and no requests: DEGRADED once no estimate came for
    LIMIT since activation, one error per node naming it and the age; nothing measured."""
    clock, sim, d = make(sim_odrive, sim_kw={"encoder_s": 0.0})
    try:
        t0 = clock()
        while clock() + 0.01 - t0 <= LIMIT - 1e-9:
            cycle(d, clock, BodyVelocity(0.3, 0, 0))
            assert d.health is Health.OK, (clock() - t0, d.status().errors)
        while clock() - t0 <= LIMIT + 0.011:
            cycle(d, clock, BodyVelocity(0.3, 0, 0))
        st_ = d.status()
        assert st_.health is Health.DEGRADED
        assert [e.split(",")[0] for e in st_.errors] == [f"node {n}: stale wheel feedback" for n in NODES]
        ages = [float(e.split(" for ")[1].split(" s ")[0]) for e in st_.errors]
        assert all(LIMIT < a <= LIMIT + 0.011 for a in ages), st_.errors
        assert all("no Get_Encoder_Estimates" in e and "not used" in e for e in st_.errors)
        assert st_.counters["feedback_stale"] == 3 and st_.counters["feedback_stale_nodes"] == 3
        assert st_.odometry.velocity == BodyVelocity() and st_.wheel_speeds == (0.0, 0.0, 0.0)
        pose = (st_.odometry.x, st_.odometry.y, st_.odometry.theta)
        for _ in range(10):
            cycle(d, clock, BodyVelocity(0.3, 0, 0))
        st_ = d.status()
        assert (st_.odometry.x, st_.odometry.y, st_.odometry.theta) == pose  # no motion integrated from nothing
        assert st_.counters["feedback_stale"] == 3 and len(st_.errors) == 3  # once per stale spell, not per cycle
        assert not sim.requests() and "encoder_requests" not in st_.counters  # off by default
        assert st_.health is Health.DEGRADED and sim.velocities(clock() - 0.005)  # still driving (DEGRADED, not DEAD)
    finally:
        d.close()


def test_one_node_goes_stale_its_speed_is_not_held_and_it_recovers(sim_odrive):
    clock, sim, d = make(sim_odrive)
    try:
        for _ in range(30):
            cycle(d, clock, BodyVelocity(0.3, 0, 0))
        assert d.status().odometry.velocity.vx == pytest.approx(0.3, abs=1e-6)
        held = d.status().wheel_speeds[1]
        assert held != 0.0
        sim.mute_encoder = {1}
        last = clock()  # node 1's last estimate came in this cycle
        while clock() + 0.01 - last <= LIMIT - 1e-9:
            cycle(d, clock, BodyVelocity(0.3, 0, 0))
            assert d.health is Health.OK and d.status().wheel_speeds[1] == held
        while clock() - last <= LIMIT + 0.011:
            cycle(d, clock, BodyVelocity(0.3, 0, 0))
        st_ = d.status()
        assert st_.health is Health.DEGRADED and len(st_.errors) == 1 and st_.errors[0].startswith("node 1: stale")
        assert st_.wheel_speeds[1] == 0.0 and st_.wheel_speeds[0] != 0.0  # not held, the others still measured
        assert st_.odometry.velocity == BodyVelocity() and st_.counters["feedback_stale_nodes"] == 1
        sim.mute_encoder = set()
        for _ in range(2):
            cycle(d, clock, BodyVelocity(0.3, 0, 0))
        st_ = d.status()
        assert st_.counters["feedback_stale_nodes"] == 0 and st_.wheel_speeds[1] == held
        assert st_.odometry.velocity.vx == pytest.approx(0.3, abs=1e-6)
        while clock() - last < LIMIT + SafeDrive.degraded_hold_s + 0.05:
            cycle(d, clock, BodyVelocity(0.3, 0, 0))
        assert d.health is Health.OK
    finally:
        d.close()


@settings(max_examples=60, **SETTINGS)
@given(periods=st.floats(1.5, 30.0), gap=st.integers(0, 60), node=st.sampled_from(NODES))
def test_a_gap_in_the_encoder_messages_degrades_exactly_when_it_exceeds_the_configured_periods(sim_odrive, periods,
                                                                                              gap, node):  # fmt: skip
    """The control loop and the axes at 10 ms; node's estimates stop for ``gap`` cycles. The
    largest age the drive sees is ``gap`` cycles (+- one for the phase of the two clocks)."""
    limit = 0.01 * periods
    assume(abs(gap * 0.01 - limit) > 0.0115)
    clock, sim, d = make(sim_odrive, feedback_stale_periods=periods)
    try:
        for _ in range(3):
            cycle(d, clock, BodyVelocity(0.2, 0, 0))
        sim.mute_encoder = {node}
        for _ in range(gap):
            cycle(d, clock, BodyVelocity(0.2, 0, 0))
        sim.mute_encoder = set()
        for _ in range(2):
            cycle(d, clock, BodyVelocity(0.2, 0, 0))
        st_ = d.status()
        stale = gap * 0.01 > limit
        assert (st_.health is Health.DEGRADED) == stale, (gap, limit, st_.errors)
        assert st_.counters.get("feedback_stale", 0) == int(stale)
        assert all(e.startswith(f"node {node}: stale") for e in st_.errors)
        assert st_.counters["feedback_stale_nodes"] == 0  # fresh again
    finally:
        d.close()


def test_generic_wheel_feedback_is_supervised_too(sim_generic):
    clock, _cfg, sim, d = make_generic(sim_generic)
    try:
        for _ in range(20):
            cycle(d, clock, BodyVelocity(0.3, 0, 0))
        assert d.health is Health.OK and d.status().odometry.velocity.vx == pytest.approx(0.3, abs=0.01)
        sim.mute_encoder = {0}
        for _ in range(12):
            cycle(d, clock, BodyVelocity(0.3, 0, 0))
        st_ = d.status()
        assert st_.health is Health.DEGRADED and st_.errors[0].startswith("node 0: stale wheel feedback, no WHEEL_FB")
        assert st_.wheel_speeds == (0.0, 0.0, 0.0) and st_.odometry.velocity == BodyVelocity()
    finally:
        d.close()


def test_request_encoder_polls_every_node_by_rtr_and_keeps_the_feedback_fresh(sim_odrive):
    """Cyclic encoder messages off, ``odrive.request_encoder``: one remote frame per node per
    read() (11-bit id node << 5 | 0x009, DLC 8), answered for the next read; no staleness."""
    clock, sim, d = make(sim_odrive, sim_kw={"encoder_s": 0.0}, odrive={"request_encoder": True})
    try:
        t0 = clock()
        n = 100
        for _ in range(n):
            cycle(d, clock, BodyVelocity(0.3, 0, 0.5))
        st_ = d.status()
        assert st_.health is Health.OK and not st_.errors, st_.errors
        assert st_.odometry.velocity.vx == pytest.approx(0.3, abs=1e-6)
        assert st_.odometry.velocity.omega == pytest.approx(0.5, abs=1e-6)
        reqs = sim.requests(t0)
        assert len(reqs) == n * len(NODES) == st_.counters["encoder_requests"]
        assert {m.arbitration_id for _, m in reqs} == {node << 5 | ENC for node in NODES}
        assert all(m.is_remote_frame and not m.is_extended_id and m.dlc == 8 for _, m in reqs)
    finally:
        d.close()


@settings(max_examples=40, **SETTINGS)
@given(period=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, -0.01])),
       periods=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1.0, 0.5, -3.0])))
def test_feedback_age_settings_are_checked_with_one_message_naming_the_field(period, periods):
    from pydantic import ValidationError

    ok_period = math.isfinite(period) and period > 0
    ok_periods = math.isfinite(periods) and periods > 1
    if ok_period and ok_periods:
        cfg = CanDriveConfig(feedback_period_s=period, feedback_stale_periods=periods)
        assert (cfg.feedback_period_s, cfg.feedback_stale_periods) == (period, periods)
        return
    with pytest.raises(ValidationError) as info:
        CanDriveConfig(feedback_period_s=period, feedback_stale_periods=periods)
    bad = {e["loc"][0] for e in info.value.errors()}
    assert bad == {n for n, ok in (("feedback_period_s", ok_period), ("feedback_stale_periods", ok_periods)) if not ok}


def test_a_silent_nodes_last_speed_is_not_held_after_it_killed_the_drive(sim_odrive):
    clock, sim, d = make(sim_odrive)
    try:
        for _ in range(20):
            cycle(d, clock, BodyVelocity(0.3, 0, 0))
        assert d.status().wheel_speeds[2] != 0.0
        sim.silent = {2}  # no heartbeat, no estimates: DEAD at the heartbeat timeout
        for _ in range(60):
            cycle(d, clock, BodyVelocity(0.3, 0, 0))
        st_ = d.status()
        assert st_.health is Health.DEAD and "lost heartbeat from node 2 (none for 0.5 s)" in st_.errors
        assert any(e.startswith("node 2: stale wheel feedback") for e in st_.errors)
        assert st_.wheel_speeds[2] == 0.0 and st_.odometry.velocity == BodyVelocity()
    finally:
        d.close()


@pytest.mark.parametrize("dt", [0.01, 0.05, 0.2])
def test_polled_feedback_is_stale_after_that_many_unanswered_requests_at_any_loop_rate(sim_odrive, dt):
    """With ``odrive.request_encoder`` the expected period is the loop's (if longer than
    feedback_period_s): a 5 Hz loop is not stale by itself; a node that stops answering is after
    feedback_stale_periods (10) unanswered requests."""
    clock, sim, d = make(sim_odrive, sim_kw={"encoder_s": 0.0}, odrive={"request_encoder": True},
                         watchdog_s=max(0.1, 2 * dt))  # a slow loop needs a longer host watchdog  # fmt: skip
    try:
        for _ in range(15):
            cycle(d, clock, BodyVelocity(0.3, 0, 0), dt=dt)
        assert d.health is Health.OK and not d.status().errors
        assert d.status().odometry.velocity.vx == pytest.approx(0.3, abs=1e-6)
        sim.mute_encoder = {0}  # the request of the last cycle was answered already; read k has k - 1 unanswered
        for k in range(1, 14):
            cycle(d, clock, BodyVelocity(0.3, 0, 0), dt=dt)
            assert (d.status().counters.get("feedback_stale", 0) == 1) == (k - 1 > 10), (k, d.status().errors)
        (err,) = d.status().errors
        assert err.startswith("node 0: stale wheel feedback, no Get_Encoder_Estimates for")
        assert d.health is Health.DEGRADED
    finally:
        d.close()


@settings(max_examples=30, **SETTINGS)
@given(stale=st.lists(f32, min_size=3, max_size=3))
def test_activation_zeroes_the_input_velocity_an_axis_kept_before_it_enters_closed_loop(sim_odrive, stale):
    """An ODrive axis keeps its last Set_Input_Vel through IDLE and closed loop starts on it (0.5
    can_simple.cpp stores the input in any state; Axis::start_closed_loop_control does not reset it):
    after a host crash or an ODrive watchdog trip a new activation would spin each wheel at the old
    speed until the first write(). Every axis must enter closed loop with input_vel 0."""
    clock = SimClock(10.0)
    sim = sim_odrive(clock, NODES)
    for n, v in zip(NODES, stale, strict=True):
        sim.axes[n].input_vel = v  # what the previous host left behind
    d = CanDrive(CanDriveConfig(profile="odrive"), bus_factory=sim.bus, threads=False, clock=clock)
    try:
        d.configure()
        d.activate()
        assert sorted(n for n, _ in sim.closed_loop_entries) == list(NODES)
        assert all(v == 0.0 for _, v in sim.closed_loop_entries), sim.closed_loop_entries
        for n in NODES:  # per node: Set_Input_Vel 0 sent before Set_Axis_State CLOSED_LOOP
            frames = [(m.arbitration_id & 0x1F, bytes(m.data)) for _, m in sim.from_host if m.arbitration_id >> 5 == n]
            closed = frames.index((SET_STATE, struct.pack("<Q", proto.AXIS_CLOSED_LOOP)))
            assert (VEL, struct.pack("<ff", 0.0, 0.0)) in frames[:closed]
    finally:
        d.close()
