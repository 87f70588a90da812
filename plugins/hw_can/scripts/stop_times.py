"""Stop times of the CAN drive, measured on the wall clock with its real threads, over
python-can's virtual bus against the plugin's motor-controller emulator (ODrive CAN Simple
profile, 3 axes), while the control loop is stalled (no read, no write: the stops must come from
the drive's own supervisor thread). Every time is taken from the frames' bus timestamps, seen
by a listening bus on the same channel.

* watchdog: last wheel command -> first zero Set_Input_Vel (watchdog_s 0.1)
* heartbeat loss: last heartbeat of the silenced node -> disarm (Set_Axis_State IDLE), timeout 0.5 s
* axis leaves closed loop without an error: its IDLE heartbeat -> disarm of every axis
* e-stop: estop() called -> Estop frames on the bus; -> every node confirmed (IDLE heartbeat)

    python plugins/hw_can/scripts/stop_times.py [--trials 10]

The last line is JSON (milliseconds: min, median, max per measurement).
"""

from __future__ import annotations

import argparse
import json
import statistics
import threading
import time

import can
from modlearn.hardware import BodyVelocity
from modlearn_hw_can.config import CanDriveConfig, EmulatorConfig
from modlearn_hw_can.drive import CanDrive
from modlearn_hw_can.emulator import MotorControllerEmulator

HB, ESTOP, SET_STATE, VEL = 0x001, 0x002, 0x007, 0x00D


class Sniffer:
    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.frames: list[can.Message] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.bus.recv(0.01)
            if m is not None:
                self.frames.append(m)

    def close(self) -> None:
        self._stop.set()
        self._t.join()
        self.bus.shutdown()

    def times(self, cmd: int, since: float, node: int | None = None, pred=None) -> list[float]:
        return [m.timestamp for m in list(self.frames) if m.arbitration_id & 0x1F == cmd and m.timestamp >= since
                and (node is None or m.arbitration_id >> 5 == node) and (pred is None or pred(m))]  # fmt: skip


def trial(kind: str, n: int) -> float:
    channel = f"stop-{kind}-{n}-{time.time_ns()}"
    cfg = CanDriveConfig(channel=channel, profile="odrive")
    emu = MotorControllerEmulator(cfg, EmulatorConfig(heartbeat_period_s=0.05, watchdog_s=5.0))
    sniff = Sniffer(channel)
    drive = CanDrive(cfg)
    emu.start()
    try:
        drive.configure()
        drive.activate()
        for _ in range(20):  # the loop runs, then stalls
            drive.read()
            drive.command(BodyVelocity(0.5, 0.0, 1.0))
            drive.write()
            time.sleep(0.01)
        t0 = time.time()
        if kind == "watchdog":
            time.sleep(0.3)
            last = max(sniff.times(VEL, t0 - 0.05, pred=lambda m: any(m.data[:4])))
            zero = min(sniff.times(VEL, last + 1e-6, pred=lambda m: not any(m.data[:4])))
            return zero - last
        if kind == "heartbeat_loss":
            emu.silent.add(1)
            time.sleep(0.8)
            last = max(sniff.times(HB, t0 - 0.2, node=1))
            return min(sniff.times(SET_STATE, last)) - last
        if kind == "left_closed_loop":
            with emu._lock:
                emu.axes[2].armed = False  # IDLE, no error
            time.sleep(0.2)
            idle = min(sniff.times(HB, t0, node=2, pred=lambda m: m.data[4] == 1))
            return min(sniff.times(SET_STATE, idle)) - idle
        if kind == "estop_sent":
            t = time.time()
            drive.estop("measure")
            time.sleep(0.05)
            return min(sniff.times(ESTOP, t)) - t
        if kind == "estop_confirmed":
            t = time.time()
            drive.estop("measure")
            while not drive.estop_confirmed and time.time() - t < 2:
                time.sleep(0.0005)
            return time.time() - t
        raise ValueError(kind)
    finally:
        drive.close()
        emu.stop()
        sniff.close()


KINDS = ("watchdog", "heartbeat_loss", "left_closed_loop", "estop_sent", "estop_confirmed")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10)
    args = ap.parse_args()
    result = {}
    for kind in KINDS:
        ms = [trial(kind, i) * 1000 for i in range(args.trials)]
        result[kind] = {"min": round(min(ms), 1), "median": round(statistics.median(ms), 1), "max": round(max(ms), 1)}
        print(f"{kind:18s} min {min(ms):7.1f}  median {statistics.median(ms):7.1f}  max {max(ms):7.1f} ms", flush=True)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
