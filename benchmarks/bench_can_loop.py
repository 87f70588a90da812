"""Control-loop timing over python-can's virtual bus: period jitter (p50/p99) and
observation-to-frame latency at 30 Hz and 100 Hz.

The loop is the deploy loop's (:class:`modlearn.hardware.Robot` with the CAN drive, generic
profile, against the in-process motor-controller emulator, and the HIL simulator as the
perception), with a fixed pattern of the passing task's actions (its action map) instead of a
trained agent. Jitter is
``|period - 1/rate|``; latency is from the observation's stamp (perception read done) to the
return of the drive's ``bus.send`` of that cycle's wheel command. The last line is JSON.

    python benchmarks/bench_can_loop.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import time

from modlearn.deploy import LoopStats, no_gc_pauses, precise_wait
from modlearn.hardware import Robot
from modlearn.plugins import get_plugins


def measure(rate_hz: float, seconds: float, channel: str) -> dict:
    reg = get_plugins().registry
    drive = reg.build({"kind": "can", "interface": "virtual", "channel": channel}, "drive")
    perception = reg.build({"kind": "sim", "opponent_policy": "block_right"}, "perception")
    emulator = drive.make_emulator()
    robot = Robot(drive, perception)
    task = reg.build({"kind": "pymunk_passing"}, "environment")
    actions = task.action_map()
    task.close()
    stats = LoopStats(period=1.0 / rate_hz)
    emulator.start()
    try:
        robot.start()
        robot.reset(seed=0)
        deadline = last = time.perf_counter()
        end = last + seconds
        i = 0
        while time.perf_counter() < end:
            deadline += stats.period
            precise_wait(deadline)
            now = time.perf_counter()
            stats.periods.append(now - last)
            last = now
            obs = robot.sense(now)
            if obs.done:
                obs = robot.reset(seed=i)
            res = robot.act(obs, actions.velocity((i // 15) % actions.n_actions), now)
            stats.latencies.append(res.frame_sent - obs.stamp)
            stats.cycles += 1
            i += 1
    finally:
        robot.stop()
        emulator.stop()
    s = stats.summary()
    s["health"] = drive.status().health.name
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="per rate")
    args = ap.parse_args()
    results = {}
    for rate in (30, 100):
        with no_gc_pauses():
            r = measure(rate, args.seconds, f"bench-{rate}")
        results[rate] = r
        print(f"{rate:>3} Hz: {r['cycles']} cycles, rate {r['rate_hz']:.2f} Hz, jitter p50 {r['p50_jitter_ms']:.3f} "
              f"p99 {r['p99_jitter_ms']:.3f} max {r['max_jitter_ms']:.3f} ms, latency p50 {r['p50_latency_ms']:.3f} "
              f"p99 {r['p99_latency_ms']:.3f} ms, overruns {r['overruns']}, drive {r['health']}")  # fmt: skip
    print(json.dumps({
        "p50_jitter_ms_30hz": results[30]["p50_jitter_ms"],
        "p99_jitter_ms_30hz": results[30]["p99_jitter_ms"],
        "p99_jitter_ms_100hz": results[100]["p99_jitter_ms"],
        "p99_latency_ms_30hz": results[30]["p99_latency_ms"],
        "p50_latency_ms_30hz": results[30]["p50_latency_ms"],
        "p99_latency_ms_100hz": results[100]["p99_latency_ms"],
    }))


if __name__ == "__main__":
    main()
