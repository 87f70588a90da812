"""A fake MAVLink vehicle (ArduPilot Rover or PX4 flavour) on its own connection and thread.

It is the drive's emulator (``MavlinkDrive.make_emulator``, ``modlearn deploy --emulate``) and
the counterpart of the tests. It answers HEARTBEATs with its own, acknowledges COMMAND_LONG
(DO_SET_MODE, COMPONENT_ARM_DISARM, DO_SET_SERVO, DO_SET_RELAY, SET_MESSAGE_INTERVAL), turns the
motion messages into a target body velocity the way the firmware does, integrates it with
speed and acceleration limits, and reports the result as ATTITUDE, LOCAL_POSITION_NED and
SYS_STATUS. How each motion message moves it:

* RC_CHANNELS_OVERRIDE in MANUAL (from the GCS system id only, as ArduPilot's SYSID_MYGCS):
  throttle, lateral and steering channels -> vx, vy, omega (an omni frame strafes), read as
  ArduPilot does with the vehicle's own RCn_DZ and PILOT_STEER_TYPE (``VehicleConfig``; the
  steering reversed while the throttle is negative unless PILOT_STEER_TYPE is 3), so a drive
  configured for other values drives it wrongly, as it would a real Rover.
* MANUAL_CONTROL in MANUAL: ArduPilot Rover reads only y (steering) and z (throttle), so no
  lateral motion; PX4 reads x/z forward, y lateral, r yaw.
* SET_POSITION_TARGET_LOCAL_NED (body frame, velocity + yaw rate) in GUIDED/OFFBOARD: PX4 and
  ``guided_strafes`` vehicles follow the body velocity; ArduPilot Rover turns the velocity into a
  speed and a heading (it turns toward the velocity's direction and drives ahead), so it does
  not strafe.

Fault injection for tests: ``silent`` (no heartbeats), ``mute_telemetry``, ``reject`` (command ->
MAV_RESULT), ``no_ack`` (commands left unanswered); records of what it received.
"""

from __future__ import annotations

import math
import select
import threading
import time
from collections import Counter, deque
from typing import Any

from modlearn_hw_mavlink import protocol as p
from modlearn_hw_mavlink.config import MavlinkDriveConfig, VehicleConfig
from modlearn_hw_mavlink.modes import PX4_MAIN, ROVER_MODES, hold_mode, resolve_mode


def vehicle_address(connection: str) -> str:
    """The vehicle's end of the drive's connection string (UDP or TCP on one host)."""
    kind, _, rest = connection.partition(":")  # udpin (the default): the vehicle sends, as MAVProxy --out
    if kind == "udpout":
        return "udpin:" + rest
    if kind in ("udpin", "udp"):
        return "udpout:" + rest
    if kind == "tcp":
        return "tcpin:" + rest
    if kind == "tcpin":
        return "tcp:" + rest
    raise ValueError(f"the fake vehicle needs a UDP or TCP connection, not {connection!r}")


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class FakeVehicle:
    """A MAVLink autopilot that drives a point robot (see the module docstring)."""

    def __init__(self, drive_config: MavlinkDriveConfig | None = None, config: VehicleConfig | None = None, *,
                 address: str | None = None) -> None:  # fmt: skip
        self.dcfg = drive_config or MavlinkDriveConfig()
        self.cfg = config or self.dcfg.emulator
        self.firmware = self.dcfg.firmware
        self.system_id = self.cfg.system_id or self.dcfg.target_system
        self.component_id = self.cfg.component_id or self.dcfg.target_component or 1
        self.gcs_system_id = self.dcfg.source_system
        #: the vehicle's RC input: the drive's channels and PWM range, the vehicle's own dead zones and steer type
        self.rc = self.dcfg.rc.model_copy(update={k: getattr(self.cfg, k) for k in (
            "pilot_steer_type", "throttle_dz", "steering_dz", "lateral_dz")})  # fmt: skip
        self.address = address or vehicle_address(self.dcfg.connection)
        strafes = self.cfg.guided_strafes
        self.guided_strafes = (self.firmware == "px4") if strafes is None else strafes
        self.mode = hold_mode(self.dcfg).custom_mode
        self.armed = False
        self.kicks = 0
        self.servo: dict[int, int] = {}
        self.relay: dict[int, int] = {}
        # motion (body frame FLU) and pose (NED)
        self.target = (0.0, 0.0, 0.0)
        self.velocity = (0.0, 0.0, 0.0)
        self.north = self.east = self.yaw = 0.0
        self.last_setpoint = -math.inf
        self.battery_v = self.cfg.battery_v
        # fault injection
        self.silent = False
        self.mute_telemetry = False
        self.reject: dict[int, int] = {}
        self.no_ack: set[int] = set()
        # records
        self.received: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()
        self.released_channels: set[int] = set()  #: of the last RC override: ours released to the radio
        self.motion_log: deque[tuple[float, str, dict[str, Any]]] = deque(maxlen=2000)
        self.commands: list[tuple[int, tuple[float, ...], int]] = []  # (command, params, confirmation)
        self.command_log: deque[tuple[float, int, tuple[float, ...]]] = deque(maxlen=2000)  # (perf_counter, command, params)
        self.gcs_heartbeats = 0
        self.last_gcs_heartbeat = -math.inf
        self.conn: Any = None
        self._reader: p.FrameReader | None = None
        self._lock = threading.RLock()
        self._tx_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._boot = time.perf_counter()
        self._hb_now = False

    # --- lifecycle ---------------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is not None:
            return
        self.conn = p.open_connection(self.address, baud=self.dcfg.baud, source_system=self.system_id,
                                      source_component=self.component_id)  # fmt: skip
        self._reader = p.FrameReader(datagrams=p.is_datagram(self.conn))
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="modlearn-mavlink-vehicle", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self.conn is not None:
            try:
                self.conn.close()
            except Exception:
                pass
            self.conn = None

    def __enter__(self) -> FakeVehicle:
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    @property
    def port(self) -> int:
        """The local UDP/TCP port (after ``start``; useful with port 0)."""
        sock = getattr(self.conn, "port", None) or getattr(self.conn, "listen", None)
        return int(sock.getsockname()[1])

    # --- helpers for tests -------------------------------------------------------------------

    def last_motion(self, kind: str | None = None) -> dict[str, Any] | None:
        with self._lock:
            for _, t, fields in reversed(self.motion_log):
                if kind is None or t == kind:
                    return fields
        return None

    def statustext(self, text: str, severity: int = 4) -> None:
        self._send("statustext", severity, text.encode()[:50])

    def set_mode_external(self, mode: str | int) -> None:
        """A mode change the drive did not ask for (an RC switch, a failsafe)."""
        with self._lock:
            self.mode = resolve_mode(self.firmware, mode).custom_mode
            self._hb_now = True

    def disarm_external(self) -> None:
        with self._lock:
            self.armed = False
            self._hb_now = True

    # --- the thread --------------------------------------------------------------------------

    def _send(self, fn: str, *args: Any) -> None:
        conn = self.conn
        if conn is None:
            return
        try:
            with self._tx_lock:
                getattr(conn.mav, fn + "_send")(*args)
        except Exception:
            self.ignored["tx_errors"] += 1

    def _run(self) -> None:
        cfg = self.cfg
        now = time.perf_counter()
        next_tel, next_hb, last = now, now, now
        fd = self.conn.fd
        while not self._stop.is_set():
            wait = max(0.0, min(next_tel, next_hb) - time.perf_counter())
            try:
                ready, _, _ = select.select([fd], [], [], min(wait, 0.02))
            except (OSError, ValueError):
                break
            if ready:
                for _ in range(256):
                    try:
                        data = self.conn.recv(1024)
                    except Exception:
                        self.ignored["rx_errors"] += 1
                        break
                    if not data:
                        break
                    for m in self._reader.feed(bytes(data)):  # type: ignore[union-attr]
                        if isinstance(m, p.Bad):
                            self.ignored[m.reason] += 1
                            continue
                        try:
                            with self._lock:
                                self._handle(m)
                        except Exception:
                            self.ignored["handler_errors"] += 1
            now = time.perf_counter()
            if now >= next_tel:
                with self._lock:
                    self._integrate(now - last, now)
                last = now
                if not self.mute_telemetry:
                    self._send_telemetry()
                next_tel += cfg.telemetry_period_s
                if next_tel < now:
                    next_tel = now + cfg.telemetry_period_s
            if now >= next_hb or self._hb_now:
                self._hb_now = False
                if not self.silent:
                    self._send_heartbeat()
                if now >= next_hb:
                    next_hb += cfg.heartbeat_period_s
                    if next_hb < now:
                        next_hb = now + cfg.heartbeat_period_s

    def _ms(self) -> int:
        return int((time.perf_counter() - self._boot) * 1000) & 0xFFFFFFFF

    def _send_heartbeat(self) -> None:
        ap = p.MAV_AUTOPILOT_PX4 if self.firmware == "px4" else p.MAV_AUTOPILOT_ARDUPILOTMEGA
        base = p.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (p.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        state = p.MAV_STATE_ACTIVE if self.armed else p.MAV_STATE_STANDBY
        self._send("heartbeat", p.MAV_TYPE_GROUND_ROVER, ap, base, self.mode, state)
        mv = int(self.battery_v * 1000)
        self._send("sys_status", 0, 0, 0, 100, mv, 150, 80, 0, 0, 0, 0, 0, 0)

    def _send_telemetry(self) -> None:
        with self._lock:
            vx, vy, w = self.velocity
            yaw, n, e = self.yaw, self.north, self.east
        vn, ve = p.body_to_ned(vx, vy, yaw)
        t = self._ms()
        self._send("attitude", t, 0.0, 0.0, yaw, 0.0, 0.0, -w)
        self._send("local_position_ned", t, n, e, 0.0, vn, ve, 0.0)

    # --- dynamics ----------------------------------------------------------------------------

    def _mode_is(self, *names: str) -> bool:
        return any(self.mode == resolve_mode(self.firmware, n).custom_mode for n in names)

    def _integrate(self, dt: float, now: float) -> None:
        cfg = self.cfg
        live = self.armed and now - self.last_setpoint <= cfg.setpoint_timeout_s
        tx, ty, tw = self.target if live else (0.0, 0.0, 0.0)
        s = math.hypot(tx, ty)
        if s > cfg.max_speed:
            tx, ty = tx * cfg.max_speed / s, ty * cfg.max_speed / s
        tw = max(-cfg.max_omega, min(cfg.max_omega, tw))
        vx, vy, w = self.velocity
        dv, dw = cfg.max_accel * dt, cfg.max_angular_accel * dt
        ex, ey = tx - vx, ty - vy
        e = math.hypot(ex, ey)
        if e > dv:
            vx, vy = vx + ex * dv / e, vy + ey * dv / e
        else:
            vx, vy = tx, ty
        w = tw if abs(tw - w) <= dw else w + math.copysign(dw, tw - w)
        self.velocity = (vx, vy, w)
        vn, ve = p.body_to_ned(vx, vy, self.yaw)
        self.north += vn * dt
        self.east += ve * dt
        self.yaw = _wrap(self.yaw - w * dt)
        self.battery_v = max(0.0, self.battery_v - 1e-5 * dt)

    def _set_target(self, vx: float, vy: float, w: float, now: float) -> None:
        self.target = (vx, vy, w)
        self.last_setpoint = now

    # --- messages ----------------------------------------------------------------------------

    def _handle(self, m: Any) -> None:
        t = m.get_type()
        now = time.perf_counter()
        self.received[t] += 1
        if t == "HEARTBEAT":
            if m.get_srcSystem() == self.gcs_system_id:
                self.gcs_heartbeats += 1
                self.last_gcs_heartbeat = now
            return
        target = getattr(m, "target_system", getattr(m, "target", None))
        if target not in (None, 0, self.system_id):
            self.ignored["other_target"] += 1
            return
        if t == "COMMAND_LONG":
            self._command(m)
            return
        fields = m.to_dict()
        if t in ("RC_CHANNELS_OVERRIDE", "MANUAL_CONTROL", "SET_POSITION_TARGET_LOCAL_NED"):
            self.motion_log.append((now, t, fields))
        if t == "RC_CHANNELS_OVERRIDE":
            if m.get_srcSystem() != self.gcs_system_id:
                self.ignored["rc_not_from_gcs"] += 1
                return
            if not self._mode_is("MANUAL"):
                return
            ch = [fields[f"chan{i}_raw"] for i in range(1, p.N_RC + 1)]
            vx, vy, w = p.rc_body_velocity(ch, self.rc)
            ox, oy, ow = self.target
            ours = (self.rc.throttle_channel, self.rc.lateral_channel, self.rc.steering_channel)
            released = [p.rc_meaning(c, ch[c - 1]) == "release" for c in ours]
            self.released_channels = {c for c, r in zip(ours, released, strict=True) if r}
            vals = [o if v is None else v for v, o in zip((vx, vy, w), (ox, oy, ow), strict=True)]
            vals = [0.0 if r else v for v, r in zip(vals, released, strict=True)]
            self._set_target(vals[0], vals[1], vals[2], now)
        elif t == "MANUAL_CONTROL":
            if not self._mode_is("MANUAL"):
                return
            if self.firmware == "ardupilot_rover":  # y steering, z throttle; no lateral axis
                mc = self.dcfg.manual_control
                self._set_target(m.z / 1000 * mc.full_speed, 0.0, -m.y / 1000 * mc.full_omega, now)
            else:
                self._set_target(*p.manual_control_velocity(m, self.dcfg.manual_control), now)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            guided = self._mode_is("OFFBOARD") if self.firmware == "px4" else self._mode_is("GUIDED")
            if not guided or m.type_mask & (p.TM_VX | p.TM_VY):
                self.ignored["setpoint_not_used"] += 1
                return
            if m.coordinate_frame == p.MAV_FRAME_BODY_NED:
                fwd, right = m.vx, m.vy
            else:  # LOCAL_NED: rotate into the body frame
                c, s = math.cos(self.yaw), math.sin(self.yaw)
                fwd, right = c * m.vx + s * m.vy, -s * m.vx + c * m.vy
            rate = None if m.type_mask & p.TM_YAW_RATE else -m.yaw_rate
            if self.guided_strafes:
                self._set_target(fwd, -right, rate or 0.0, now)
            else:
                # ArduPilot Rover (GCS_Mavlink.cpp handle_set_position_target_local_ned): velocity +
                # turn rate -> set_desired_turn_rate_and_speed(rate, speed_dir * |v|), the
                # direction from the sign of vx; velocity alone -> set_desired_heading_and_speed
                speed = math.hypot(fwd, right)
                if rate is not None:
                    self._set_target(-speed if fwd < 0 else speed, 0.0, rate, now)
                else:  # turn toward the velocity's heading and drive ahead
                    err = math.atan2(right, fwd) if speed > 1e-6 else 0.0
                    w = max(-self.cfg.max_omega, min(self.cfg.max_omega, -3.0 * err))
                    self._set_target(speed * max(0.0, math.cos(err)), 0.0, w, now)

    def _ack(self, command: int, result: int) -> None:
        self._send("command_ack", command, result, 0, 0, self.gcs_system_id, self.dcfg.source_component)

    def _command(self, m: Any) -> None:
        cmd = int(m.command)
        prm = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        self.commands.append((cmd, prm, int(m.confirmation)))
        self.command_log.append((time.perf_counter(), cmd, prm))
        if cmd in self.no_ack:
            return
        if cmd in self.reject:
            self._ack(cmd, self.reject[cmd])
            return
        result = p.RESULT_ACCEPTED
        if cmd == p.CMD_DO_SET_MODE:
            if self.firmware == "px4":
                custom = (int(prm[1]) << 16) | (int(prm[2]) << 24)
                ok = int(prm[1]) in PX4_MAIN.values()
            else:
                custom = int(prm[1])
                ok = custom in ROVER_MODES.values()
            if ok and int(prm[0]) & p.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                if custom != self.mode:
                    self.target = (0.0, 0.0, 0.0)
                self.mode = custom
                self._hb_now = True
            else:
                result = p.RESULT_DENIED
        elif cmd == p.CMD_COMPONENT_ARM_DISARM:
            self.armed = prm[0] >= 0.5
            if not self.armed:
                self.target = (0.0, 0.0, 0.0)
            self._hb_now = True
        elif cmd == p.CMD_DO_SET_SERVO:
            out, pwm = int(prm[0]), int(prm[1])
            prev = self.servo.get(out)
            self.servo[out] = pwm
            k = self.dcfg.kicker
            if k.method == "servo" and out == k.output and pwm == k.pwm_on and prev != pwm:
                self.kicks += 1
        elif cmd == p.CMD_DO_SET_RELAY:
            num, on = int(prm[0]), int(prm[1])
            prev = self.relay.get(num)
            self.relay[num] = on
            k = self.dcfg.kicker
            if k.method == "relay" and num == k.relay and on == 1 and prev != 1:
                self.kicks += 1
        elif cmd == p.CMD_SET_MESSAGE_INTERVAL:
            pass
        else:
            result = p.RESULT_UNSUPPORTED
        self._ack(cmd, result)
