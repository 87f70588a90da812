"""The MAVLink drive passes modlearn's drive check (check_drive) on simulated time, against an
ArduPilot Rover written from its documented behaviour (conftest.SimRover). What reached the
vehicle is its last setpoint, decoded as the vehicle reads it."""

from __future__ import annotations

import pytest
from modlearn.hardware import BodyVelocity
from modlearn.testing import check_drive
from modlearn_hw_mavlink import protocol as p
from modlearn_hw_mavlink.config import MavlinkDriveConfig
from modlearn_hw_mavlink.drive import MavlinkDrive

SIM = dict(heartbeat_timeout_s=0.5, telemetry_rate_hz=0.0)


def last_setpoint(rover, config: MavlinkDriveConfig) -> BodyVelocity | None:
    if config.motion == "rc_override":
        sent = rover.messages("RC_CHANNELS_OVERRIDE")
        if not sent:
            return None
        chans = [getattr(sent[-1][1], f"chan{i}_raw") for i in range(1, 19)]
        return BodyVelocity(*(v or 0.0 for v in p.rc_body_velocity(chans, config.rc)))  # released: 0
    sent = rover.messages("SET_POSITION_TARGET_LOCAL_NED")
    if not sent:
        return None
    m = sent[-1][1]
    return BodyVelocity(m.vx, -m.vy, -m.yaw_rate)  # FRD -> FLU


# guided_velocity: float32; rc_override: ArduPilot's integer control_in, nearest within half a percent of
# 1.2 m/s (0.006) or half a microsecond of steering plus its truncation (7.1 cd of 4500 for 3 rad/s: 0.0047)
@pytest.mark.parametrize("motion, tol", [("guided_velocity", 1e-6), ("rc_override", 6.5e-3)])
def test_passes_the_kit(sim_rover, motion, tol):
    config = MavlinkDriveConfig(motion=motion, **SIM)
    rig: dict = {}

    def make(clock):
        rig["rover"] = sim_rover(clock)
        return MavlinkDrive(config, connection_factory=rig["rover"].factory, threads=False, clock=clock)

    check_drive(make, sent=lambda: last_setpoint(rig["rover"], config), tol=tol)
