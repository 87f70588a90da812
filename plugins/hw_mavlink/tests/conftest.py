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
