"""A motor-controller emulator for both profiles, on its own bus connection and thread.

It decodes the host's commands with the same DBCs, integrates each motor's speed toward its
target (slew ``max_motor_accel``), sends wheel feedback (generic WHEEL_FB, or ODrive
Get_Encoder_Estimates per node) every ``feedback_period_s`` (0: none, as an ODrive with
``encoder_msg_rate_ms`` 0), answers an ODrive node's Get_Encoder_Estimates request (a remote frame
under its id) at once, sends heartbeats (generic STATUS, or
ODrive Heartbeat per node) every ``heartbeat_period_s``, and enforces its own watchdog: no
velocity command for ``watchdog_s`` stops the motors (generic: error bit, cleared by the next
command; ODrive: axis error and IDLE, latched until Clear_Errors and a new closed-loop request).
E-stop is latched (generic: until CLEAR_ERRORS; ODrive: per axis, the node's axis IDLE with
ESTOP_REQUESTED until Clear_Errors). An ODrive axis keeps its last Set_Input_Vel through IDLE
(a watchdog trip, an e-stop, Set_Axis_State IDLE) and turns at it again in closed loop, as the
firmware does (0.5 ``can_simple.cpp`` stores the input in any state). Fault injection: ``silent``
(nodes without heartbeats), ``drop_estop`` (ODrive nodes that ignore Estop), ``mute_feedback``.
Kicks (KICK or RELAY at the configured id) are counted with ``kicks``.

python-can's ``virtual`` bus connects buses in one process only; across processes use SocketCAN
(``vcan0``) or real hardware (see the plugin README).
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from modlearn_hw_can import protocol as p
from modlearn_hw_can.config import CanDriveConfig, EmulatorConfig

# ODrive axis error bits used by the emulator (firmware 0.6 AxisError, odrive-cansimple 0.6 DBC;
# 0.5 had WATCHDOG_TIMER_EXPIRED 0x800 and ESTOP_REQUESTED 0x4000). The drive only tests error != 0.
AXIS_ERROR_WATCHDOG_TIMER_EXPIRED = 0x1000000
AXIS_ERROR_ESTOP_REQUESTED = 0x2000000


@dataclass
class Axis:
    target: float = 0.0  # motor rad/s
    speed: float = 0.0
    position: float = 0.0  # motor rad
    armed: bool = False
    estop: bool = False  # ODrive: an Estop to this axis, latched until Clear_Errors
    error: int = 0
    last_cmd: float = field(default_factory=time.perf_counter)


class MotorControllerEmulator:
    """Emulates the drive's controllers (one generic controller, or one ODrive axis per node)."""

    def __init__(self, drive_config: CanDriveConfig, config: EmulatorConfig | None = None, *,
                 bus_factory: Callable[[], Any] | None = None) -> None:  # fmt: skip
        self.cfg = drive_config
        self.ecfg = config or EmulatorConfig()
        self.codec = p.make_codec(drive_config)
        self.generic = drive_config.profile == "generic"
        self._bus_factory = bus_factory
        n = self.codec.n_wheels
        self.axes = [Axis() for _ in range(n)]
        self.nodes = self.codec.nodes if not self.generic else (0,)
        self.estop = False
        self.kicks = 0
        self.watchdog_trips = 0
        self.counters: Counter[str] = Counter()
        self.silent: set[int] = set()  # nodes whose heartbeats are suppressed (fault injection)
        self.drop_estop: set[int] = set()  # ODrive nodes that ignore Estop frames (fault injection)
        self.mute_feedback = False
        self.last_command_rx = 0.0  # perf_counter of the last velocity command received
        self._errors = 0
        self._hb = 0
        self._kick_event = False  # a kick is reported at once, not at the next heartbeat
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.bus: Any = None

    # --- lifecycle ---------------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is not None:
            return
        self.bus = self._bus_factory() if self._bus_factory else p.open_bus(self.cfg)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="modlearn-can-emulator", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None

    def __enter__(self) -> MotorControllerEmulator:
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    @property
    def motor_speeds(self) -> list[float]:
        with self._lock:
            return [a.speed for a in self.axes]

    @property
    def motor_targets(self) -> list[float]:
        with self._lock:
            return [a.target for a in self.axes]

    # --- the thread --------------------------------------------------------------------------

    def _run(self) -> None:
        hb = self.ecfg.heartbeat_period_s
        cyclic = self.ecfg.feedback_period_s > 0
        fb = self.ecfg.feedback_period_s if cyclic else 0.01  # without cyclic feedback the motors still move
        now = time.perf_counter()
        next_fb, next_hb, last = now, now, now
        while not self._stop.is_set():
            wait = max(0.0, min(next_fb, next_hb) - time.perf_counter())
            try:
                msg = self.bus.recv(timeout=min(wait, 0.05))
            except Exception:
                self.counters["rx_errors"] += 1
                time.sleep(0.005)
                msg = None
            if msg is not None:
                try:
                    self._handle(msg)
                except p.Ignored as ig:
                    self.counters[f"ignored_{ig.reason}"] += 1
                except Exception:
                    self.counters["handler_errors"] += 1
            now = time.perf_counter()
            if now >= next_fb:
                self._integrate(now - last, now)
                last = now
                if cyclic and not self.mute_feedback:
                    self._send_feedback()
                next_fb += fb
                if next_fb < now:
                    next_fb = now + fb
            if now >= next_hb or (self._kick_event and self.generic):
                self._kick_event = False
                self._send_heartbeat()
                next_hb += hb
                if next_hb < now:
                    next_hb = now + hb

    def _send(self, msgs: list[Any]) -> None:
        for m in msgs:
            try:
                self.bus.send(m, timeout=0.0)
            except Exception:
                self.counters["tx_errors"] += 1

    def _integrate(self, dt: float, now: float) -> None:
        step = self.ecfg.max_motor_accel * dt
        with self._lock:
            for a in self.axes:
                if a.armed and not self.estop and now - a.last_cmd > self.ecfg.watchdog_s:
                    self.watchdog_trips += 1
                    if self.generic:
                        a.target = 0.0
                        self._errors |= p.ERR_WATCHDOG
                        a.last_cmd = now  # trip once per silence
                    else:  # the axis goes IDLE; its input velocity is kept, as on an ODrive
                        a.error |= AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
                        a.armed = False
                stopped = self.estop if self.generic else a.estop
                target = a.target if a.armed and not stopped else 0.0
                e = target - a.speed
                a.speed = target if abs(e) <= step else a.speed + math.copysign(step, e)
                a.position += a.speed * dt

    def _send_feedback(self, nodes: tuple[int, ...] | None = None) -> None:
        speeds = self.motor_speeds
        if self.generic:
            self._send(self.codec.feedback(speeds))
        else:
            with self._lock:
                pos = [a.position for a in self.axes]
            self._send([
                self.codec.frame(node, "Get_Encoder_Estimates",
                                 {"Pos_Estimate": pos[i] / (2 * math.pi), "Vel_Estimate": speeds[i] / (2 * math.pi)})
                for i, node in enumerate(self.nodes) if node not in self.silent and (nodes is None or node in nodes)
            ])  # fmt: skip

    def _send_heartbeat(self) -> None:
        self._hb += 1
        if self.generic:
            if 0 in self.silent:
                return
            with self._lock:
                armed = self.axes[0].armed
                state = p.STATE_ESTOP if self.estop else (p.STATE_ARMED if armed else p.STATE_IDLE)
                errors = self._errors | (p.ERR_ESTOP if self.estop else 0)
            self._send([self.codec.status(state, errors, self.kicks, self._hb, self.watchdog_trips)])
            return
        out = []
        with self._lock:
            for node, a in zip(self.nodes, self.axes, strict=True):
                if node in self.silent:
                    continue
                state = p.AXIS_CLOSED_LOOP if a.armed and not a.estop else p.AXIS_IDLE
                out.append(self.codec.frame(node, "Heartbeat", {"Axis_Error": a.error, "Axis_State": state,
                                                                "Procedure_Result": 0, "Trajectory_Done_Flag": 0}))  # fmt: skip
        self._send(out)

    # --- commands ----------------------------------------------------------------------------

    def _handle(self, msg: Any) -> None:
        if (msg.is_remote_frame and not msg.is_extended_id and not self.generic
                and msg.arbitration_id & 0x1F == p.CMD_GET_ENCODER_ESTIMATES and msg.arbitration_id >> 5 in self.nodes):
            self.counters["Get_Encoder_Estimates_requests"] += 1  # an RTR request: answered with the same id
            self._send_feedback((msg.arbitration_id >> 5,))
            return
        f = self.codec.decode(msg, p.DEVICE)
        now = time.perf_counter()
        self.counters[f.name] += 1
        with self._lock:
            if f.name == "KICK":
                if not self.estop:
                    self.kicks += 1
                    self._kick_event = True
            elif self.generic:
                self._handle_generic(f, now)
            else:
                self._handle_odrive(f, now)

    def _handle_generic(self, f: p.Frame, now: float) -> None:
        s = f.signals
        if f.name == "ESTOP" and s["Engage"]:
            self.estop = True
            for a in self.axes:
                a.target = 0.0
                a.armed = False
        elif f.name == "CLEAR_ERRORS":
            if s["Clear_Estop"]:
                self.estop = False
            self._errors = 0
        elif f.name == "HOST_HEARTBEAT":
            armed = bool(s["Arm"]) and not self.estop
            for a in self.axes:
                if armed and not a.armed:
                    a.last_cmd = now
                a.armed = armed
                if not armed:
                    a.target = 0.0
        elif f.name == "WHEEL_CMD":
            self.last_command_rx = now
            for i, a in enumerate(self.axes):
                v = float(s[f"Wheel{i}_Vel"])
                if not math.isfinite(v) or abs(v) > 2 * self.cfg.limits.max_motor_speed:
                    self._errors |= p.ERR_BAD_COMMAND
                    v = 0.0
                a.last_cmd = now
                if a.armed and not self.estop:
                    a.target = v
            self._errors &= ~p.ERR_WATCHDOG

    def _handle_odrive(self, f: p.Frame, now: float) -> None:
        a = self.axes[self.nodes.index(f.node)]
        s = f.signals
        if f.name == "Estop":  # per axis, as ODrive: this node's axis to IDLE with ESTOP_REQUESTED
            if f.node in self.drop_estop:
                self.counters["estop_dropped"] += 1
                return
            a.armed, a.estop = False, True
            a.error |= AXIS_ERROR_ESTOP_REQUESTED
            self.estop = True
        elif f.name == "Clear_Errors":
            a.error, a.estop = 0, False
            self.estop = any(ax.estop for ax in self.axes)
        elif f.name == "Set_Axis_State":
            want = int(s["Axis_Requested_State"])
            if want == p.AXIS_CLOSED_LOOP and a.error == 0 and not a.estop:
                a.armed, a.last_cmd = True, now
            elif want == p.AXIS_IDLE:
                a.armed = False
        elif f.name == "Set_Input_Vel":  # stored in any state (the axis turns at it in closed loop only)
            self.last_command_rx = now
            v = float(s["Input_Vel"]) * 2 * math.pi
            a.last_cmd = now
            a.target = v if math.isfinite(v) else 0.0
