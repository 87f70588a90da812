"""Stop times of the MAVLink drive, measured on the wall clock with its real I/O thread, over UDP
on 127.0.0.1 against the plugin's fake ArduPilot Rover (RC override in MANUAL; vehicle heartbeat
every 50 ms), while the control loop is stalled (no read, no write: the stops must come from
the drive's own I/O thread). Times are ``perf_counter`` readings in this one process: when the
drive got a message, when the vehicle got one.

* watchdog: last non-zero RC override -> first zero one at the vehicle (watchdog_s 0.2)
* heartbeat loss: the drive's last vehicle HEARTBEAT -> HOLD requested at the vehicle (timeout 0.5 s)
* vehicle leaves the drive's mode (an RC switch): the mode change -> zero RC override at the vehicle
* e-stop: estop() called -> forced disarm at the vehicle; -> confirmed (HEARTBEAT shows disarmed)

    python plugins/hw_mavlink/scripts/stop_times.py [--trials 10]

The last line is JSON (milliseconds: min, median, max per measurement).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from modlearn.hardware import BodyVelocity
from modlearn_hw_mavlink import protocol as p
from modlearn_hw_mavlink.config import MavlinkDriveConfig, VehicleConfig
from modlearn_hw_mavlink.drive import MavlinkDrive
from modlearn_hw_mavlink.vehicle import FakeVehicle

FAST = dict(heartbeat_period_s=0.1, heartbeat_timeout_s=0.5, watchdog_s=0.2, command_timeout_s=0.2, telemetry_rate_hz=0)


def moving(fields: dict) -> bool:
    return fields["chan3_raw"] not in (1500, 0, 65535)


def trial(kind: str) -> float:
    vehicle = FakeVehicle(MavlinkDriveConfig(), VehicleConfig(heartbeat_period_s=0.05), address="udpin:127.0.0.1:0")
    vehicle.start()
    drive = MavlinkDrive(MavlinkDriveConfig(connection=f"udpout:127.0.0.1:{vehicle.port}", **FAST))
    try:
        drive.configure()
        drive.activate()
        for _ in range(20):  # the loop runs, then stalls
            drive.read()
            drive.command(BodyVelocity(0.5, 0.0, 0.0))
            drive.write()
            time.sleep(0.01)
        t0 = time.perf_counter()
        log = lambda: [(t, f) for t, k, f in list(vehicle.motion_log) if k == "RC_CHANNELS_OVERRIDE"]  # noqa: E731
        if kind == "watchdog":
            time.sleep(0.4)
            last = max(t for t, f in log() if moving(f))
            return min(t for t, f in log() if t > last and not moving(f)) - last
        if kind == "heartbeat_loss":
            vehicle.silent = True
            time.sleep(0.8)
            last = drive._hb_last
            hold = [t for t, c, prm in list(vehicle.command_log) if c == p.CMD_DO_SET_MODE and t > t0]
            return hold[0] - last
        if kind == "left_mode":
            # keep the loop going so that the setpoint is non-zero when the mode changes
            t = time.perf_counter()
            vehicle.set_mode_external("HOLD")
            while time.perf_counter() - t < 0.3:
                drive.read()
                drive.command(BodyVelocity(0.5, 0.0, 0.0))
                drive.write()
                time.sleep(0.01)
            return min(tt for tt, f in log() if tt > t and not moving(f)) - t
        if kind == "estop_sent":
            t = time.perf_counter()
            drive.estop("measure")
            time.sleep(0.05)
            forced = [tt for tt, c, prm in list(vehicle.command_log)
                      if c == p.CMD_COMPONENT_ARM_DISARM and prm[1] == p.FORCE_ARM_DISARM and tt > t]  # fmt: skip
            return forced[0] - t
        if kind == "estop_confirmed":
            t = time.perf_counter()
            drive.estop("measure")
            while not drive.estop_confirmed and time.perf_counter() - t < 3:
                time.sleep(0.0005)
            return time.perf_counter() - t
        raise ValueError(kind)
    finally:
        drive.close()
        vehicle.stop()


KINDS = ("watchdog", "heartbeat_loss", "left_mode", "estop_sent", "estop_confirmed")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10)
    args = ap.parse_args()
    result = {}
    for kind in KINDS:
        ms = [trial(kind) * 1000 for _ in range(args.trials)]
        result[kind] = {"min": round(min(ms), 1), "median": round(statistics.median(ms), 1), "max": round(max(ms), 1)}
        print(f"{kind:18s} min {min(ms):7.1f}  median {statistics.median(ms):7.1f}  max {max(ms):7.1f} ms", flush=True)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
