"""Shared fixtures of the hw_can tests: a unique virtual channel per test, and a check that
every thread a test started has been joined when it ends."""

from __future__ import annotations

import itertools

import pytest

_ids = itertools.count()


@pytest.fixture
def channel() -> str:
    return f"hwcan-test-{next(_ids)}"


@pytest.fixture(autouse=True)
def no_thread_left(modlearn_no_thread_left):
    """Every thread a test started must have been joined when it ends (modlearn's test kit)."""


# --- ODrive CAN Simple axes on simulated time ------------------------------------------------------
#
# Written from the public protocol (https://docs.odriverobotics.com/v/latest/manual/can-protocol.html),
# with struct and not the plugin's DBC or emulator, so that the drive is tested against the
# protocol and not against itself. Frame id = node_id << 5 | cmd_id (11 bit); little endian.
#   0x001 Heartbeat (axis -> host, 8 bytes): Axis_Error u32, Axis_State u8, Procedure_Result u8,
#         Trajectory_Done_Flag u8, reserved u8
#   0x002 Estop (host -> axis, 0 bytes): axis to IDLE with ESTOP_REQUESTED
#   0x007 Set_Axis_State (u32 requested state; 1 IDLE, 8 CLOSED_LOOP_CONTROL)
#   0x009 Get_Encoder_Estimates (axis -> host, 8 bytes): Pos_Estimate f32 [rev], Vel_Estimate f32 [rev/s];
#         cyclic, or on request: "Get_ messages ... can be enabled as Cyclic Messages or requested
#         explicitly by the master ... with the RTR bit set" (a remote frame under the same id)
#   0x00B Set_Controller_Mode (u32 control mode, u32 input mode)
#   0x00D Set_Input_Vel (f32 Input_Vel [rev/s], f32 Input_Torque_FF [Nm]): stored in any axis state and kept
#         through IDLE; closed loop starts on the stored value (0.5 can_simple.cpp set_input_vel_callback
#         writes controller input_vel_ whatever the state; Axis::start_closed_loop_control does not reset it)
#   0x018 Clear_Errors

import struct  # noqa: E402
from collections import deque  # noqa: E402

import can  # noqa: E402

HEARTBEAT, ESTOP, SET_AXIS_STATE, ENCODER, SET_CONTROLLER_MODE, SET_INPUT_VEL, CLEAR_ERRORS = 1, 2, 7, 9, 11, 13, 24
IDLE, CLOSED_LOOP = 1, 8
ESTOP_REQUESTED = 0x2000000  # AxisError of firmware 0.6 (odrive-cansimple 0.6 DBC; 0.5: 0x4000)


class SimAxis:
    def __init__(self) -> None:
        self.state, self.error, self.input_vel, self.pos = IDLE, 0, 0.0, 0.0

    @property
    def vel(self) -> float:
        """The axis turns at its input velocity in closed loop only."""
        return self.input_vel if self.state == CLOSED_LOOP else 0.0


class SimODrive:
    """ODrive axes (one per node) answering the host at once, sending Heartbeat every
    ``heartbeat_s`` and Get_Encoder_Estimates every ``encoder_s`` of the simulated clock (0: never
    cyclically, as ``encoder_msg_rate_ms = 0``) and whenever the host requests it (RTR).

    Fault injection: ``silent`` (nodes that send nothing), ``mute_encoder`` (nodes that send no
    Get_Encoder_Estimates, cyclic or requested), ``drop_estop`` (nodes that ignore Estop),
    ``refuse_closed_loop`` (nodes that stay IDLE when asked for closed loop), :meth:`inject` (any
    frame to the host), :meth:`set_state`."""

    def __init__(self, clock, nodes=(0, 1, 2), heartbeat_s: float = 0.01, encoder_s: float = 0.01) -> None:
        self.clock, self.nodes = clock, tuple(nodes)
        self.axes = {n: SimAxis() for n in self.nodes}
        self.heartbeat_s, self.encoder_s = heartbeat_s, encoder_s
        self.silent: set[int] = set()
        self.mute_encoder: set[int] = set()
        self.drop_estop: set[int] = set()
        self.refuse_closed_loop: set[int] = set()
        self.closed_loop_entries: list[tuple[int, float]] = []  # (node, input_vel [rev/s]) on entering closed loop
        self.to_host: deque = deque()
        self.from_host: list[tuple[float, can.Message]] = []  # (time, frame)
        self._next_hb = self._next_enc = clock()
        self._last = clock()

    def bus(self) -> SimBus:
        return SimBus(self)

    # host -> axes
    def receive(self, msg: can.Message) -> None:
        self.step()
        self.from_host.append((self.clock(), msg))
        node, cmd = msg.arbitration_id >> 5, msg.arbitration_id & 0x1F
        ax = self.axes.get(node)
        if ax is None or msg.is_extended_id:
            return
        if msg.is_remote_frame:
            if cmd == ENCODER and node not in self.silent | self.mute_encoder:
                self.to_host.append(self.encoder(node))
            return
        data = bytes(msg.data)
        if cmd == ESTOP and node not in self.drop_estop:
            ax.state = IDLE
            ax.error |= ESTOP_REQUESTED
        elif cmd == SET_AXIS_STATE and len(data) >= 4:
            want = struct.unpack_from("<I", data)[0]
            if want == CLOSED_LOOP and ax.error == 0 and node not in self.refuse_closed_loop:
                if ax.state != CLOSED_LOOP:
                    self.closed_loop_entries.append((node, ax.input_vel))
                ax.state = CLOSED_LOOP
            elif want == IDLE:
                ax.state = IDLE
        elif cmd == SET_INPUT_VEL and len(data) == 8:
            ax.input_vel = struct.unpack("<ff", data)[0]
        elif cmd == CLEAR_ERRORS:
            ax.error = 0

    def velocities(self, since: float = -float("inf")) -> list[tuple[float, int, float, float]]:
        """(time, node, Input_Vel [rev/s], torque) of every Set_Input_Vel the host sent."""
        out = []
        for t, m in self.from_host:
            if m.arbitration_id & 0x1F == SET_INPUT_VEL and t >= since:
                v, tq = struct.unpack("<ff", bytes(m.data))
                out.append((t, m.arbitration_id >> 5, v, tq))
        return out

    def sent(self, cmd: int, since: float = -float("inf")) -> list[tuple[float, int]]:
        return [(t, m.arbitration_id >> 5) for t, m in self.from_host if m.arbitration_id & 0x1F == cmd and t >= since]

    # axes -> host
    def heartbeat(self, node: int) -> can.Message:
        ax = self.axes[node]
        return can.Message(arbitration_id=node << 5 | HEARTBEAT, is_extended_id=False,
                           data=struct.pack("<IBBBB", ax.error, ax.state, 0, 1, 0))  # fmt: skip

    def encoder(self, node: int) -> can.Message:
        ax = self.axes[node]
        data = struct.pack("<ff", ax.pos, ax.vel)
        return can.Message(arbitration_id=node << 5 | ENCODER, is_extended_id=False, data=data)

    def requests(self, since: float = -float("inf")) -> list[tuple[float, can.Message]]:
        """Every remote frame (RTR) the host sent."""
        return [(t, m) for t, m in self.from_host if m.is_remote_frame and t >= since]

    def inject(self, arbitration_id: int, data: bytes, **kw) -> None:
        self.to_host.append(can.Message(arbitration_id=arbitration_id, data=data, **{"is_extended_id": False, **kw}))

    def set_state(self, node: int, state: int, error: int = 0) -> None:
        self.axes[node].state, self.axes[node].error = state, error

    def step(self) -> None:
        now = self.clock()
        dt, self._last = now - self._last, now
        for ax in self.axes.values():
            ax.pos += ax.vel * dt
        while self._next_hb <= now:
            self.to_host.extend(self.heartbeat(n) for n in self.nodes if n not in self.silent)
            self._next_hb += self.heartbeat_s
        while self.encoder_s > 0 and self._next_enc <= now:
            self.to_host.extend(self.encoder(n) for n in self.nodes if n not in self.silent | self.mute_encoder)
            self._next_enc += self.encoder_s


class SimBus(can.BusABC):
    """The host's end of a :class:`SimODrive` (a python-can bus)."""

    def __init__(self, sim: SimODrive) -> None:
        self.sim = sim
        super().__init__(channel="sim")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sim.receive(msg)

    def _recv_internal(self, timeout: float | None):
        self.sim.step()
        return (self.sim.to_host.popleft() if self.sim.to_host else None), False

    def shutdown(self) -> None:
        super().shutdown()


@pytest.fixture
def sim_odrive():
    """A factory: ``sim_odrive(clock, **kw)`` -> SimODrive."""
    return SimODrive


class SimGeneric(SimODrive):
    """The generic controller (the plugin's own protocol, ``dbc/generic.dbc``) on simulated time:
    armed by HOST_HEARTBEAT Arm=1, STATUS every ``heartbeat_s``, WHEEL_CMD recorded, WHEEL_FB
    (the last command's speeds, reached at once) every ``encoder_s`` unless node 0 is in ``mute_encoder``."""

    def __init__(self, clock, config, heartbeat_s: float = 0.01, encoder_s: float = 0.01) -> None:
        from modlearn_hw_can import protocol as p

        super().__init__(clock, (0,), heartbeat_s, encoder_s)
        self.p, self.codec = p, p.make_codec(config)
        self.armed, self.estop, self.commands = False, False, []

    def receive(self, msg: can.Message) -> None:
        self.from_host.append((self.clock(), msg))
        try:
            f = self.codec.decode(msg, self.p.DEVICE)
        except self.p.Ignored:
            return
        if f.name == "HOST_HEARTBEAT":
            self.armed = bool(f.signals["Arm"]) and not self.estop
        elif f.name == "ESTOP":
            self.estop, self.armed = True, False
        elif f.name == "WHEEL_CMD":
            self.commands.append((self.clock(), [f.signals[f"Wheel{i}_Vel"] for i in range(3)]))

    def step(self) -> None:
        now = self.clock()
        while self._next_hb <= now:
            state = self.p.STATE_ESTOP if self.estop else (self.p.STATE_ARMED if self.armed else self.p.STATE_IDLE)
            self.to_host.append(self.codec.status(state, 0, 0, 0, 0))
            self._next_hb += self.heartbeat_s
        while self.encoder_s > 0 and self._next_enc <= now:
            speeds = self.commands[-1][1] if self.commands and self.armed else [0.0, 0.0, 0.0]
            if 0 not in self.mute_encoder:
                self.to_host.extend(self.codec.feedback(speeds))
            self._next_enc += self.encoder_s


@pytest.fixture
def sim_generic():
    return SimGeneric
