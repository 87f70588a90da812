"""Every safety item on python-can's virtual bus, against the emulator."""

from __future__ import annotations

import math
import threading
import time
from contextlib import contextmanager

import can
import pytest
from modlearn.hardware import BodyVelocity, HardwareError, Health, LifecycleError
from modlearn_hw_can.config import CanDriveConfig, EmulatorConfig
from modlearn_hw_can.drive import CanDrive
from modlearn_hw_can.emulator import MotorControllerEmulator


@contextmanager
def rig(channel: str, profile: str = "generic", emulator: EmulatorConfig | None = None, **kw):
    cfg = CanDriveConfig(channel=channel, profile=profile, **kw)
    drive = CanDrive(cfg)
    emu = MotorControllerEmulator(cfg, emulator)
    emu.start()
    try:
        drive.configure()
        drive.activate()
        yield drive, emu
    finally:
        drive.close()
        emu.stop()


def run(drive: CanDrive, seconds: float, v: BodyVelocity, period: float = 0.01, kick: bool = False) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        now = time.perf_counter()
        drive.read(now)
        drive.command(v, kick=kick)
        drive.write(now)
        time.sleep(period)


def wait_for(cond, timeout: float = 1.0) -> bool:
    end = time.perf_counter() + timeout
    while time.perf_counter() < end:
        if cond():
            return True
        time.sleep(0.002)
    return cond()


@pytest.mark.parametrize("profile", ["generic", "odrive"])
def test_drives_and_reports_odometry(channel, profile):
    with rig(channel, profile) as (drive, emu):
        run(drive, 0.4, BodyVelocity(0.4, -0.2, 1.0))
        st = drive.status()
        assert st.health is Health.OK and not st.errors
        assert st.odometry.velocity.vx == pytest.approx(0.4, abs=0.01)
        assert st.odometry.velocity.vy == pytest.approx(-0.2, abs=0.01)
        assert st.odometry.velocity.omega == pytest.approx(1.0, abs=0.02)
        assert st.odometry.theta > 0.1  # integrated


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_commands_are_rejected(channel, bad):
    with rig(channel) as (drive, emu):
        run(drive, 0.15, BodyVelocity(0.3, 0, 0))
        for v in (BodyVelocity(bad, 0, 0), BodyVelocity(0, bad, 0), BodyVelocity(0, 0, bad)):
            with pytest.raises(ValueError, match="non-finite"):
                drive.command(v)
        drive.write()
        assert all(math.isfinite(w) for w in drive.status().wheel_commands)
        assert drive.status().counters["rejected_commands"] == 3
        assert drive.status().odometry.velocity.vx == pytest.approx(0.3, abs=0.01)  # previous target kept
        assert all(math.isfinite(w) for w in emu.motor_targets)


def test_speed_clamp_and_slew_limit(channel):
    with rig(channel) as (drive, emu):
        lim = drive.config.limits
        prev, steps = 0.0, []
        for _ in range(60):
            now = time.perf_counter()
            drive.read(now)
            drive.command(BodyVelocity(50.0, 0.0, 0.0))
            drive.write(now)
            v = drive._vel[0]
            steps.append(v - prev)
            prev = v
            time.sleep(0.01)
        assert max(steps) <= lim.max_accel * 0.03  # at most accel * (period + scheduling slack)
        assert prev == pytest.approx(lim.max_speed)  # clamped, not 50 m/s
        wheel_cap = lim.max_motor_speed
        assert max(abs(w) for w in emu.motor_targets) <= wheel_cap + 1e-6


def test_host_watchdog_zeroes_a_stalled_loop(channel):
    with rig(channel, watchdog_s=0.08) as (drive, emu):
        run(drive, 0.2, BodyVelocity(0.5, 0, 0))
        assert max(abs(t) for t in emu.motor_targets) > 1
        # the loop stalls: no read, no write (the stop time is measured on simulated time in test_safety_sim.py)
        assert wait_for(lambda: max(abs(t) for t in emu.motor_targets) == 0.0, 0.5)
        st = drive.status()
        assert st.counters["watchdog_trips"] == 1 and st.health is Health.DEGRADED
        assert any("stalled" in e for e in st.errors)
        run(drive, 0.1, BodyVelocity(0.5, 0, 0))  # the loop resumes: ramps up again from zero
        assert drive.status().health is not Health.DEAD


def test_device_watchdog(channel):
    with rig(channel, watchdog_s=5.0, emulator=EmulatorConfig(watchdog_s=0.05)) as (drive, emu):
        run(drive, 0.1, BodyVelocity(0.5, 0, 0))
        assert wait_for(lambda: emu.watchdog_trips >= 1, 0.5)
        assert max(abs(t) for t in emu.motor_targets) == 0.0


@pytest.mark.parametrize("profile", ["generic", "odrive"])
def test_lost_heartbeat_kills_without_rearm(channel, profile):
    with rig(channel, profile, heartbeat_timeout_s=0.15) as (drive, emu):
        run(drive, 0.15, BodyVelocity(0.5, 0, 0))
        node = drive.codec.nodes[-1]
        emu.silent.add(node)
        run(drive, 0.3, BodyVelocity(0.5, 0, 0))
        st = drive.status()
        assert st.health is Health.DEAD and any(f"node {node}" in e for e in st.errors)
        assert wait_for(lambda: max(abs(t) for t in emu.motor_targets) == 0.0, 0.3)
        emu.silent.clear()  # heartbeats come back: still dead, still stopped
        run(drive, 0.3, BodyVelocity(0.5, 0, 0))
        assert drive.status().health is Health.DEAD
        assert max(abs(t) for t in emu.motor_targets) == 0.0
        assert all(w == 0.0 for w in drive.status().wheel_commands)
        drive.deactivate()  # explicit re-arm
        drive.activate()
        run(drive, 0.2, BodyVelocity(0.5, 0, 0))
        assert drive.status().health is Health.OK and max(abs(t) for t in emu.motor_targets) > 1


def test_activate_needs_heartbeats(channel):
    drive = CanDrive(CanDriveConfig(channel=channel, startup_timeout_s=0.1))
    drive.configure()
    try:
        with pytest.raises(HardwareError, match="no heartbeat"):
            drive.activate()
        with pytest.raises(LifecycleError):
            drive.write()
    finally:
        drive.close()


def _flood(channel: str, stop: threading.Event, counter: list[int]) -> None:
    bus = can.Bus(interface="virtual", channel=channel)
    junk = [can.Message(arbitration_id=0x7A0 + (i % 8), data=bytes(8), is_extended_id=False) for i in range(8)]
    try:
        while not stop.is_set():
            for m in junk:
                bus.send(m)
            counter[0] += len(junk)
    finally:
        bus.shutdown()


@pytest.mark.parametrize("profile", ["generic", "odrive"])
def test_estop_latched_and_gets_through_under_load(channel, profile):
    with rig(channel, profile) as (drive, emu):
        run(drive, 0.15, BodyVelocity(0.5, 0.2, 0.5))
        stop, sent = threading.Event(), [0]
        flooder = threading.Thread(target=_flood, args=(channel, stop, sent))
        flooder.start()
        try:
            time.sleep(0.05)
            estopper = threading.Thread(target=drive.estop, args=("test button",))  # from another thread
            estopper.start()
            estopper.join()
            assert wait_for(lambda: emu.estop, 0.3), "e-stop did not reach the controller"
            run(drive, 0.2, BodyVelocity(0.5, 0, 0))  # commands keep coming: refused
        finally:
            stop.set()
            flooder.join()
        assert sent[0] > 500
        st = drive.status()
        assert st.estop and all(w == 0.0 for w in st.wheel_commands)
        assert wait_for(lambda: max(abs(s) for s in emu.motor_speeds) == 0.0, 0.5)
        drive.read()
        assert drive.status().counters["estop_confirmed"] == 1
        assert emu.counters["ignored_unknown_id"] > 0 or emu.counters["ignored_foreign_node"] > 0
        with pytest.raises(LifecycleError):
            drive.clear_estop()  # only while inactive
        drive.deactivate()
        with pytest.raises(LifecycleError, match="e-stop is latched"):
            drive.activate()
        drive.clear_estop()
        assert wait_for(lambda: not emu.estop, 0.3)
        drive.activate()
        run(drive, 0.2, BodyVelocity(0.5, 0, 0))
        assert max(abs(t) for t in emu.motor_targets) > 1


def test_controller_estop_button_latches_the_host(channel):
    with rig(channel) as (drive, emu):
        run(drive, 0.1, BodyVelocity(0.5, 0, 0))
        emu.estop = True  # the robot's own e-stop button
        run(drive, 0.2, BodyVelocity(0.5, 0, 0))
        st = drive.status()
        assert st.estop and any("controller" in e for e in st.errors)


def test_foreign_and_malformed_frames_are_counted(channel):
    with rig(channel) as (drive, emu):
        bus = can.Bus(interface="virtual", channel=channel)
        try:
            for m in [
                can.Message(arbitration_id=0x181, data=b"\x01\x02", is_extended_id=False),  # wrong length
                can.Message(arbitration_id=0x3FF, data=bytes(8), is_extended_id=False),  # unknown id
                can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=True),  # extended
                can.Message(arbitration_id=0x180, is_remote_frame=True, dlc=6, is_extended_id=False),
                can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes(8)),  # controller problem
            ]:
                bus.send(m)
            run(drive, 0.15, BodyVelocity(0.2, 0, 0))
        finally:
            bus.shutdown()
        c = drive.status().counters
        for key in ("ignored_bad_length", "ignored_unknown_id", "ignored_extended_id", "ignored_remote",
                    "ignored_error_frame"):  # fmt: skip
            assert c[key] >= 1, key
        assert drive.status().health is not Health.DEAD
        assert drive.status().odometry.velocity.vx == pytest.approx(0.2, abs=0.01)


def test_odrive_wrong_node_counted(channel):
    with rig(channel, "odrive") as (drive, emu):
        bus = can.Bus(interface="virtual", channel=channel)
        try:
            bus.send(can.Message(arbitration_id=(20 << 5) | 1, data=bytes(8), is_extended_id=False))
            run(drive, 0.1, BodyVelocity(0.2, 0, 0))
        finally:
            bus.shutdown()
        assert drive.status().counters["ignored_foreign_node"] >= 1


def test_receive_thread_survives_listener_errors(channel):
    with rig(channel) as (drive, emu):
        real = drive.codec.decode
        calls = [0]

        def flaky(msg, side):
            calls[0] += 1
            if calls[0] % 2:
                raise RuntimeError("listener bug")
            return real(msg, side)

        drive.codec.decode = flaky
        run(drive, 0.3, BodyVelocity(0.3, 0, 0))
        st = drive.status()
        assert st.counters["ignored_handler_error"] > 5
        assert drive._notifier._readers[0].is_alive()
        drive.codec.decode = real
        run(drive, 0.1, BodyVelocity(0.3, 0, 0))
        assert drive.status().health is not Health.DEAD
        assert drive.status().odometry.velocity.vx == pytest.approx(0.3, abs=0.01)


def test_bus_off_error_frame_reopens_the_bus(channel):
    with rig(channel) as (drive, emu):
        run(drive, 0.1, BodyVelocity(0.3, 0, 0))
        bus = can.Bus(interface="virtual", channel=channel)
        try:
            bus.send(can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8)))  # CAN_ERR_BUSOFF
        finally:
            bus.shutdown()
        run(drive, 0.3, BodyVelocity(0.3, 0, 0))
        st = drive.status()
        assert st.counters["bus_off"] == 1 and st.counters["reopens"] == 1
        assert st.health is Health.DEGRADED
        assert st.odometry.velocity.vx == pytest.approx(0.3, abs=0.01)


def test_closed_bus_is_reopened(channel):
    with rig(channel) as (drive, emu):
        run(drive, 0.1, BodyVelocity(0.3, 0, 0))
        drive.bus.shutdown()  # the adapter went away under us
        run(drive, 0.3, BodyVelocity(0.3, 0, 0))
        st = drive.status()
        assert st.counters["reopens"] >= 1 and st.health is Health.DEGRADED
        assert st.odometry.velocity.vx == pytest.approx(0.3, abs=0.01)


def test_bus_reopen_is_bounded_then_dead(channel):
    opened = []

    def factory():
        if len(opened) >= 2:  # the adapter is gone for good after the first open (+ emulator)
            raise can.CanInitializationError("no such device")
        bus = can.Bus(interface="virtual", channel=channel)
        opened.append(bus)
        return bus

    cfg = CanDriveConfig(channel=channel, max_retries=2, retry_backoff_s=0.01)
    drive = CanDrive(cfg, bus_factory=factory)
    emu = MotorControllerEmulator(cfg, bus_factory=factory)
    emu.start()
    try:
        drive.configure()
        drive.activate()
        drive.bus.shutdown()
        run(drive, 0.2, BodyVelocity(0.3, 0, 0))
        st = drive.status()
        assert st.health is Health.DEAD and st.counters["reopen_failures"] == 3  # bounded: max_retries + 1
        assert any("bus lost" in e for e in st.errors)
    finally:
        drive.close()
        emu.stop()


def test_full_receive_queue_never_blocks(channel):
    with rig(channel, rx_queue=16) as (drive, emu):
        run(drive, 0.05, BodyVelocity(0.1, 0, 0))
        bus = can.Bus(interface="virtual", channel=channel)
        fb = drive.codec.generic.get_message_by_name("WHEEL_FB")
        try:
            for _ in range(500):  # the control loop is busy elsewhere; feedback piles up
                bus.send(can.Message(arbitration_id=0x181, data=fb.encode({f"Wheel{i}_Vel": 0 for i in range(4)}),
                                     is_extended_id=False))  # fmt: skip
            time.sleep(0.1)
        finally:
            bus.shutdown()
        drive.read()
        assert drive.status().counters["rx_overflow"] > 100
        assert len(drive._rx) == 0


def test_full_peer_queue_never_blocks_a_write(channel):
    with rig(channel) as (drive, emu):
        stuck = can.Bus(interface="virtual", channel=channel, rx_queue_size=1)  # a node that never reads
        timeouts = []
        real_send = drive.bus.send

        def send(msg, timeout=None):  # every send of the cycle is non-blocking
            timeouts.append(timeout)
            return real_send(msg, timeout=timeout)

        drive.bus.send = send
        try:
            for _ in range(30):
                drive.read()
                drive.command(BodyVelocity(0.2, 0, 0))
                drive.write()
                time.sleep(0.005)
        finally:
            stuck.shutdown()
        assert timeouts and all(t == 0.0 for t in timeouts)
        assert drive.status().counters["tx_errors"] > 0


@pytest.mark.parametrize("profile", ["generic", "odrive"])
def test_soak_100hz(channel, profile):
    """A bounded soak at 100 Hz with the real threads: no fault, no tx error or overflow, every
    kick confirmed, a clean thread-free shutdown (the autouse fixture checks the thread count).
    The loop's own lateness is the machine's, not the drive's: it is not asserted (the drive's
    timing is tested on an injected clock)."""
    with rig(channel, profile) as (drive, emu):
        period, n = 0.01, 200
        nxt = time.perf_counter()
        for i in range(n):
            now = time.perf_counter()
            drive.read(now)
            v = BodyVelocity(0.5 * math.sin(i / 20), 0.3 * math.cos(i / 30), math.sin(i / 10))
            drive.command(v, kick=i % 60 == 0)
            drive.write(now)
            nxt += period
            slack = nxt - time.perf_counter()
            if slack > 0:
                time.sleep(slack)
        st = drive.status()
        assert st.health is Health.OK and not st.errors, st.errors
        assert st.counters.get("tx_errors", 0) == 0 and st.counters.get("rx_overflow", 0) == 0
        assert (st.kicks, emu.kicks) == (4, 4)


def test_fuzzed_frames_under_every_id_never_raise_out_of_read(channel):
    """Found item 2 with the real threads: random frames, half of them under the nodes' own
    heartbeat and encoder ids, while the loop runs; read() never raises, every cycle writes."""
    import random

    rng = random.Random(16)
    with rig(channel, "odrive") as (drive, emu):
        own = [n << 5 | c for n in drive.nodes for c in (0x001, 0x009)]
        bus = can.Bus(interface="virtual", channel=channel)
        writes = 0
        try:
            for _ in range(200):
                for _ in range(15):
                    fid = rng.choice(own) if rng.random() < 0.5 else rng.randrange(0x800)
                    data = bytes(rng.randrange(256) for _ in range(rng.choice((8, 8, 8, rng.randrange(9)))))
                    bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
                drive.read()
                drive.command(BodyVelocity(0.2, 0.0, 0.3))
                drive.write()
                writes += 1
                st = drive.status()
                assert all(math.isfinite(v) for v in (st.odometry.x, st.odometry.y, st.odometry.theta, *st.wheel_speeds))
        finally:
            bus.shutdown()
        assert writes == 200 and drive._hb_counter >= 200

        def ignored() -> int:
            return sum(v for k, v in drive.status().counters.items() if k.startswith("ignored_"))

        # the receive thread runs on its own: on a loaded machine it is still working through the
        # 3000 frames when the loop ends (CI once counted 457 of them at this point)
        assert wait_for(lambda: ignored() > 1000, 10.0), drive.status().counters
        st = drive.status()
        assert st.counters.get("ignored_handler_error", 0) == 0
        assert st.health is not Health.OK  # garbage under our own ids: DEGRADED, or DEAD on a heartbeat out of closed loop
        if st.health is Health.DEAD:  # the wheels were stopped
            assert wait_for(lambda: max(abs(t) for t in emu.motor_targets) == 0.0, 0.5)


def test_estop_is_resent_to_a_node_that_drops_it_then_dead(channel):
    """Found item 3 with the real threads: one node ignores its Estop frames; the others stop
    and confirm, the drive re-sends to that node alone and goes DEAD at estop_timeout_s."""
    with rig(channel, "odrive", estop_repeats=1) as (drive, emu):
        run(drive, 0.1, BodyVelocity(0.3, 0, 0))
        emu.drop_estop.add(2)
        drive.estop("test")
        assert wait_for(lambda: emu.counters["estop_dropped"] >= 4, 1.0)  # re-sent, not once
        st = drive.status()
        assert st.estop and not drive.estop_confirmed and st.counters["estop_unconfirmed_nodes"] == 1
        assert emu.axes[0].estop and emu.axes[1].estop and not emu.axes[2].estop
        assert wait_for(lambda: drive.status().health is Health.DEAD, 1.0)
        assert any("e-stop not confirmed by 2" in e for e in drive.status().errors)
        assert wait_for(lambda: max(abs(t) for t in emu.motor_targets) == 0.0, 0.5)  # disarmed by the DEAD stop


@pytest.mark.parametrize("request_encoder", [False, True])
def test_odrive_without_cyclic_encoder_messages(channel, request_encoder):
    """The emulator's axes with encoder_msg_rate_ms = 0 (feedback_period_s 0): without requests
    every node's feedback goes stale (DEGRADED, named, nothing measured); with
    odrive.request_encoder the drive polls by RTR, the emulator answers, odometry is measured."""
    emu_cfg = EmulatorConfig(feedback_period_s=0.0)
    with rig(channel, "odrive", emulator=emu_cfg, odrive={"request_encoder": request_encoder}) as (drive, emu):
        run(drive, 0.4, BodyVelocity(0.4, 0.0, 0.5))
        st = drive.status()
        if request_encoder:
            assert st.health is Health.OK and not st.errors, st.errors
            assert st.odometry.velocity.vx == pytest.approx(0.4, abs=0.02)
            assert emu.counters["Get_Encoder_Estimates_requests"] >= 3 * 10  # 10 ms cycles for 0.4 s, slack for a loaded machine
        else:
            assert st.health is Health.DEGRADED
            assert sorted(e.split(":")[0] for e in st.errors) == [f"node {n}" for n in drive.nodes]
            assert all("stale wheel feedback" in e for e in st.errors)
            assert st.odometry.velocity == BodyVelocity() and emu.counters["Get_Encoder_Estimates_requests"] == 0
            assert max(abs(t) for t in emu.motor_targets) > 1  # still driving: DEGRADED, not DEAD
