"""Shared fixtures of the hw_mavlink tests: a fake vehicle on 127.0.0.1 (port chosen by the OS)
and a drive connected to it, with short safety timings; every thread a test started must have
been joined when it ends."""

from __future__ import annotations

import pytest
from modlearn_hw_mavlink.config import MavlinkDriveConfig, VehicleConfig
from modlearn_hw_mavlink.drive import MavlinkDrive
from modlearn_hw_mavlink.vehicle import FakeVehicle

FAST = dict(heartbeat_period_s=0.1, heartbeat_timeout_s=0.4, watchdog_s=0.15, startup_timeout_s=1.0,
            command_timeout_s=0.1, confirm_timeout_s=0.5)  # fmt: skip


@pytest.fixture(autouse=True)
def no_thread_left(modlearn_no_thread_left):
    """Every thread a test started must have been joined when it ends (modlearn's test kit)."""


class Rig:
    """A started fake vehicle and drives built against it; everything closed by ``close``."""

    def __init__(self) -> None:
        self.vehicles: list[FakeVehicle] = []
        self.drives: list[MavlinkDrive] = []

    def vehicle(self, vehicle: dict | None = None, **drive_fields) -> FakeVehicle:
        dcfg = MavlinkDriveConfig(**drive_fields)
        vcfg = VehicleConfig(**{"heartbeat_period_s": 0.05, **(vehicle or {})})
        v = FakeVehicle(dcfg, vcfg, address="udpin:127.0.0.1:0")
        v.start()
        self.vehicles.append(v)
        return v

    def drive(self, vehicle: FakeVehicle, **fields) -> MavlinkDrive:
        cfg = {**vehicle.dcfg.model_dump(exclude={"connection", "emulator"}), **FAST, **fields}
        d = MavlinkDrive(MavlinkDriveConfig(connection=f"udpout:127.0.0.1:{vehicle.port}", **cfg))
        self.drives.append(d)
        return d

    def pair(self, vehicle: dict | None = None, activate: bool = True, **fields) -> tuple[FakeVehicle, MavlinkDrive]:
        v = self.vehicle(vehicle, **{k: fields[k] for k in ("motion", "firmware", "kicker", "rc") if k in fields})
        d = self.drive(v, **fields)
        d.configure()
        if activate:
            d.activate()
        return v, d

    def close(self) -> None:
        for d in self.drives:
            d.close()
        for v in self.vehicles:
            v.stop()


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


# --- an ArduPilot Rover on simulated time -----------------------------------------------------------
#
# Written from ArduPilot's documented behaviour (https://ardupilot.org/dev/docs/mavlink-rover-commands.html,
# https://mavlink.io/en/services/command.html), not from the plugin's FakeVehicle: HEARTBEAT every
# ``heartbeat_s`` (type GROUND_ROVER, autopilot ARDUPILOTMEGA, base_mode CUSTOM_MODE_ENABLED | SAFETY_ARMED,
# custom_mode = the Rover mode number), COMMAND_ACK to every COMMAND_LONG, RC_CHANNELS_OVERRIDE taken from
# the GCS system id only. A MemLink carries the bytes both ways at once.

from collections import deque  # noqa: E402

from modlearn_hw_mavlink import protocol as p  # noqa: E402


class MemLink:
    """A pymavlink-like connection in memory: what the drive sends goes straight to the rover."""

    def __init__(self, rover: SimRover) -> None:
        self.rover = rover
        self.mav = p.mavlink2().MAVLink(self, srcSystem=255, srcComponent=191)
        self.inbox: deque[bytes] = deque()
        self.fd = None

    def write(self, buf: bytes) -> None:
        self.rover.receive(bytes(buf))

    def recv(self, n: int = 1024) -> bytes:
        self.rover.step()
        return self.inbox.popleft() if self.inbox else b""

    def close(self) -> None:
        pass


class SimRover:
    HOLD, MANUAL = 4, 0

    def __init__(self, clock, *, mode: int = 4, heartbeat_s: float = 0.1) -> None:
        self.clock, self.mode, self.armed, self.heartbeat_s = clock, mode, False, heartbeat_s
        self.deny_arm = False  # arming fails its pre-arm checks: ACK FAILED
        self.ignore_disarm = False  # a forced disarm is not carried out (no ACK, stays armed)
        self.silent = False
        self.link = MemLink(self)
        self.mav = p.mavlink2().MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self.parser = p.mavlink2().MAVLink(None)
        self.parser.robust_parsing = True
        self.received: list[tuple[float, object]] = []
        self._next_hb = clock()

    def factory(self) -> MemLink:
        return self.link

    def send(self, msg) -> None:
        self.link.inbox.append(bytes(msg.pack(self.mav)))

    def heartbeat(self) -> None:
        base = p.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (p.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.send(self.mav.heartbeat_encode(p.MAV_TYPE_GROUND_ROVER, p.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode,
                                            p.MAV_STATE_ACTIVE))  # fmt: skip

    def step(self) -> None:
        while self._next_hb <= self.clock():
            if not self.silent:
                self.heartbeat()
            self._next_hb += self.heartbeat_s

    def receive(self, data: bytes) -> None:
        for m in self.parser.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                continue
            self.received.append((self.clock(), m))
            if m.get_type() == "COMMAND_LONG" and not self.silent:
                self.command(m)

    def command(self, m) -> None:
        ack = p.RESULT_ACCEPTED
        if m.command == p.CMD_DO_SET_MODE:
            self.mode = int(m.param2)
        elif m.command == p.CMD_COMPONENT_ARM_DISARM:
            if m.param1 == 1.0:
                ack = p.RESULT_FAILED if self.deny_arm else ack
                self.armed = self.armed or not self.deny_arm
            elif self.ignore_disarm:
                return
            else:
                self.armed = False
        self.send(self.mav.command_ack_encode(m.command, ack))

    def messages(self, kind: str, since: float = -float("inf")) -> list[tuple[float, object]]:
        return [(t, m) for t, m in self.received if m.get_type() == kind and t >= since]


@pytest.fixture
def sim_rover():
    return SimRover
