"""The CAN drive: a :class:`modlearn.hardware.Drive` for an omni-wheel base over python-can.

Threads: python-can's :class:`can.Notifier` receive thread (with a listener that never lets an
exception escape, and an ``on_error`` so that bus errors do not end the thread), and the host
watchdog. Both are joined by ``cleanup``. The control loop never blocks on the bus: received
frames are decoded in the receive thread into a bounded deque (oldest dropped and counted when
full), sends use ``send_timeout_s`` (0: fail at once, counted, when a queue is full).

python-can and cantools are imported when the drive is configured, not with this module.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, ClassVar

from modlearn.hardware import BodyVelocity, HardwareError, LifecycleError, LifecycleState, SafeDrive

from modlearn_hw_can.config import CanDriveConfig
from modlearn_hw_can.kinematics import OmniKinematics, desaturate

ARM_GRACE_S = 0.15  #: device errors reported this soon after arming may predate the arming


class CanDrive(SafeDrive):
    """Omni-wheel base and kicker over CAN, generic controller or ODrive CAN Simple (kind ``can``).

    The safety behaviour (command checks, latched e-stop and DEAD, limits, watchdog timing,
    counters, errors, health) is :class:`~modlearn.hardware.SafeDrive`'s; this class adds the bus.

    Extra context keyword (tests): ``bus_factory`` -- a zero-argument callable returning a
    ``can.BusABC``, used instead of ``can.Bus(interface, channel, bitrate)``.
    """

    kind: ClassVar[str] = "can"
    Config: ClassVar[type[CanDriveConfig]] = CanDriveConfig
    stall_error: ClassVar[str] = "control loop stalled: host watchdog sent zero velocity"

    def __init__(self, config: CanDriveConfig | None = None, *, bus_factory: Callable[[], Any] | None = None,
                 **context: Any) -> None:  # fmt: skip
        super().__init__(config, **context)
        self.config: CanDriveConfig
        self.kin = OmniKinematics(self.config.kinematics)
        self.n_wheels = self.kin.n_wheels
        self._bus_factory = bus_factory
        self.bus: Any = None
        self.codec: Any = None
        self._notifier: Any = None
        self._tx_lock = threading.Lock()
        self._rx: deque = deque(maxlen=self.config.rx_queue)
        self._reopen = threading.Event()
        self._wd_stop = threading.Event()
        self._wd_thread: threading.Thread | None = None
        self._error_times: deque[float] = deque(maxlen=self.config.error_frame_limit)
        self._reset_motion()

    def _reset_motion(self) -> None:
        super()._reset_motion()
        n = self.n_wheels
        self._wheel_cmd = [0.0] * n  # wheel rad/s
        self._motor_fb = [0.0] * n
        self._pose = [0.0, 0.0, 0.0]
        self._last_read: float | None = None
        self._kick_seq = 0
        self._device_kick_count: int | None = None
        self._hb_seen: dict[int, float] = {}
        self._hb_counter = 0
        self._armed_at = 0.0

    def _die(self, reason: str) -> None:
        """Stop the wheels, disarm and latch DEAD (no automatic re-arm: deactivate + activate)."""
        if self._latch_dead(reason):
            self._send(self.codec.arm(False))

    # --- bus -----------------------------------------------------------------------------------

    def _open(self) -> None:
        import can

        from modlearn_hw_can.protocol import open_bus

        self.bus = self._bus_factory() if self._bus_factory else open_bus(self.config)
        self._notifier = can.Notifier(self.bus, [_Listener(self)], timeout=0.02)

    def _close_bus(self) -> None:
        if self._notifier is not None:
            self._notifier.stop(timeout=2.0)
            self._notifier = None
        if self.bus is not None:
            try:
                self.bus.shutdown()
            except Exception:
                pass
            self.bus = None

    def _reopen_bus(self) -> None:
        """Bounded retry: close, wait (doubling), open; DEAD after ``max_retries`` failures."""
        self._reopen.clear()
        self._error("bus error: re-opened the bus")
        delay = self.config.retry_backoff_s
        for attempt in range(self.config.max_retries + 1):
            self._close_bus()
            if attempt:
                time.sleep(delay)
                delay *= 2
            try:
                self._open()
            except Exception as exc:
                self._count("reopen_failures")
                last = f"{type(exc).__name__}: {exc}"
                continue
            self._count("reopens")
            self._reopen.clear()
            return
        self._dead = True
        self._error(f"bus lost: {self.config.max_retries + 1} open attempts failed ({last})")

    def _send(self, msgs: list[Any], *, deadline_s: float = 0.0) -> bool:
        """Send frames; a failed frame is counted (and retried until ``deadline_s`` if given)."""
        import can

        ok = True
        end = time.perf_counter() + deadline_s
        with self._tx_lock:
            bus = self.bus
            if bus is None:
                return False
            for msg in msgs:
                while True:
                    try:
                        bus.send(msg, timeout=self.config.send_timeout_s)
                        break
                    except can.CanOperationError as exc:
                        self._count("tx_errors")
                        if "closed" in str(exc).lower():
                            self._reopen.set()
                            ok = False
                            break
                    except (can.CanError, OSError, ValueError):
                        self._count("tx_errors")
                    if time.perf_counter() >= end:
                        ok = False
                        break
                    time.sleep(0.0005)
        return ok

    # called from the receive thread
    def _on_frame(self, msg: Any) -> None:
        from modlearn_hw_can.protocol import CAN_ERR_BUSOFF, HOST, Ignored

        try:
            frame = self.codec.decode(msg, HOST)
        except Ignored as ig:
            self._count(f"ignored_{ig.reason}")
            if ig.reason == "error_frame":
                now = time.perf_counter()
                self._error_times.append(now)
                if msg.arbitration_id & CAN_ERR_BUSOFF:
                    self._count("bus_off")
                    self._reopen.set()
                elif len(self._error_times) == self._error_times.maxlen and now - self._error_times[0] < 1.0:
                    self._error("bus error frames above the limit")
            return
        if len(self._rx) == self._rx.maxlen:
            self._count("rx_overflow")
            self._degrade()
        self._rx.append((time.perf_counter(), frame))

    def _on_bus_error(self, exc: Exception) -> None:
        self._count("rx_errors")
        self._reopen.set()
        time.sleep(0.01)  # a closed bus fails at once: do not spin

    # --- lifecycle ---------------------------------------------------------------------------

    def on_configure(self) -> None:
        from modlearn_hw_can.protocol import make_codec

        self.codec = make_codec(self.config)
        try:
            self._open()
        except Exception as exc:
            raise HardwareError(f"cannot open CAN bus {self.config.interface}:{self.config.channel}: {exc}") from exc
        self._wd_stop.clear()
        self._wd_thread = threading.Thread(target=self._watchdog, name="modlearn-can-watchdog", daemon=True)
        self._wd_thread.start()

    def on_activate(self) -> None:
        self._rearm()
        self._rx.clear()
        start = time.perf_counter()
        while True:  # every node must be alive before the wheels are armed
            self._drain(time.perf_counter())
            missing = [n for n in self.codec.nodes if self._hb_seen.get(n, -1.0) < start]
            if not missing:
                break
            if time.perf_counter() - start > self.config.startup_timeout_s:
                raise HardwareError(f"no heartbeat from node(s) {missing} within {self.config.startup_timeout_s} s")
            time.sleep(0.005)
        self._send(self.codec.clear_errors() if self.config.profile == "odrive" else [])
        self._send(self.codec.arm(True))
        self._armed_at = self._last_write = time.perf_counter()

    def on_deactivate(self) -> None:
        self.stop()
        self._send(self.codec.arm(False))

    def on_cleanup(self) -> None:
        self._wd_stop.set()
        if self._wd_thread is not None:
            self._wd_thread.join(timeout=2.0)
            self._wd_thread = None
        self._close_bus()

    # --- the cycle ---------------------------------------------------------------------------

    def _drain(self, now: float) -> None:
        """Apply the frames the receive thread queued (control-loop thread only)."""
        rx = self._rx
        while True:
            try:
                stamp, f = rx.popleft()
            except IndexError:
                break
            self._apply(stamp, f)

    def _apply(self, stamp: float, f: Any) -> None:
        from modlearn_hw_can import protocol as p

        if f.name == "WHEEL_FB":
            self._motor_fb = [f.signals[f"Wheel{i}_Vel"] for i in range(self.n_wheels)]
        elif f.name == "Get_Encoder_Estimates":
            i = self.codec.nodes.index(f.node)
            self._motor_fb[i] = f.signals["Vel_Estimate"] * 2 * math.pi
        elif f.name == "STATUS":
            self._hb_seen[0] = stamp
            state, errors = int(f.signals["State"]), int(f.signals["Errors"])
            kc = int(f.signals["Kick_Count"])
            if self._device_kick_count is not None:
                self._kicks += (kc - self._device_kick_count) % 256
            self._device_kick_count = kc
            if state == p.STATE_ESTOP:
                self._estop_confirmed = True
                if not self._estop:
                    self._estop = True
                    self._error("e-stop engaged at the controller")
            if errors & p.ERR_WATCHDOG:
                self._error("controller watchdog tripped")
            if state == p.STATE_FAULT and self.lifecycle is LifecycleState.ACTIVE:
                self._die(f"controller fault (errors 0x{errors:04x})")
        elif f.name == "Heartbeat":
            self._hb_seen[f.node] = stamp
            err, state = int(f.signals["Axis_Error"]), int(f.signals["Axis_State"])
            if self._estop and state == p.AXIS_IDLE:
                self._estop_confirmed = True
            elif err and self.lifecycle is LifecycleState.ACTIVE and not self._estop and stamp > self._armed_at + ARM_GRACE_S:
                self._die(f"node {f.node}: axis error 0x{err:08x}")

    def read(self, now: float | None = None) -> None:
        if self.lifecycle is LifecycleState.UNCONFIGURED:
            raise LifecycleError("CanDrive.read() before configure()")
        now = time.perf_counter() if now is None else now
        if self._reopen.is_set() and not self._dead:
            self._reopen_bus()
        self._check_rx_thread()
        self._drain(now)
        if self.lifecycle is LifecycleState.ACTIVE and not self._dead:
            timeout = self.config.heartbeat_timeout_s
            for node in self.codec.nodes:
                seen = self._hb_seen.get(node)
                if seen is None or now - seen > timeout:
                    self._die(f"lost heartbeat from node {node}")
                    break
        wheels = self.kin.from_motor(self._motor_fb)
        vx, vy, w = self.kin.body_velocity(wheels)
        self._measured = BodyVelocity(vx, vy, w)
        if self._last_read is not None:
            dt = min(max(now - self._last_read, 0.0), 0.5)
            x, y, th = self._pose
            c, s = math.cos(th), math.sin(th)
            self._pose = [x + (c * vx - s * vy) * dt, y + (s * vx + c * vy) * dt, th + w * dt]
        self._last_read = now

    def _check_rx_thread(self) -> None:
        readers = getattr(self._notifier, "_readers", [])
        if self._notifier is not None and readers and not any(getattr(r, "is_alive", lambda: True)() for r in readers):
            self._count("rx_thread_restarts")
            self._reopen.set()

    def write(self, now: float | None = None) -> None:
        self._require_active("write")
        now = time.perf_counter() if now is None else now
        stopped = self._stopped
        vel = self._limited_velocity(now, stopped)
        wheels = self.kin.wheel_speeds(*vel)
        motor, k = desaturate(self.kin.to_motor(wheels), self.config.limits.max_motor_speed)
        if k < 1.0:
            self._count("desaturated")
            vel = (vel[0] * k, vel[1] * k, vel[2] * k)
        self._vel = vel
        self._wheel_cmd = list(self.kin.from_motor(motor))
        msgs = self.codec.wheels(list(motor))
        self._hb_counter += 1
        msgs += self.codec.host_heartbeat(self._hb_counter, not stopped)
        if self._kick_due(now, stopped, self.config.kicker.min_interval_s):
            self._kick_seq += 1
            msgs.append(self.codec.kick(self._kick_seq))
            if self.config.profile != "generic" or self.config.kicker.message != "kick":
                self._kicks += 1  # no kick feedback from a relay: count what was sent
        self._send(msgs)
        self._mark_written()

    def _zero_now(self) -> None:
        self._vel = (0.0, 0.0, 0.0)
        self._wheel_cmd = [0.0] * self.n_wheels
        if self.codec is not None:
            self._send(self.codec.wheels([0.0] * self.n_wheels), deadline_s=0.01)

    def _watchdog(self) -> None:
        """Host watchdog: zero velocity while the control loop does not write."""
        while not self._wd_stop.wait(self.config.watchdog_s / 4):
            if self.lifecycle is LifecycleState.ACTIVE and self._write_overdue(time.perf_counter()):
                self._zero_now()

    # --- commands from any thread ------------------------------------------------------------

    def _estop_now(self) -> None:
        if self.codec is None or self.bus is None:
            return
        for _ in range(self.config.estop_repeats):
            self._send(self.codec.estop(), deadline_s=0.05)
        self._zero_now()

    def _clear_device_estop(self) -> None:
        if self.codec is not None:
            self._send(self.codec.clear_errors(), deadline_s=0.05)

    def _wheel_status(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        measured = tuple(float(v) for v in self.kin.from_motor(self._motor_fb))
        return measured, tuple(float(v) for v in self._wheel_cmd)

    def make_emulator(self) -> Any:
        from modlearn_hw_can.emulator import MotorControllerEmulator

        return MotorControllerEmulator(self.config, bus_factory=self._bus_factory)


class _Listener:
    """The receive thread's listener: no exception escapes ``on_message_received``, and
    ``on_error`` handles bus errors so that python-can's Notifier keeps its thread running."""

    def __init__(self, drive: CanDrive) -> None:
        self.drive = drive

    def __call__(self, msg: Any) -> None:
        self.on_message_received(msg)

    def on_message_received(self, msg: Any) -> None:
        try:
            self.drive._on_frame(msg)
        except Exception:
            self.drive._count("listener_errors")

    def on_error(self, exc: Exception) -> None:
        try:
            self.drive._on_bus_error(exc)
        except Exception:
            pass

    def stop(self) -> None:
        pass
