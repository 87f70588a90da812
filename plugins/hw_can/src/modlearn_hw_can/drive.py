"""The CAN drive: a :class:`modlearn.hardware.Drive` for an omni-wheel base over python-can.

Threads: python-can's :class:`can.Notifier` receive thread (with a listener that never lets an
exception escape, and an ``on_error`` so that bus errors do not end the thread), and the
supervisor (:meth:`CanDrive.supervise`: host watchdog, heartbeat timeouts, e-stop re-sending),
which wakes at the next of their deadlines. Both are joined by ``cleanup``. The control loop
never blocks on the bus: feedback frames are decoded and checked in the receive thread into a
bounded deque (oldest dropped and counted when full), heartbeats are applied there at once (so
that their supervision does not wait for ``read()``), sends use ``send_timeout_s`` (0: fail at
once, counted, when a queue is full). ``read()`` also checks the age of every node's feedback
(stale: DEGRADED, the node's speed not used) and, with ``odrive.request_encoder``, requests it.

Constructed with ``threads=False`` (tests on simulated time) there are no threads: ``read()``,
``supervise()`` and the activation waits take the received frames from the bus themselves.

python-can and cantools are imported when the drive is configured, not with this module.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from typing import Any, ClassVar

from modlearn.hardware import BodyVelocity, HardwareError, LifecycleError, LifecycleState, SafeDrive

from modlearn_hw_can.config import CanDriveConfig
from modlearn_hw_can.kinematics import OmniKinematics, desaturate

FEEDBACK_MARGIN = 4.0  #: a measured motor speed above this times ``limits.max_motor_speed`` is implausible
#: ignored frames from our own nodes' ids (malformed): counted and health DEGRADED. Frames of other
#: ids (other devices on a shared bus) are only counted.
DEGRADING = frozenset({"bad_length", "decode_error", "bad_value", "handler_error"})


class CanDrive(SafeDrive):
    """Omni-wheel base and kicker over CAN, generic controller or ODrive CAN Simple (kind ``can``).

    The safety behaviour (command checks, latched e-stop and DEAD, limits, watchdog timing,
    counters, errors, health, e-stop re-sent until confirmed) is
    :class:`~modlearn.hardware.SafeDrive`'s; this class adds the bus, the per-frame feedback
    checks and the supervision of every node's heartbeat (liveness and axis state).

    Extra context keywords: ``bus_factory`` -- a zero-argument callable returning a
    ``can.BusABC``, used instead of ``can.Bus(interface, channel, bitrate)``; ``threads`` (default
    True) -- False: no receive or supervisor thread (see the module docstring); ``clock`` -- see
    :class:`~modlearn.hardware.SafeDrive`.
    """

    kind: ClassVar[str] = "can"
    Config: ClassVar[type[CanDriveConfig]] = CanDriveConfig
    stall_error: ClassVar[str] = "control loop stalled: host watchdog sent zero velocity"

    def __init__(self, config: CanDriveConfig | None = None, *, bus_factory: Callable[[], Any] | None = None,
                 threads: bool = True, **context: Any) -> None:  # fmt: skip
        super().__init__(config, **context)
        self.config: CanDriveConfig
        self.kin = OmniKinematics(self.config.kinematics)
        self.n_wheels = self.kin.n_wheels
        self._bus_factory = bus_factory
        self._threads = threads
        self.bus: Any = None
        self.codec: Any = None
        self._notifier: Any = None
        self._tx_lock = threading.Lock()
        self._rx: deque = deque(maxlen=self.config.rx_queue)
        self._reopen = threading.Event()
        self._wd_stop = threading.Event()
        self._wd_thread: threading.Thread | None = None
        self._error_times: deque[float] = deque(maxlen=self.config.error_frame_limit)
        self._fb_limit = FEEDBACK_MARGIN * self.config.limits.max_motor_speed
        self._reset_motion()

    @property
    def nodes(self) -> tuple[int, ...]:
        """The nodes whose heartbeat is supervised (ODrive: one axis per wheel; generic: 0)."""
        return tuple(self.config.odrive.node_ids) if self.config.profile == "odrive" else (0,)

    def _reset_motion(self) -> None:
        super()._reset_motion()
        n = self.n_wheels
        self._wheel_cmd = [0.0] * n  # wheel rad/s
        self._motor_fb = [0.0] * n
        self._pose = [0.0, 0.0, 0.0]
        self._last_read: float | None = None
        self._kick_seq = 0
        self._hb_counter = 0
        self._device_kick_count: int | None = None
        self._hb_seen: dict[int, float] = {}
        self._axis: dict[int, tuple[int, int]] = {}  # node -> (state, error) of its last heartbeat
        self._fb_seen: dict[int, float] = {}  # node -> receive time of its last wheel feedback applied
        self._fb_stale: set[int] = set()  # nodes whose feedback is stale now
        self._fb_since = math.inf  # feedback is supervised from here (activation done)
        self._running_since: dict[int, float] = {}  # node -> first heartbeat in closed loop / armed
        self._armed_at = math.inf
        self._supervising = False  # every node confirmed closed loop; its heartbeats are supervised

    def _die(self, reason: str) -> None:
        """Stop the wheels, disarm and latch DEAD (no automatic re-arm: deactivate + activate)."""
        if self._latch_dead(reason) and self.codec is not None:
            self._send(self.codec.arm(False))

    # --- bus -----------------------------------------------------------------------------------

    def _open(self) -> None:
        import can

        from modlearn_hw_can.protocol import open_bus

        self.bus = self._bus_factory() if self._bus_factory else open_bus(self.config)
        if self._threads:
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
        last = ""
        for attempt in range(self.config.max_retries + 1):
            self._close_bus()
            if attempt:
                self.sleep(delay)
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
        self._latch_dead(f"bus lost: {self.config.max_retries + 1} open attempts failed ({last})")

    def _send(self, msgs: list[Any], *, deadline_s: float = 0.0) -> bool:
        """Send frames; a failed frame is counted (and retried until ``deadline_s`` if given)."""
        import can

        ok = True
        end = self.clock() + deadline_s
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
                    if self.clock() >= end:
                        ok = False
                        break
                    self.sleep(0.0005)
        return ok

    def _pump(self) -> None:
        """Without threads: take what the bus received (at most ``rx_queue`` frames)."""
        if not self._threads:
            self._on_frames_now()

    def _on_frames_now(self) -> None:
        """What the receive thread does with the frames the bus has now (tests on simulated time)."""
        bus = self.bus
        if bus is None:
            return
        for _ in range(self.config.rx_queue):
            try:
                msg = bus.recv(timeout=0)
            except Exception:
                self._count("rx_errors")
                break
            if msg is None:
                break
            self._on_frame(msg)

    # called from the receive thread
    def _on_frame(self, msg: Any) -> None:
        """Decode and check one frame: heartbeats are applied now, feedback is queued for
        ``read()``; anything else is counted by reason (``ignored_<reason>``), and a malformed
        frame under our nodes' ids also makes health DEGRADED. Never raises."""
        from modlearn_hw_can.protocol import CAN_ERR_BUSOFF, HOST, Ignored

        now = self.clock()
        try:
            frame = self.codec.decode(msg, HOST)
            self._check_values(frame)
            if frame.name in ("Heartbeat", "STATUS"):
                self._on_heartbeat(now, frame)
                return
        except Ignored as ig:
            self._ignored(ig.reason)
            if ig.reason == "error_frame":
                self._error_times.append(now)
                if msg.arbitration_id & CAN_ERR_BUSOFF:
                    self._count("bus_off")
                    self._degrade()
                    self._reopen.set()
                elif len(self._error_times) == self._error_times.maxlen and now - self._error_times[0] < 1.0:
                    self._error("bus error frames above the limit")
            return
        except Exception:
            self._ignored("handler_error")
            return
        if len(self._rx) == self._rx.maxlen:
            self._count("rx_overflow")
            self._degrade()
        self._rx.append((now, frame))

    def _ignored(self, reason: str) -> None:
        self._count(f"ignored_{reason}")
        if reason in DEGRADING:
            self._degrade()

    def _check_values(self, f: Any) -> None:
        """``Ignored("bad_value")`` for a frame whose values are non-finite or out of range."""
        from modlearn_hw_can import protocol as p

        s, lim = f.signals, self._fb_limit
        if f.name == "Get_Encoder_Estimates":
            vel, pos = float(s["Vel_Estimate"]), float(s["Pos_Estimate"])
            ok = math.isfinite(pos) and math.isfinite(vel) and abs(vel) * 2 * math.pi <= lim
        elif f.name == "WHEEL_FB":
            vals = [float(s[f"Wheel{i}_Vel"]) for i in range(self.n_wheels)]
            ok = all(math.isfinite(v) and abs(v) <= lim for v in vals)
        elif f.name == "STATUS":
            ok = int(s["State"]) in (p.STATE_IDLE, p.STATE_ARMED, p.STATE_ESTOP, p.STATE_FAULT)
        else:
            ok = True
        if not ok:
            raise p.Ignored("bad_value")

    def _on_heartbeat(self, stamp: float, f: Any) -> None:
        """A node's heartbeat (ODrive Heartbeat / generic STATUS): liveness, e-stop confirmation,
        axis state. Once every node reached closed loop (armed), a heartbeat that shows an error
        or any other state is a fault: DEAD."""
        from modlearn_hw_can import protocol as p

        generic = f.name == "STATUS"
        s = f.signals
        node = 0 if generic else f.node
        state, err = (int(s["State"]), int(s["Errors"])) if generic else (int(s["Axis_State"]), int(s["Axis_Error"]))
        running = state == (p.STATE_ARMED if generic else p.AXIS_CLOSED_LOOP)
        fault = None
        with self._lock:
            self._hb_seen[node] = stamp
            self._axis[node] = (state, err)
            if running and stamp >= self._armed_at:
                self._running_since.setdefault(node, stamp)
            if generic:
                kc = int(s["Kick_Count"])
                if self._device_kick_count is not None:
                    self._kicks += (kc - self._device_kick_count) % 256
                self._device_kick_count = kc
                if state == p.STATE_ESTOP and not self._estop and self.lifecycle is LifecycleState.ACTIVE:
                    self._estop = True  # an e-stop engaged at the controller (its button)
                    self._estop_since = stamp
                    self._error("e-stop engaged at the controller")
                if err & p.ERR_WATCHDOG:
                    self._error("controller watchdog tripped")
            if self._estop:
                if state == (p.STATE_ESTOP if generic else p.AXIS_IDLE):
                    self._confirm_estop(node, stamp)
                return
            if self._supervising and not self._dead and self.lifecycle is LifecycleState.ACTIVE:
                if generic and state == p.STATE_FAULT:
                    fault = f"controller fault (errors 0x{err:04x})"
                elif not generic and err:
                    fault = f"node {node}: axis error 0x{err:08x} (axis state {state})"
                elif not running:
                    fault = (f"controller left the armed state (state {state}, errors 0x{err:04x})" if generic else
                             f"node {node} left closed loop without an error (axis state {state})")  # fmt: skip
        if fault is not None:
            self._die(fault)

    def _on_bus_error(self, exc: Exception) -> None:
        self._count("rx_errors")
        self._reopen.set()
        self._wd_stop.wait(0.01)  # a closed bus fails at once: do not spin

    # --- lifecycle ---------------------------------------------------------------------------

    def on_configure(self) -> None:
        from modlearn_hw_can.protocol import make_codec

        self.codec = make_codec(self.config)
        try:
            self._open()
        except Exception as exc:
            raise HardwareError(f"cannot open CAN bus {self.config.interface}:{self.config.channel}: {exc}") from exc
        self._wd_stop.clear()
        if self._threads:
            self._wd_thread = threading.Thread(target=self._supervisor, name="modlearn-can-watchdog", daemon=True)
            self._wd_thread.start()

    def _wait(self, done: Callable[[], bool], timeout: float) -> bool:
        end = self.clock() + timeout
        while True:
            self._pump()
            if done():
                return True
            if self.clock() >= end:
                return False
            self.sleep(0.002)

    def on_activate(self) -> None:
        cfg = self.config
        self._rearm()
        self._rx.clear()
        start = self.clock()
        nodes = self.nodes
        # every node must be alive before the wheels are armed
        if not self._wait(lambda: all(self._hb_seen.get(n, -math.inf) >= start for n in nodes), cfg.startup_timeout_s):
            missing = [n for n in nodes if self._hb_seen.get(n, -math.inf) < start]
            raise HardwareError(f"no heartbeat from node(s) {missing} within {cfg.startup_timeout_s} s")
        self._send(self.codec.clear_errors() if cfg.profile == "odrive" else [])
        self._armed_at = self.clock()
        self._send(self.codec.arm(True))
        self._last_write = self.clock()
        # ... and every axis must show closed loop (the generic controller: armed) in a heartbeat
        ok = self._wait(lambda: all(n in self._running_since for n in nodes) or self._estop, cfg.startup_timeout_s)
        if not ok or self._estop:
            self._send(self.codec.arm(False))
            self._zero_now()
            if self._estop:
                raise HardwareError("e-stop engaged while activating")
            late = [f"node {n} (axis state {self._axis.get(n, ('none', 0))[0]}, error 0x{self._axis.get(n, (0, 0))[1]:x})"
                    for n in nodes if n not in self._running_since]  # fmt: skip
            what = "closed loop" if cfg.profile == "odrive" else "the armed state"
            raise HardwareError(f"{', '.join(late)} did not reach {what} within {cfg.startup_timeout_s} s")
        self._last_write = self.clock()
        self._fb_since = self.clock()
        self._supervising = True

    def on_deactivate(self) -> None:
        self._supervising = False
        self.stop()
        self._send(self.codec.arm(False))

    def on_cleanup(self) -> None:
        self._wd_stop.set()
        if self._wd_thread is not None:
            self._wd_thread.join(timeout=2.0)
            self._wd_thread = None
        self._close_bus()

    # --- the cycle ---------------------------------------------------------------------------

    def _drain(self) -> None:
        """Apply the feedback the receive thread queued (control-loop thread only)."""
        rx = self._rx
        while True:
            try:
                stamp, f = rx.popleft()
            except IndexError:
                break
            try:
                self._apply(stamp, f)
            except Exception:  # checked frames cannot fail here; if one does, it is dropped
                self._ignored("handler_error")

    def _apply(self, stamp: float, f: Any) -> None:
        if f.name == "WHEEL_FB":
            self._motor_fb = [float(f.signals[f"Wheel{i}_Vel"]) for i in range(self.n_wheels)]
            self._fb_seen[0] = stamp
        elif f.name == "Get_Encoder_Estimates":
            i = self.codec.nodes.index(f.node)
            self._motor_fb[i] = float(f.signals["Vel_Estimate"]) * 2 * math.pi
            self._fb_seen[f.node] = stamp

    def _feedback_fresh(self, now: float) -> bool:
        """Check the age of every node's last wheel feedback (ODrive Get_Encoder_Estimates,
        generic WHEEL_FB), from the end of ``activate()`` while ACTIVE (DEAD included). Older than
        ``feedback_stale_periods`` periods is stale -- health DEGRADED, an error naming the node
        and the age (once per stale spell, counted ``feedback_stale``), the node's speed zeroed,
        not held. The period is ``feedback_period_s``; with ``odrive.request_encoder`` the time
        since the previous ``read()`` (or ``activate()``) if longer, so that stale means that
        many unanswered requests; every node then gets an RTR request, answered for the next
        ``read()``. Returns False while any node is stale (no measured velocity then)."""
        if self.lifecycle is not LifecycleState.ACTIVE or not math.isfinite(self._fb_since):
            return True
        cfg = self.config
        polling = cfg.profile == "odrive" and cfg.odrive.request_encoder
        period = cfg.feedback_period_s
        if polling:  # since the previous request (the previous read, or the end of activate)
            period = max(period, now - (self._fb_since if self._last_read is None else self._last_read))
        limit = period * cfg.feedback_stale_periods
        what = "Get_Encoder_Estimates" if cfg.profile == "odrive" else "WHEEL_FB"
        for i, node in enumerate(self.nodes):
            age = now - max(self._fb_seen.get(node, -math.inf), self._fb_since)
            if age <= limit:
                self._fb_stale.discard(node)
                continue
            if node not in self._fb_stale:
                self._fb_stale.add(node)
                self._count("feedback_stale")
                self._error(f"node {node}: stale wheel feedback, no {what} for {age:.3f} s (expected every "
                            f"{period:.3g} s, stale after {limit:.3g} s); its speed is not used")
            self._degrade()
            if cfg.profile == "generic":
                self._motor_fb = [0.0] * self.n_wheels
            else:
                self._motor_fb[i] = 0.0
        if polling:
            self._count("encoder_requests", len(self.nodes))
            self._send(self.codec.request_encoder(self.nodes))
        return not self._fb_stale

    def read(self, now: float | None = None) -> None:
        if self.lifecycle is LifecycleState.UNCONFIGURED:
            raise LifecycleError("CanDrive.read() before configure()")
        now = self.clock() if now is None else now
        if self._reopen.is_set() and not self._dead:
            self._reopen_bus()
        self._check_rx_thread()
        self._pump()
        self._drain()
        if not self._threads:
            self.supervise(now)
        else:  # the supervisor thread checks on time; this is a second look
            self._supervise_device(now)
        fresh = self._feedback_fresh(now)
        wheels = self.kin.from_motor(self._motor_fb)
        vx, vy, w = self.kin.body_velocity(wheels) if fresh else (0.0, 0.0, 0.0)  # nothing measured: no motion
        self._measured = BodyVelocity(vx, vy, w)
        if self._last_read is not None:
            dt = min(max(now - self._last_read, 0.0), 0.5)
            x, y, th = self._pose
            c, s = math.cos(th), math.sin(th)
            th = math.remainder(th + w * dt, 2 * math.pi)
            self._pose = [x + (c * vx - s * vy) * dt, y + (s * vx + c * vy) * dt, th]
        self._last_read = now

    def _check_rx_thread(self) -> None:
        readers = getattr(self._notifier, "_readers", [])
        if self._notifier is not None and readers and not any(getattr(r, "is_alive", lambda: True)() for r in readers):
            self._count("rx_thread_restarts")
            self._reopen.set()

    def write(self, now: float | None = None) -> None:
        self._require_active("write")
        now = self.clock() if now is None else now
        stopped = self._stopped
        vel = self._limited_velocity(now, stopped)
        wheels = self.kin.wheel_speeds(*vel)
        motor, k = desaturate(self.kin.to_motor(wheels), self.config.limits.max_motor_speed)
        if k < 1.0:
            self._count("desaturated")
            vel = (vel[0] * k, vel[1] * k, vel[2] * k)
        try:
            msgs = self.codec.wheels(list(motor))
        except ValueError as exc:  # not reachable through the limits; a wheel must not move on it
            self._count("encoder_refusals")
            self._die(f"wheel command refused by the encoder: {exc}")
            vel, motor, stopped = (0.0, 0.0, 0.0), [0.0] * self.n_wheels, True
            msgs = self.codec.wheels(motor)
        self._vel = vel
        self._wheel_cmd = list(self.kin.from_motor(motor))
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

    # --- supervision -------------------------------------------------------------------------

    def supervise(self, now: float) -> None:
        if not self._threads:
            self._pump()
        super().supervise(now)

    def _supervise_device(self, now: float) -> None:
        """Every node's heartbeat younger than ``heartbeat_timeout_s``, else DEAD."""
        if not self._supervising or self._dead:
            return
        timeout = self.config.heartbeat_timeout_s
        for node in self.nodes:
            seen = self._hb_seen.get(node)
            if seen is None or now - seen > timeout:
                self._count("heartbeat_timeouts")
                self._die(f"lost heartbeat from node {node} (none for {timeout} s)")
                break

    def next_deadline(self, now: float) -> float:
        t = super().next_deadline(now)
        if self._supervising and not self._dead and self._hb_seen:
            t = min(t, min(self._hb_seen.get(n, now) for n in self.nodes) + self.config.heartbeat_timeout_s)
        return t

    def supervisor_pass(self) -> float:
        """One pass of the supervisor thread: :meth:`supervise` now; returns the seconds until
        the next pass (the next deadline, at most ``watchdog_s / 4``)."""
        period = self.config.watchdog_s / 4
        try:
            self.supervise(self.clock())
            wait = self.next_deadline(self.clock()) - self.clock()
        except Exception:
            self._count("supervisor_errors")
            wait = period
        return min(max(wait, 0.0002), period)

    def _supervisor(self) -> None:
        while not self._wd_stop.wait(self.supervisor_pass()):
            pass

    # --- commands from any thread ------------------------------------------------------------

    def _estop_units(self) -> tuple[int, ...]:
        return self.nodes

    def _estop_now(self, units: tuple[Any, ...]) -> None:
        if self.codec is None or self.bus is None:
            return
        frames = self.codec.estop(units)
        for _ in range(self.config.estop_repeats):
            self._send(frames, deadline_s=0.05)
        self._zero_now()

    def _clear_device_estop(self) -> None:
        if self.codec is not None:
            self._send(self.codec.clear_errors(), deadline_s=0.05)

    def _add_counters(self, counters: dict[str, int]) -> None:
        counters["estop_unconfirmed_nodes"] = len(self._estop_unconfirmed)
        counters["feedback_stale_nodes"] = len(self._fb_stale)

    def _wheel_status(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        measured = tuple(float(v) for v in self.kin.from_motor(self._motor_fb))
        return measured, tuple(float(v) for v in self._wheel_cmd)

    def open_can_bus(self) -> Any:
        """Another connection to the drive's bus (:class:`modlearn.hardware.CanBusDrive`): the
        ``bus_factory``'s, else ``can.Bus`` of the config's interface, channel and bitrate."""
        from modlearn_hw_can.protocol import open_bus

        return self._bus_factory() if self._bus_factory else open_bus(self.config)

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
