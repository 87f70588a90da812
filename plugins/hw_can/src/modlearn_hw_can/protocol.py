"""The two controller profiles: frames encoded and decoded with cantools from the shipped DBCs.

* ``generic`` -- our own omni-base controller (``dbc/generic.dbc``): one node, per-wheel velocity
  (WHEEL_CMD), kick pulse (KICK), host heartbeat with arming (HOST_HEARTBEAT), latched e-stop
  (ESTOP, id 0x001 so it wins arbitration), CLEAR_ERRORS; the controller answers with STATUS (its
  heartbeat: state, error bits, kick count) and WHEEL_FB (measured motor speeds).
* ``odrive`` -- ODrive "CAN Simple" (``dbc/odrive.dbc``, ids of node 0): one node per wheel axis,
  frame id ``node_id << 5 | cmd_id`` (11 bit), little-endian floats. Commands Set_Input_Vel (0x00D),
  Set_Axis_State (0x007), Set_Controller_Mode (0x00B), Clear_Errors (0x018), Estop (0x002);
  the axis sends Heartbeat (0x001) and Get_Encoder_Estimates (0x009), cyclically or, for a remote
  frame (RTR) under its id, on request. Reference:
  https://docs.odriverobotics.com/v/latest/manual/can-protocol.html (firmware 0.6). The Heartbeat
  layout decoded is 0.6's (Procedure_Result byte 5, Trajectory_Done bit 48; on 0.5.x those bytes
  are the motor/encoder/controller flags, see the 0.5 tools/odrive-cansimple.dbc); the drive uses
  only Axis_Error and Axis_State, which both versions put at bytes 0-4. Clear_Errors is sent with
  DLC 1 (Identify = 0) as in 0.6; 0.5 lists DLC 0 and ignores the payload.
  The kicker is the generic KICK message or a RELAY message at a configurable id.

Frames a side does not expect are not errors: :meth:`Codec.decode` raises :class:`Ignored` with
the reason (``unknown_id``, ``bad_length``, ``foreign_node``, ``extended_id``, ``remote``,
``error_frame``, ``decode_error``), and the caller counts it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import Any

import can
import cantools

from modlearn_hw_can.config import CanDriveConfig, KickerConfig

# ODrive axis states and controller modes (ODrive enums: AxisState, ControlMode, InputMode;
# https://docs.odriverobotics.com/v/latest/fibre_types/com_odriverobotics_ODrive.html#ODrive.Axis.AxisState)
# Any uint8 Axis_State is accepted (newer 0.6 firmware adds states above ANTICOGGING_CALIBRATION 14);
# only CLOSED_LOOP_CONTROL counts as running.
AXIS_IDLE = 1
AXIS_CLOSED_LOOP = 8
CONTROL_VELOCITY = 2
CMD_GET_ENCODER_ESTIMATES = 0x009

# generic STATUS.State values and Errors bits (dbc/generic.dbc)
STATE_IDLE, STATE_ARMED, STATE_ESTOP, STATE_FAULT = 0, 1, 2, 3
ERR_WATCHDOG, ERR_ESTOP, ERR_BAD_COMMAND, ERR_OVERSPEED = 1, 2, 4, 8

# error-frame class bits (linux/can/error.h): CAN_ERR_BUSOFF
CAN_ERR_BUSOFF = 0x40

HOST, DEVICE = "host", "device"


class Ignored(Exception):
    """A frame this side does not handle; ``reason`` is the counter to increment."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True)
class Frame:
    """A decoded frame: message name, node (0 for the generic controller), signals."""

    name: str
    node: int
    signals: dict[str, Any]


@cache
def load_dbc(name: str) -> cantools.database.can.Database:
    """One of the shipped DBC files (``generic`` or ``odrive``)."""
    path = resources.files("modlearn_hw_can") / "dbc" / f"{name}.dbc"
    return cantools.database.load_string(path.read_text(encoding="utf-8"), database_format="dbc")


def _message(frame_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)


def checked_speed(v: float, limit: float, what: str) -> float:
    """``v`` if finite and ``|v| <= limit`` (up to rounding), else ``ValueError``: an encoder
    refuses what it must not send instead of mapping it (``min(327.67, nan)`` is 327.67)."""
    v = float(v)
    if not math.isfinite(v) or abs(v) > limit * (1 + 1e-9):
        raise ValueError(f"{what} {v!r}: not finite or above the limit {limit}")
    return v


class Codec:
    """Encode what one side sends, decode what it receives. The wheel-command encoders refuse
    (``ValueError``) a non-finite speed or one above ``limits.max_motor_speed``."""

    #: nodes whose heartbeat the host monitors
    nodes: tuple[int, ...]
    n_wheels: int

    def __init__(self, cfg: CanDriveConfig) -> None:
        self.cfg = cfg
        self.n_wheels = len(cfg.kinematics.wheel_angles_deg)
        self.generic = load_dbc("generic")
        kcfg: KickerConfig = cfg.kicker
        self._kick_msg = self.generic.get_message_by_name("KICK" if kcfg.message == "kick" else "RELAY")
        self.kick_id = cfg.kick_frame_id

    def check(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            raise Ignored("error_frame")
        if msg.is_extended_id:
            raise Ignored("extended_id")
        if msg.is_remote_frame:
            raise Ignored("remote")

    def kick(self, sequence: int) -> can.Message:
        k = self.cfg.kicker
        if k.message == "kick":
            sig = {"Pulse_ms": k.pulse_ms, "Power": k.power, "Sequence": sequence & 0xFF}
        else:
            sig = {"Channel": k.relay_channel, "State": 1, "Pulse_ms": k.pulse_ms}
        return _message(self.kick_id, self._kick_msg.encode(sig))

    def decode_kick(self, msg: can.Message) -> Frame | None:
        if msg.arbitration_id != self.kick_id:
            return None
        if len(msg.data) != self._kick_msg.length:
            raise Ignored("bad_length")
        sig = self._kick_msg.decode(bytes(msg.data), decode_choices=False)
        if self.cfg.kicker.message == "relay" and (sig["Channel"] != self.cfg.kicker.relay_channel or not sig["State"]):
            raise Ignored("foreign_node")
        return Frame("KICK", 0, dict(sig))

    # per profile
    def wheels(self, motor_speeds: list[float]) -> list[can.Message]:
        raise NotImplementedError

    def estop(self, nodes: tuple[int, ...] | None = None) -> list[can.Message]:
        """The e-stop frames for ``nodes`` (default: all)."""
        raise NotImplementedError

    def clear_errors(self) -> list[can.Message]:
        raise NotImplementedError

    def arm(self, armed: bool) -> list[can.Message]:
        raise NotImplementedError

    def host_heartbeat(self, counter: int, armed: bool) -> list[can.Message]:
        return []

    def decode(self, msg: can.Message, side: str) -> Frame:
        raise NotImplementedError


class GenericCodec(Codec):
    HOST_RX = ("STATUS", "WHEEL_FB")
    DEVICE_RX = ("ESTOP", "WHEEL_CMD", "HOST_HEARTBEAT", "CLEAR_ERRORS")

    def __init__(self, cfg: CanDriveConfig) -> None:
        super().__init__(cfg)
        g = self.generic
        self.nodes = (0,)
        self._by_side = {
            side: {g.get_message_by_name(n).frame_id: g.get_message_by_name(n) for n in names}
            for side, names in ((HOST, self.HOST_RX), (DEVICE, self.DEVICE_RX))
        }
        self._cmd = g.get_message_by_name("WHEEL_CMD")
        self._fb = g.get_message_by_name("WHEEL_FB")
        self._status = g.get_message_by_name("STATUS")
        self._hb = g.get_message_by_name("HOST_HEARTBEAT")
        self._estop = g.get_message_by_name("ESTOP")
        self._clear = g.get_message_by_name("CLEAR_ERRORS")

    @staticmethod
    def _wheel_signals(speeds: list[float]) -> dict[str, float]:
        vals = list(speeds) + [0.0] * (4 - len(speeds))
        return {f"Wheel{i}_Vel": max(-327.68, min(327.67, float(v))) for i, v in enumerate(vals)}

    def wheels(self, motor_speeds: list[float]) -> list[can.Message]:
        lim = self.cfg.limits.max_motor_speed
        speeds = [checked_speed(v, lim, f"wheel {i} speed") for i, v in enumerate(motor_speeds)]
        return [_message(self._cmd.frame_id, self._cmd.encode(self._wheel_signals(speeds)))]

    def estop(self, nodes: tuple[int, ...] | None = None) -> list[can.Message]:
        return [_message(self._estop.frame_id, self._estop.encode({"Engage": 1}))]

    def clear_errors(self) -> list[can.Message]:
        return [_message(self._clear.frame_id, self._clear.encode({"Clear_Estop": 1}))]

    def arm(self, armed: bool) -> list[can.Message]:
        return self.host_heartbeat(0, armed)

    def host_heartbeat(self, counter: int, armed: bool) -> list[can.Message]:
        return [_message(self._hb.frame_id, self._hb.encode({"Counter": counter & 0xFF, "Arm": int(armed)}))]

    # device side
    def feedback(self, motor_speeds: list[float]) -> list[can.Message]:
        if not all(math.isfinite(v) for v in motor_speeds):
            raise ValueError(f"non-finite wheel feedback {motor_speeds!r}")
        return [_message(self._fb.frame_id, self._fb.encode(self._wheel_signals(motor_speeds)))]

    def status(self, state: int, errors: int, kicks: int, counter: int, trips: int) -> can.Message:
        sig = {"State": state, "Errors": errors & 0xFFFF, "Kick_Count": kicks & 0xFF, "Counter": counter & 0xFF,
               "Watchdog_Trips": min(trips, 255)}  # fmt: skip
        return _message(self._status.frame_id, self._status.encode(sig))

    def decode(self, msg: can.Message, side: str) -> Frame:
        self.check(msg)
        if side == DEVICE:
            kick = self.decode_kick(msg)
            if kick is not None:
                return kick
        m = self._by_side[side].get(msg.arbitration_id)
        if m is None:
            raise Ignored("unknown_id")
        if len(msg.data) != m.length:
            raise Ignored("bad_length")
        try:
            sig = m.decode(bytes(msg.data), decode_choices=False, scaling=True)
        except Exception:
            raise Ignored("decode_error") from None
        return Frame(m.name, 0, dict(sig))


class ODriveCodec(Codec):
    HOST_RX = ("Heartbeat", "Get_Encoder_Estimates")
    DEVICE_RX = ("Estop", "Set_Axis_State", "Set_Controller_Mode", "Set_Input_Vel", "Clear_Errors")

    def __init__(self, cfg: CanDriveConfig) -> None:
        super().__init__(cfg)
        self.db = db = load_dbc("odrive")
        self.nodes = tuple(cfg.odrive.node_ids)
        self._by_side = {
            side: {db.get_message_by_name(n).frame_id: db.get_message_by_name(n) for n in names}
            for side, names in ((HOST, self.HOST_RX), (DEVICE, self.DEVICE_RX))
        }
        self._m = {m.name: m for m in db.messages}

    def frame(self, node: int, name: str, signals: dict[str, Any] | None = None) -> can.Message:
        m = self._m[name]
        return _message((node << 5) | m.frame_id, m.encode(signals or {}))

    def wheels(self, motor_speeds: list[float]) -> list[can.Message]:
        lim = self.cfg.limits.max_motor_speed
        return [
            self.frame(node, "Set_Input_Vel",
                       {"Input_Vel": checked_speed(w, lim, f"node {node} speed") / (2 * math.pi), "Input_Torque_FF": 0.0})
            for node, w in zip(self.nodes, motor_speeds, strict=True)
        ]  # fmt: skip

    def estop(self, nodes: tuple[int, ...] | None = None) -> list[can.Message]:
        return [self.frame(node, "Estop") for node in (self.nodes if nodes is None else nodes)]

    @staticmethod
    def request_encoder(nodes: tuple[int, ...]) -> list[can.Message]:
        """Get_Encoder_Estimates requests: a remote frame (RTR) under each node's id, DLC 8 (the
        answer's length); the axis answers with the same id (docs: "Get_ messages ... requested
        explicitly by the master ... with the RTR bit set"; 0.5 can_simple.cpp ``if (msg.rtr)``)."""
        return [can.Message(arbitration_id=node << 5 | CMD_GET_ENCODER_ESTIMATES, is_remote_frame=True, dlc=8,
                            is_extended_id=False) for node in nodes]  # fmt: skip

    def clear_errors(self) -> list[can.Message]:
        return [self.frame(node, "Clear_Errors", {"Identify": 0}) for node in self.nodes]

    def arm(self, armed: bool) -> list[can.Message]:
        """Arming: Set_Controller_Mode (velocity), Set_Input_Vel 0, then Set_Axis_State CLOSED_LOOP,
        per node. The zero comes before closed loop because an axis keeps its last input_vel
        through IDLE and closed loop starts on it (0.5 ``can_simple.cpp`` stores Set_Input_Vel in any
        state; ``Axis::start_closed_loop_control`` does not reset it): after a host crash or a
        device watchdog trip the wheel would resume the old speed until the first ``write()``.
        Disarming: Set_Axis_State IDLE."""
        out = []
        for node in self.nodes:
            if armed:
                out.append(self.frame(node, "Set_Controller_Mode",
                                      {"Control_Mode": CONTROL_VELOCITY, "Input_Mode": self.cfg.odrive.input_mode}))  # fmt: skip
                out.append(self.frame(node, "Set_Input_Vel", {"Input_Vel": 0.0, "Input_Torque_FF": 0.0}))
            out.append(self.frame(node, "Set_Axis_State",
                                  {"Axis_Requested_State": AXIS_CLOSED_LOOP if armed else AXIS_IDLE}))  # fmt: skip
        return out

    def decode(self, msg: can.Message, side: str) -> Frame:
        self.check(msg)
        if side == DEVICE:
            kick = self.decode_kick(msg)
            if kick is not None:
                return kick
        node, cmd = msg.arbitration_id >> 5, msg.arbitration_id & 0x1F
        m = self._by_side[side].get(cmd)
        if m is None:
            raise Ignored("unknown_id")
        if node not in self.nodes:
            raise Ignored("foreign_node")
        if len(msg.data) != m.length:
            raise Ignored("bad_length")
        try:
            sig = m.decode(bytes(msg.data), decode_choices=False) if m.length else {}
        except Exception:
            raise Ignored("decode_error") from None
        return Frame(m.name, node, dict(sig))


def make_codec(cfg: CanDriveConfig) -> Codec:
    return GenericCodec(cfg) if cfg.profile == "generic" else ODriveCodec(cfg)


def open_bus(cfg: CanDriveConfig, **extra: Any) -> can.BusABC:
    """``can.Bus`` from the config (interface, channel, bitrate)."""
    return can.Bus(interface=cfg.interface, channel=cfg.channel, bitrate=cfg.bitrate, **extra)


def describe(msg: can.Message, codecs: list[Codec]) -> str:
    """One line for ``modlearn can monitor``: id, data, and the decoding if a DBC knows it."""
    head = f"{msg.timestamp:.6f} {msg.arbitration_id:03x} [{len(msg.data)}] {bytes(msg.data).hex(' ')}"
    for codec in codecs:
        for side in (HOST, DEVICE):
            try:
                f = codec.decode(msg, side)
            except Ignored:
                continue
            node = f" node {f.node}" if isinstance(codec, ODriveCodec) else ""
            sig = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in f.signals.items())
            return f"{head}  {f.name}{node} {sig}"
    if msg.is_error_frame:
        return f"{head}  ERROR FRAME"
    return head
