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
# custom_mode = the Rover mode number), COMMAND_ACK to every COMMAND_LONG addressed to the requester (its
# target_system/target_component, as ArduPilot fills them in), RC_CHANNELS_OVERRIDE taken from the GCS system
# id only and read in MANUAL as ArduPilot Rover reads it (``pilot_input``): RC_Channel::pwm_to_angle_dz_trim
# with the rover's own RCn_DZ (Rover/radio.cpp init_rc_in: 30 on steering and throttle, 0 on lateral), then
# Mode::get_pilot_input's steering reversal while the throttle is negative for PILOT_STEER_TYPE 0 and 2
# (Rover/mode.cpp). RCMAP defaults: steering 1, throttle 3, lateral 4; RCn_MIN/TRIM/MAX 1100/1500/1900.
# SET_POSITION_TARGET_LOCAL_NED in GUIDED as Rover/GCS_MAVLink_Rover.cpp handle_set_position_target_local_ned
# takes velocity + yaw rate (``guided``): set_desired_turn_rate_and_speed(yaw_rate, speed_dir * |(vx, vy)|),
# speed_dir the sign of vx; a setpoint whose acceleration is not ignored is dropped.
# A MemLink carries the bytes both ways at once.

import math  # noqa: E402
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
    HOLD, MANUAL, GUIDED = 4, 0, 15

    STEER, THROTTLE, LATERAL = 1, 3, 4  # RCMAP_ROLL, RCMAP_THROTTLE, RCMAP_YAW defaults
    RC_MIN, RC_TRIM, RC_MAX = 1100, 1500, 1900

    def __init__(self, clock, *, mode: int = 4, heartbeat_s: float = 0.1, pilot_steer_type: int = 0,
                 dead_zones: dict[int, int] | None = None) -> None:  # fmt: skip
        self.clock, self.mode, self.armed, self.heartbeat_s = clock, mode, False, heartbeat_s
        self.pilot_steer_type = pilot_steer_type  # PILOT_STEER_TYPE (ArduPilot default 0)
        self.dead_zones = {self.STEER: 30, self.THROTTLE: 30, self.LATERAL: 0, **(dead_zones or {})}  # RCn_DZ
        self.rc_in: dict[int, int] = {}  # overridden PWM per channel (a released channel: absent)
        self.ack_target: tuple[int, int] | None = None  # None: the requester's ids
        self.mav_type, self.autopilot = p.MAV_TYPE_GROUND_ROVER, p.MAV_AUTOPILOT_ARDUPILOTMEGA  # of its HEARTBEAT
        self.deny_arm = False  # arming fails its pre-arm checks: ACK FAILED
        self.ignore_disarm = False  # a forced disarm is not carried out (no ACK, stays armed)
        self.silent = False
        self.link = MemLink(self)
        self.mav = p.mavlink2().MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self.parser = p.mavlink2().MAVLink(None)
        self.parser.robust_parsing = True
        self.received: list[tuple[float, object]] = []
        self.guided: tuple[float, float] | None = None  # GUIDED: speed [m/s] (ahead +), turn rate [rad/s] (right +)
        self._next_hb = clock()

    def factory(self) -> MemLink:
        return self.link

    def send(self, msg) -> None:
        self.link.inbox.append(bytes(msg.pack(self.mav)))

    def heartbeat(self) -> None:
        base = p.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (p.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.send(self.mav.heartbeat_encode(self.mav_type, self.autopilot, base, self.mode, p.MAV_STATE_ACTIVE))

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
            elif m.get_type() == "RC_CHANNELS_OVERRIDE" and m.get_srcSystem() == 255 and self.mode == self.MANUAL:
                self.override(m)
            elif m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and self.mode == self.GUIDED:
                self.position_target(m)

    def position_target(self, m) -> None:
        """The velocity + yaw rate case of handle_set_position_target_local_ned (body or local frame)."""
        ignored = [bool(m.type_mask & bits) for bits in (0x007, 0x038, 0x1C0, 0x400, 0x800)]  # pos vel acc yaw rate
        pos_ign, vel_ign, acc_ign, yaw_ign, rate_ign = ignored
        if not acc_ign or not (pos_ign and not vel_ign and yaw_ign and not rate_ign):
            return
        speed_dir = -1.0 if m.vx < 0 else 1.0
        self.guided = (speed_dir * math.hypot(m.vx, m.vy), m.yaw_rate)

    def override(self, m) -> None:
        """GCS_Common.cpp handle_rc_channels_override: chan1..8 65535 ignore, 0 release; chan9..16 0 and
        65535 ignore, 65534 release; chan17 and chan18 are not read (NUM_RC_CHANNELS 16)."""
        for c in range(1, 17):
            v = getattr(m, f"chan{c}_raw")
            ignore, release = (v == 65535, v == 0) if c <= 8 else (v in (0, 65535), v == 65534)
            if release:
                self.rc_in.pop(c, None)
            elif not ignore:
                self.rc_in[c] = v

    def control_in(self, c: int, high_in: int) -> int:
        """RC_Channel::pwm_to_angle_dz_trim(dead_zone, trim) of channel ``c`` (no radio: trim)."""
        dz = self.dead_zones.get(c, 0)
        r = min(max(self.rc_in.get(c, self.RC_TRIM), self.RC_MIN), self.RC_MAX)
        high, low = self.RC_TRIM + dz, self.RC_TRIM - dz
        if r > high:
            return int(high_in * (r - high) / (self.RC_MAX - high))  # int() truncates toward zero, as C++
        if r < low:
            return int(high_in * (r - low) / (low - self.RC_MIN))
        return 0

    def pilot_input(self) -> tuple[int, int, int]:
        """Mode::get_pilot_input (and the lateral input): steering [cd], throttle [%], lateral [%]."""
        throttle = self.control_in(self.THROTTLE, 100)
        steering = self.control_in(self.STEER, 4500)
        if self.pilot_steer_type in (0, 2) and throttle < 0:  # "reverse their rotation direction when backing up"
            steering = -steering
        return steering, throttle, self.control_in(self.LATERAL, 100)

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
        ts, tc = self.ack_target or (m.get_srcSystem(), m.get_srcComponent())
        self.send(self.mav.command_ack_encode(m.command, ack, 0, 0, ts, tc))

    def messages(self, kind: str, since: float = -float("inf")) -> list[tuple[float, object]]:
        return [(t, m) for t, m in self.received if m.get_type() == kind and t >= since]


@pytest.fixture
def sim_rover():
    return SimRover
