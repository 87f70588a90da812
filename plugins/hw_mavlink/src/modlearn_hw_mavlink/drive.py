"""The MAVLink drive: a :class:`modlearn.hardware.Drive` behind an autopilot, over pymavlink.

One I/O thread (started by ``configure``, joined by ``cleanup``) receives and parses the link
(:class:`~modlearn_hw_mavlink.protocol.FrameReader`), tracks the vehicle's HEARTBEAT and
telemetry, matches COMMAND_ACKs to the commands waiting for them, sends our HEARTBEAT every
``heartbeat_period_s``, and runs the safety checks: vehicle heartbeat loss, the host watchdog
(no ``write()`` for ``watchdog_s``: zero setpoint, re-sent), the vehicle leaving our mode or
disarming while ACTIVE, and the latched e-stop repeated until the vehicle shows it disarmed.
Mode changes and arming (``activate``/``deactivate``) wait for their COMMAND_ACK in the calling
thread; the kick and the safety actions of the I/O thread never block.

pymavlink is imported when the drive is configured, not with this module.
"""

from __future__ import annotations

import errno
import math
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

from modlearn.hardware import BodyVelocity, HardwareError, Health, LifecycleError, LifecycleState, SafeDrive

from modlearn_hw_mavlink import protocol as p
from modlearn_hw_mavlink.config import MavlinkDriveConfig
from modlearn_hw_mavlink.modes import Mode, drive_mode, hold_mode, mode_name, resolve_mode

TELEMETRY_STALE_S = 0.5  #: velocity telemetry older than this is not used for the measured velocity
RX_BATCH = 256  #: datagrams handled per I/O-loop pass before the periodic checks run
# telemetry outside these bounds is implausible for a ground robot (ignored, counted, DEGRADED)
ANGLE_MAX = 4 * math.pi  #: |roll|, |pitch|, |yaw| [rad] (MAVLink gives -pi..pi)
RATE_MAX = 100.0  #: |angular rate| [rad/s]
POSITION_MAX = 1e6  #: |local position| [m]
SPEED_MAX = 100.0  #: |velocity| [m/s]


def _plausible(values: tuple[float, ...], bounds: tuple[float, ...]) -> bool:
    return all(math.isfinite(v) and abs(v) <= b for v, b in zip(values, bounds, strict=True))


@dataclass(frozen=True)
class Telemetry:
    """The vehicle's state as last reported (NED frame, radians; None: not received yet)."""

    heartbeat_age_s: float | None = None
    mode: str | None = None
    custom_mode: int | None = None
    armed: bool = False
    system_status: int | None = None
    attitude: tuple[float, float, float] | None = None  #: roll, pitch, yaw
    rates: tuple[float, float, float] | None = None  #: rollspeed, pitchspeed, yawspeed
    position_ned: tuple[float, float, float] | None = None
    velocity_ned: tuple[float, float, float] | None = None
    battery_v: float | None = None
    battery_a: float | None = None
    battery_pct: int | None = None
    status_texts: tuple[tuple[int, str], ...] = ()  #: (severity, text), the last 20


@dataclass
class _Pending:
    command: int
    params: tuple[float, ...]
    name: str
    deadline: float
    attempts: int = 1
    result: int | None = None
    event: threading.Event = field(default_factory=threading.Event)
    on_done: Callable[[int | None], None] | None = None


class MavlinkDrive(SafeDrive):
    """Omni base and kicker behind a MAVLink autopilot (kind ``mavlink``).

    The safety behaviour (command checks, latched e-stop and DEAD, limits, watchdog timing,
    counters, errors, health) is :class:`~modlearn.hardware.SafeDrive`'s; this class adds the
    link, the vehicle's modes and arming, and the vehicle's own health (battery, system status).

    Extra context keywords: ``connection_factory`` -- a zero-argument callable returning a
    pymavlink connection, used instead of :func:`~modlearn_hw_mavlink.protocol.open_connection`;
    ``threads`` (default True) -- False: no I/O thread, :meth:`poll` is called by the caller (and
    by ``read()`` and the waits of ``activate``/``deactivate``), for tests on simulated time;
    ``clock`` -- see :class:`~modlearn.hardware.SafeDrive`.

    On UDP the link takes datagrams only from the vehicle's address (``udpout``: the address
    connected to; ``udpin``: the address of the first autopilot HEARTBEAT of ``target_system``),
    and messages only from ``target_system`` (and ``target_component`` if not 0).
    """

    kind: ClassVar[str] = "mavlink"
    Config: ClassVar[type[MavlinkDriveConfig]] = MavlinkDriveConfig
    stall_error: ClassVar[str] = "control loop stalled: zero setpoint sent"
    estop_resend_s: ClassVar[float] = 0.2  #: the forced disarm is re-sent this often until confirmed

    def __init__(self, config: MavlinkDriveConfig | None = None, *,
                 connection_factory: Callable[[], Any] | None = None, threads: bool = True,
                 **context: Any) -> None:  # fmt: skip
        super().__init__(config, **context)
        self._threads = threads
        self._peer: tuple[str, int] | None = None  # the vehicle's UDP address, once known
        self.config: MavlinkDriveConfig
        self.mode: Mode = drive_mode(self.config)
        self.hold: Mode = hold_mode(self.config)
        self._factory = connection_factory
        self.conn: Any = None
        self._reader: p.FrameReader | None = None
        self._tx_lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._io_stop = threading.Event()
        self._io_thread: threading.Thread | None = None
        self._pending: dict[int, deque[_Pending]] = {}
        self._boot = self.clock()
        self._texts: deque[tuple[int, str]] = deque(maxlen=20)
        self._reset_vehicle()
        self._reset_motion()

    def _reset_vehicle(self) -> None:
        self._hb_last: float | None = None
        self._hb_count = 0
        self._custom_mode: int | None = None
        self._armed = False
        self._system_status: int | None = None
        self._att: tuple[float, ...] | None = None
        self._att_t = -math.inf
        self._lpos: tuple[float, ...] | None = None
        self._lpos_t = -math.inf
        self._battery: tuple[float | None, float | None, int | None] = (None, None, None)
        self._warned_vehicle_type = False

    def _reset_motion(self) -> None:
        super()._reset_motion()
        self._origin: tuple[float, float, float] | None = None
        self._last_zero = 0.0
        self._kick_off_at: float | None = None
        self._supervise = False

    # --- bookkeeping -------------------------------------------------------------------------

    @property
    def health(self) -> Health:
        """:class:`~modlearn.hardware.SafeDrive`'s health, DEGRADED also on a low battery or a
        critical vehicle."""
        health = super().health
        if health is not Health.OK:
            return health
        v = self._battery[0]
        if self.config.battery_min_v > 0 and v is not None and v < self.config.battery_min_v:
            return Health.DEGRADED
        if self._system_status in (p.MAV_STATE_CRITICAL, p.MAV_STATE_EMERGENCY):
            return Health.DEGRADED
        return Health.OK

    # --- sending -----------------------------------------------------------------------------

    def _time_boot_ms(self) -> int:
        return int((self.clock() - self._boot) * 1000) & 0xFFFFFFFF

    def _tx(self, fn: str, *args: Any, **kw: Any) -> bool:
        """Call ``conn.mav.<fn>_send``; a failed send is counted, never raised."""
        conn = self.conn
        if conn is None:
            return False
        try:
            with self._tx_lock:
                getattr(conn.mav, fn + "_send")(*args, **kw)
            return True
        except Exception:
            self._count("tx_errors")
            return False

    def _send_heartbeat(self) -> None:
        self._tx("heartbeat", p.MAV_TYPE_ONBOARD_CONTROLLER, p.MAV_AUTOPILOT_INVALID, 0, 0, p.MAV_STATE_ACTIVE)
        self._count("heartbeats_sent")

    def _send_motion(self, vx: float, vy: float, w: float) -> None:
        try:
            self._encode_motion(vx, vy, w)
        except ValueError as exc:  # not reachable through the limits; the vehicle must not move on it
            self._count("encoder_refusals")
            self._vel = (0.0, 0.0, 0.0)
            self._encode_motion(0.0, 0.0, 0.0)
            self._die(f"setpoint refused by the encoder: {exc}", action="zero")

    def _encode_motion(self, vx: float, vy: float, w: float) -> None:
        cfg = self.config
        ts, tc = cfg.target_system, cfg.target_component
        if cfg.motion == "rc_override":
            self._tx("rc_channels_override", ts, tc, *p.rc_override_channels(vx, vy, w, cfg.rc))
        elif cfg.motion == "manual_control":
            a = p.manual_control_axes(vx, vy, w, cfg.manual_control)
            self._tx("manual_control", ts, a["x"], a["y"], a["z"], a["r"], 0)
        else:
            f = p.position_target_fields(vx, vy, w, strafe=cfg.firmware != "ardupilot_rover")
            self._tx("set_position_target_local_ned", self._time_boot_ms(), ts, tc, f["coordinate_frame"],
                     f["type_mask"], f["x"], f["y"], f["z"], f["vx"], f["vy"], f["vz"], f["afx"], f["afy"],
                     f["afz"], f["yaw"], f["yaw_rate"])  # fmt: skip
        self._count("setpoints_sent")

    def _zero_now(self) -> None:
        self._vel = (0.0, 0.0, 0.0)
        self._send_motion(0.0, 0.0, 0.0)
        self._last_zero = self.clock()

    # --- commands ----------------------------------------------------------------------------

    def _send_command(self, pend: _Pending) -> None:
        prm = (tuple(pend.params) + (0.0,) * 7)[:7]
        self._tx("command_long", self.config.target_system, self.config.target_component, pend.command,
                 pend.attempts - 1, *prm)  # fmt: skip
        self._count("commands_sent")

    def _submit(self, command: int, params: tuple[float, ...], name: str,
                on_done: Callable[[int | None], None] | None = None) -> _Pending:  # fmt: skip
        pend = _Pending(command, params, name, self.clock() + self.config.command_timeout_s, on_done=on_done)
        with self._lock:
            self._pending.setdefault(command, deque()).append(pend)
        self._send_command(pend)
        return pend

    def command_blocking(self, command: int, *params: float, name: str) -> int:
        """Send a COMMAND_LONG and wait for its COMMAND_ACK (re-sent with the confirmation count
        up to ``command_retries`` times); returns the MAV_RESULT. ``HardwareError`` on no ACK."""
        if threading.current_thread() is self._io_thread:
            raise RuntimeError("command_blocking() from the I/O thread")
        pend = self._submit(command, tuple(params), name)
        while True:
            if self._event_wait(pend.event, max(0.0, pend.deadline - self.clock()) + 0.001):
                return int(pend.result)  # type: ignore[arg-type]
            with self._lock:
                if pend.event.is_set():
                    continue
                if self.clock() < pend.deadline:  # IN_PROGRESS moved the deadline
                    continue
                if pend.attempts > self.config.command_retries:
                    self._drop_pending(pend)
                    self._count("command_timeouts")
                    raise HardwareError(f"{name}: no COMMAND_ACK after {pend.attempts} attempt(s) "
                                        f"of {self.config.command_timeout_s} s")  # fmt: skip
                pend.attempts += 1
                pend.deadline = self.clock() + self.config.command_timeout_s
                self._count("command_retries")
            self._send_command(pend)

    def command_async(self, command: int, *params: float, name: str,
                      on_done: Callable[[int | None], None] | None = None) -> None:  # fmt: skip
        """Send a COMMAND_LONG; the I/O thread re-sends it until ACKed or out of retries, then
        calls ``on_done(result)`` (``None``: never acknowledged)."""
        self._submit(command, tuple(params), name, on_done)

    def _drop_pending(self, pend: _Pending) -> None:
        q = self._pending.get(pend.command)
        if q is not None and pend in q:
            q.remove(pend)

    def _expect(self, command: int, *params: float, name: str) -> None:
        res = self.command_blocking(command, *params, name=name)
        if res != p.RESULT_ACCEPTED:
            self._count("commands_rejected")
            raise HardwareError(f"{name} rejected by the vehicle: MAV_RESULT_{p.RESULT_NAMES.get(res, res)}")

    def _event_wait(self, event: threading.Event, timeout: float) -> bool:
        """Wait for ``event``; without the I/O thread, polling the link on the drive's clock."""
        if self._threads:
            return event.wait(timeout)
        end = self.clock() + timeout
        while not event.is_set() and self.clock() < end:
            self.poll(self.clock())
            if not event.is_set():
                self.sleep(0.002)
        return event.is_set()

    def _wait_vehicle(self, pred: Callable[[], bool], what: str, timeout: float) -> None:
        end = self.clock() + timeout
        with self._changed:
            while not pred():
                left = end - self.clock()
                if left <= 0:
                    raise HardwareError(f"{what} not seen in the vehicle's HEARTBEAT within {timeout} s")
                if self._threads:
                    self._changed.wait(min(left, 0.05))
                else:
                    self.poll(self.clock())
                    if not pred():
                        self.sleep(0.002)

    def set_mode(self, mode: Mode) -> None:
        """MAV_CMD_DO_SET_MODE, ACK checked, then the HEARTBEAT must show the mode."""
        self._expect(p.CMD_DO_SET_MODE, p.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode.param2, mode.param3,
                     name=f"set mode {mode.name}")  # fmt: skip
        self._wait_vehicle(lambda: self._custom_mode == mode.custom_mode, f"mode {mode.name}",
                           self.config.confirm_timeout_s)

    def set_armed(self, armed: bool, *, force: bool = False) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM, ACK checked, then the HEARTBEAT must show it. ``force``:
        param2 21196 (MAVLink's force value; ArduPilot's forced disarm), but 2989 to force an arm
        on ArduPilot, which skips its arming checks only for that (GCS.h ``magic_force_arm_value``)."""
        magic = p.ARDUPILOT_FORCE_ARM if armed and self.config.firmware == "ardupilot_rover" else p.FORCE_ARM_DISARM
        self._expect(p.CMD_COMPONENT_ARM_DISARM, 1.0 if armed else 0.0, magic if force else 0.0,
                     name="arm" if armed else "disarm")  # fmt: skip
        self._wait_vehicle(lambda: self._armed == armed, "armed" if armed else "disarmed",
                           self.config.confirm_timeout_s)

    # --- receiving (I/O thread) ----------------------------------------------------------------

    def _on_bytes(self, data: bytes) -> None:
        assert self._reader is not None
        for m in self._reader.feed(data):
            if isinstance(m, p.Bad):
                self._count(f"ignored_{m.reason}")
                continue
            try:
                self._on_message(m)
            except Exception:
                self._count("handler_errors")

    def _on_message(self, m: Any) -> None:
        cfg = self.config
        if m.get_srcSystem() != cfg.target_system:
            self._count("ignored_other_system")
            return
        t = m.get_type()
        if cfg.target_component and m.get_srcComponent() != cfg.target_component:
            self._count("ignored_other_component")
            return
        now = self.clock()
        self._count(f"rx_{t.lower()}")
        with self._changed:
            if t == "HEARTBEAT":
                self._on_heartbeat(m, now)
                self._changed.notify_all()
            elif t == "COMMAND_ACK":
                self._on_ack(m, now)
            elif t == "ATTITUDE":
                att = (m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed)
                if not _plausible(att, (ANGLE_MAX,) * 3 + (RATE_MAX,) * 3):
                    self._ignore_bad_value()
                    return
                self._att = att
                self._att_t = now
            elif t == "LOCAL_POSITION_NED":
                lpos = (m.x, m.y, m.z, m.vx, m.vy, m.vz)
                if not _plausible(lpos, (POSITION_MAX,) * 3 + (SPEED_MAX,) * 3):
                    self._ignore_bad_value()
                    return
                self._lpos = lpos
                self._lpos_t = now
            elif t == "SYS_STATUS":
                v = None if m.voltage_battery == 0xFFFF else m.voltage_battery / 1000.0
                a = None if m.current_battery < 0 else m.current_battery / 100.0
                pct = None if m.battery_remaining < 0 else int(m.battery_remaining)
                self._battery = (v, a, pct)
            elif t == "STATUSTEXT":
                text = m.text if isinstance(m.text, str) else bytes(m.text).decode("utf-8", "replace")
                text = text.rstrip("\x00")
                self._texts.append((int(m.severity), text))
                if m.severity <= cfg.statustext_severity:
                    self._error(f"vehicle: {text}")

    def _ignore_bad_value(self) -> None:
        """Telemetry with a non-finite or implausible value: ignored, counted, DEGRADED."""
        self._count("ignored_bad_value")
        self._degrade()

    def _on_heartbeat(self, m: Any, now: float) -> None:
        if m.autopilot == p.MAV_AUTOPILOT_INVALID:  # another companion or GCS on the vehicle's id
            self._count("ignored_non_autopilot_heartbeat")
            return
        self._hb_last = now
        self._hb_count += 1
        if not self._warned_vehicle_type and self.config.firmware == "ardupilot_rover" and (
                m.type not in (p.MAV_TYPE_GROUND_ROVER, p.MAV_TYPE_SURFACE_BOAT)
                or m.autopilot != p.MAV_AUTOPILOT_ARDUPILOTMEGA):  # fmt: skip
            self._warned_vehicle_type = True  # once per link: its mode numbers may mean other modes
            self._count("vehicle_type_mismatch")
            self._error(f"vehicle HEARTBEAT type {m.type}, autopilot {m.autopilot} is not an ArduPilot Rover or boat "
                        f"(type 10/11, autopilot 3) as firmware: ardupilot_rover expects; its mode numbers may "
                        f"mean other modes", degrade=False)  # fmt: skip
        self._custom_mode = int(m.custom_mode)
        self._armed = bool(m.base_mode & p.MAV_MODE_FLAG_SAFETY_ARMED)
        self._system_status = int(m.system_status)
        if self._estop and not self._armed:
            self._confirm_estop(self.config.target_system, now)
        if self._supervise and not self._dead and not self._estop:
            if self._custom_mode != self.mode.custom_mode:
                self._die(f"vehicle left mode {self.mode.name} for "
                          f"{mode_name(self.config.firmware, self._custom_mode)}", action="zero")  # fmt: skip
            elif self.config.arm and not self._armed:
                self._die("vehicle disarmed while active", action="zero")

    def _on_ack(self, m: Any, now: float) -> None:
        # MAVLink 2 COMMAND_ACK names the requester (ArduPilot fills in its ids; routers and
        # MAVProxy forward every ACK to every endpoint): an ACK for another GCS is not ours.
        # 0 is "anyone" (and what a MAVLink 1 ACK, without the fields, decodes to).
        ts, tc = int(getattr(m, "target_system", 0) or 0), int(getattr(m, "target_component", 0) or 0)
        if ts not in (0, self.config.source_system) or tc not in (0, self.config.source_component):
            self._count("ignored_ack_for_other")
            return
        q = self._pending.get(int(m.command))
        if not q:
            if self._estop and m.command == p.CMD_COMPONENT_ARM_DISARM and m.result == p.RESULT_ACCEPTED:
                self._confirm_estop(self.config.target_system, now)  # the forced disarm was carried out
            else:
                self._count("ignored_unexpected_ack")
            return
        pend = q[0]
        if m.result == p.RESULT_IN_PROGRESS:
            pend.deadline = now + self.config.command_timeout_s
            return
        q.popleft()
        pend.result = int(m.result)
        pend.event.set()
        if pend.on_done is not None:
            try:
                pend.on_done(pend.result)
            except Exception:
                self._count("handler_errors")

    # --- the I/O thread ----------------------------------------------------------------------

    def io_wait_s(self, now: float) -> float:
        """How long the I/O thread may wait for input before its next :meth:`poll`: until the
        next deadline of :meth:`next_deadline`, at most ``min(10 ms, watchdog_s / 4)``."""
        period = min(0.01, self.config.watchdog_s / 4)
        return min(max(self.next_deadline(now) - now, 0.0002), period)

    def next_deadline(self, now: float) -> float:
        t = super().next_deadline(now)
        if self._supervise and not self._dead and self._hb_last is not None:
            t = min(t, self._hb_last + self.config.heartbeat_timeout_s)
        return t

    def _io_loop(self) -> None:
        period = min(0.01, self.config.watchdog_s / 4)
        fd = self.conn.fd
        while not self._io_stop.is_set():
            try:
                select.select([fd], [], [], self.io_wait_s(self.clock()))
            except (OSError, ValueError):
                if self._io_stop.is_set():
                    break
                self._count("rx_errors")
                self._io_stop.wait(period)
            try:
                self.poll(self.clock())
            except Exception:
                self._count("handler_errors")

    def poll(self, now: float) -> None:
        """One pass of the I/O loop: take what the link received, send our HEARTBEAT when due,
        and :meth:`supervise`. The I/O thread runs it every ``min(10 ms, watchdog_s / 4)``."""
        for _ in range(RX_BATCH):
            try:
                data = self._receive()
            except Exception:
                self._count("rx_errors")
                break
            if data is None:
                break
            if data:
                self._on_bytes(data)
        if now >= self._next_hb:
            self._send_heartbeat()
            self._next_hb += self.config.heartbeat_period_s
            if self._next_hb < now:
                self._next_hb = now + self.config.heartbeat_period_s
        try:
            self.supervise(now)
        except Exception:
            self._count("handler_errors")

    def _receive(self) -> bytes | None:
        """The next datagram (UDP: only from the vehicle's address) or chunk of the stream;
        ``b""`` for one that was dropped, None when there is nothing more now."""
        conn = self.conn
        port = getattr(conn, "port", None) if self._udp else None
        if port is None:
            data = conn.recv(1024)
            return bytes(data) if data else None
        try:
            data, addr = port.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError as exc:  # ECONNREFUSED after sending to a closed port, ...
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                return None
            raise
        if self._peer is None:
            if not self._is_vehicle_heartbeat(data):
                self._count("ignored_before_vehicle")
                return b""
            self._peer = addr
            conn.clients = {addr}  # pymavlink's udpin sends to every address it has heard from
            conn.clients_last_alive = {addr: 0.0}
        elif addr != self._peer:
            self._count("ignored_other_address")
            return b""
        return data

    def _is_vehicle_heartbeat(self, data: bytes) -> bool:
        """``data`` holds an autopilot HEARTBEAT of ``target_system`` (how ``udpin`` learns the
        vehicle's address)."""
        for m in p.FrameReader(datagrams=True).feed(data):
            if (not isinstance(m, p.Bad) and m.get_type() == "HEARTBEAT" and m.get_srcSystem() == self.config.target_system
                    and m.autopilot != p.MAV_AUTOPILOT_INVALID):  # fmt: skip
                return True
        return False

    def supervise(self, now: float) -> None:
        """The periodic checks (the I/O thread): command retries and timeouts, the kicker's off
        edge, the e-stop re-sent until confirmed, and while ACTIVE the vehicle's heartbeat (lost
        for ``heartbeat_timeout_s``: zero, ``on_heartbeat_loss``, DEAD) and the host watchdog
        (zero setpoint re-sent every ``watchdog_s / 2`` while no write comes)."""
        cfg = self.config
        # command retries and timeouts
        expired: list[_Pending] = []
        resend: list[_Pending] = []
        with self._lock:
            for q in self._pending.values():
                for pend in list(q):
                    if pend.on_done is None or now < pend.deadline:
                        continue
                    if pend.attempts > cfg.command_retries:
                        q.remove(pend)
                        expired.append(pend)
                    else:
                        pend.attempts += 1
                        pend.deadline = now + cfg.command_timeout_s
                        resend.append(pend)
        for pend in resend:
            self._count("command_retries")
            self._send_command(pend)
        for pend in expired:
            self._count("command_timeouts")
            if pend.on_done is not None:
                pend.on_done(None)
        # the kicker's off edge
        if self._kick_off_at is not None and now >= self._kick_off_at:
            self._kick_off_at = None
            self._kicker(False)
        # the e-stop until the vehicle shows it disarmed
        self._supervise_estop(now)
        if self.lifecycle is not LifecycleState.ACTIVE or not self._supervise:
            return
        # vehicle heartbeat loss
        if not self._dead and (self._hb_last is None or now - self._hb_last > cfg.heartbeat_timeout_s):
            self._count("heartbeat_timeouts")
            self._die(f"lost the vehicle's heartbeat (none for {cfg.heartbeat_timeout_s} s)", action=cfg.on_heartbeat_loss)
        # host watchdog
        if self._write_overdue(now):
            if now - self._last_zero >= cfg.watchdog_s / 2:
                self._zero_now()
        elif self._dead and now - self._last_zero >= cfg.watchdog_s / 2 and now - self._last_write > 0.05:
            self._zero_now()

    def _on_stall(self) -> None:
        super()._on_stall()
        if self.config.on_stall != "zero":
            self._die("control loop stalled", action=self.config.on_stall)

    def _die(self, reason: str, *, action: str) -> None:
        """Zero setpoint, then ``action`` (hold / disarm, without waiting); latch DEAD."""
        if not self._latch_dead(reason):
            return
        if action in ("hold", "hold_disarm"):
            m = self.hold
            self.command_async(p.CMD_DO_SET_MODE, p.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, m.param2, m.param3,
                               name=f"set mode {m.name}", on_done=self._report("safety stop: set mode " + m.name))  # fmt: skip
        if action in ("disarm", "hold_disarm"):
            self.command_async(p.CMD_COMPONENT_ARM_DISARM, 0.0, 0.0, name="disarm",
                               on_done=self._report("safety stop: disarm"))  # fmt: skip

    def _report(self, what: str) -> Callable[[int | None], None]:
        def done(result: int | None) -> None:
            if result is None:
                self._error(f"{what}: no COMMAND_ACK")
            elif result != p.RESULT_ACCEPTED:
                self._error(f"{what}: MAV_RESULT_{p.RESULT_NAMES.get(result, result)}")

        return done

    # --- lifecycle ---------------------------------------------------------------------------

    def on_configure(self) -> None:
        cfg = self.config
        try:
            self.conn = self._factory() if self._factory else p.open_connection(
                cfg.connection, baud=cfg.baud, source_system=cfg.source_system, source_component=cfg.source_component)
        except Exception as exc:
            raise HardwareError(f"cannot open MAVLink connection {cfg.connection!r}: {exc}") from exc
        self._udp = p.is_datagram(self.conn)
        self._reader = p.FrameReader(datagrams=self._udp)
        self._peer = None
        if self._udp and not getattr(self.conn, "udp_server", True):  # udpout: the address we send to
            host, port = self.conn.destination_addr
            try:
                self._peer = (socket.gethostbyname(host), int(port))
            except OSError as exc:
                self.conn.close()
                self.conn = None
                raise HardwareError(f"cannot resolve the vehicle's address {host!r}: {exc}") from exc
        self._boot = self.clock()
        self._next_hb = self.clock()
        self._reset_vehicle()
        self._io_stop.clear()
        if self._threads:
            self._io_thread = threading.Thread(target=self._io_loop, name="modlearn-mavlink-io", daemon=True)
            self._io_thread.start()

    def on_activate(self) -> None:
        cfg = self.config
        self._rearm()
        start = self.clock()
        try:
            self._wait_vehicle(lambda: self._hb_last is not None and self._hb_last >= start - cfg.heartbeat_timeout_s,
                               f"a HEARTBEAT from system {cfg.target_system}", cfg.startup_timeout_s)  # fmt: skip
        except HardwareError as exc:
            with self._lock:
                seen = {k: self.counters[k] for k in ("ignored_other_address", "ignored_other_system",
                                                      "ignored_other_component", "ignored_non_autopilot_heartbeat")
                        if self.counters[k]}  # fmt: skip
            if seen:  # say what came instead
                raise HardwareError(f"{exc}; ignored meanwhile: " + ", ".join(f"{n} {k[8:].replace('_', ' ')}"
                                                                          for k, n in seen.items())) from None  # fmt: skip
            raise
        found = self._custom_mode  # the mode the vehicle is left in if activation fails
        if cfg.telemetry_rate_hz > 0:
            us = 1e6 / cfg.telemetry_rate_hz
            for msg_id in (p.MSG_ATTITUDE, p.MSG_LOCAL_POSITION_NED):
                self.command_async(p.CMD_SET_MESSAGE_INTERVAL, msg_id, us, name="set message interval",
                                   on_done=self._count_interval)  # fmt: skip
            self.command_async(p.CMD_SET_MESSAGE_INTERVAL, p.MSG_SYS_STATUS, 1e6, name="set message interval",
                               on_done=self._count_interval)  # fmt: skip
        try:
            for _ in range(3):  # PX4 needs a setpoint stream before OFFBOARD; harmless elsewhere
                self._zero_now()
            self.set_mode(self.mode)
            if cfg.arm:
                self.set_armed(True)
        except HardwareError as exc:
            self._zero_now()
            if cfg.motion == "rc_override":
                self._tx("rc_channels_override", cfg.target_system, cfg.target_component, *p.rc_release_channels(cfg.rc))
            if found is not None and self._custom_mode != found:
                back = resolve_mode(cfg.firmware, found)
                try:  # leave the vehicle as it was found
                    self.set_mode(back)
                except HardwareError as exc2:
                    raise HardwareError(f"{exc}; the vehicle stays in {mode_name(cfg.firmware, self._custom_mode)}: "
                                        f"{exc2}") from exc  # fmt: skip
            raise
        self._last_write = self.clock()
        self._supervise = True

    def _count_interval(self, result: int | None) -> None:
        self._count("message_interval_accepted" if result == p.RESULT_ACCEPTED else "message_interval_refused")

    def on_deactivate(self) -> None:
        cfg = self.config
        self._supervise = False
        self.stop()
        steps: list[tuple[str, Callable[[], None]]] = []
        if cfg.hold_on_deactivate:
            steps.append(("hold", lambda: self.set_mode(self.hold)))
        if cfg.arm and cfg.disarm_on_deactivate:
            steps.append(("disarm", lambda: self.set_armed(False)))
        alive = self._hb_last is not None and self.clock() - self._hb_last <= cfg.heartbeat_timeout_s
        for what, step in steps:
            if not alive:  # nobody to answer: send once, do not wait
                if what == "hold":
                    m = self.hold
                    self.command_async(p.CMD_DO_SET_MODE, p.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, m.param2, m.param3,
                                       name=f"set mode {m.name}")  # fmt: skip
                else:
                    self.command_async(p.CMD_COMPONENT_ARM_DISARM, 0.0, 0.0, name="disarm")
                continue
            try:
                step()
            except HardwareError as exc:
                self._error(f"deactivate: {exc}")
        if cfg.motion == "rc_override":
            self._tx("rc_channels_override", cfg.target_system, cfg.target_component, *p.rc_release_channels(cfg.rc))

    def on_cleanup(self) -> None:
        self._io_stop.set()
        if self._io_thread is not None:
            self._io_thread.join(timeout=2.0)
            self._io_thread = None
        with self._lock:
            for q in self._pending.values():
                for pend in q:
                    pend.event.set()
            self._pending.clear()
        if self.conn is not None:
            try:
                self.conn.close()
            except Exception:
                pass
            self.conn = None

    # --- the cycle ---------------------------------------------------------------------------

    def read(self, now: float | None = None) -> None:
        if self.lifecycle is LifecycleState.UNCONFIGURED:
            raise LifecycleError("MavlinkDrive.read() before configure()")
        now = self.clock() if now is None else now
        if not self._threads:
            self.poll(now)
        if self._io_thread is not None and not self._io_thread.is_alive() and not self._dead:
            self._die("the MAVLink I/O thread ended", action="zero")
        with self._lock:
            att, lpos = self._att, self._lpos
            fresh = lpos is not None and att is not None and self.clock() - self._lpos_t <= TELEMETRY_STALE_S
        if fresh:
            yaw = att[2]
            vx, vy, w = p.ned_to_body(lpos[3], lpos[4], yaw, att[5])
            self._measured = BodyVelocity(vx, vy, w)
            # odometry frame: x north, y west, theta counter-clockwise; origin = pose at activation
            X, Y, TH = lpos[0], -lpos[1], -yaw
            if self._origin is None:
                self._origin = (X, Y, TH)
            x0, y0, t0 = self._origin
            c, s = math.cos(-t0), math.sin(-t0)
            dx, dy = X - x0, Y - y0
            self._pose = (c * dx - s * dy, s * dx + c * dy, math.atan2(math.sin(TH - t0), math.cos(TH - t0)))
        else:
            self._measured = BodyVelocity()

    def write(self, now: float | None = None) -> None:
        self._require_active("write")
        now = self.clock() if now is None else now
        stopped = self._stopped
        self._vel = vel = self._limited_velocity(now, stopped)
        self._send_motion(*vel)
        if self._kick_due(now, stopped, self.config.kicker.min_interval_s):
            self._kicker(True)
            self._kick_off_at = self.clock() + self.config.kicker.pulse_s
        self._mark_written()

    def _kicker(self, on: bool) -> None:
        k = self.config.kicker
        if on:
            self._count("kick_commands_sent")
        done = self._on_kick_ack if on else self._report("kicker off")
        if k.method == "servo":
            self.command_async(p.CMD_DO_SET_SERVO, k.output, k.pwm_on if on else k.pwm_off,
                               name="kick" if on else "kick off", on_done=done)  # fmt: skip
        else:
            self.command_async(p.CMD_DO_SET_RELAY, k.relay, 1 if on else 0, name="kick" if on else "kick off",
                               on_done=done)  # fmt: skip

    def _on_kick_ack(self, result: int | None) -> None:
        if result == p.RESULT_ACCEPTED:
            with self._lock:
                self._kicks += 1
        else:
            self._count("kick_failures")
            self._error("kick not acknowledged" if result is None else
                        f"kick rejected: MAV_RESULT_{p.RESULT_NAMES.get(result, result)}")  # fmt: skip

    # --- commands from any thread ------------------------------------------------------------

    def _send_estop(self) -> None:
        self._zero_now()
        prm = (0.0, float(p.FORCE_ARM_DISARM)) + (0.0,) * 5
        self._tx("command_long", self.config.target_system, self.config.target_component,
                 p.CMD_COMPONENT_ARM_DISARM, 0, *prm)  # fmt: skip

    def _estop_units(self) -> tuple[int, ...]:
        return (self.config.target_system,)

    def _estop_now(self, units: tuple[Any, ...]) -> None:
        """Zero setpoint and a forced disarm (``estop_repeats`` times); confirmed by a HEARTBEAT
        that shows the vehicle disarmed or the disarm's COMMAND_ACK ACCEPTED."""
        if self.conn is None:
            return
        for _ in range(self.config.estop_repeats):
            self._send_estop()

    def telemetry(self) -> Telemetry:
        """The vehicle's last reported state (attitude, local position and velocity, battery,
        mode, status texts)."""
        with self._lock:
            att, lpos, (v, a, pct) = self._att, self._lpos, self._battery
            age = None if self._hb_last is None else self.clock() - self._hb_last
            cm = self._custom_mode
            return Telemetry(
                heartbeat_age_s=age,
                mode=None if cm is None else mode_name(self.config.firmware, cm),
                custom_mode=cm,
                armed=self._armed,
                system_status=self._system_status,
                attitude=None if att is None else tuple(att[:3]),  # type: ignore[arg-type]
                rates=None if att is None else tuple(att[3:]),  # type: ignore[arg-type]
                position_ned=None if lpos is None else tuple(lpos[:3]),  # type: ignore[arg-type]
                velocity_ned=None if lpos is None else tuple(lpos[3:]),  # type: ignore[arg-type]
                battery_v=v,
                battery_a=a,
                battery_pct=pct,
                status_texts=tuple(self._texts),
            )

    def _add_counters(self, counters: dict[str, int]) -> None:
        v, _, pct = self._battery
        counters["vehicle_heartbeats"] = self._hb_count
        counters["vehicle_armed"] = int(self._armed)
        if v is not None:
            counters["battery_mv"] = int(round(v * 1000))
        if pct is not None:
            counters["battery_pct"] = pct

    def make_emulator(self) -> Any:
        from modlearn_hw_mavlink.vehicle import FakeVehicle

        return FakeVehicle(self.config, self.config.emulator)

