"""End to end over MAVLink: train briefly in simulation, deploy the run in hardware-in-the-loop
mode (MAVLink drive -> UDP on 127.0.0.1 -> the fake vehicle, which integrates the commanded body
velocity and reports it as telemetry -> the simulated passer; the simulator is the camera), and
the ball gets kicked through an acknowledged MAV_CMD_DO_SET_SERVO."""

from __future__ import annotations

import json
import socket
import threading
from pathlib import Path

import pytest
import yaml
from modlearn.deploy import Deployment, load_agent, load_deploy_config
from modlearn.plugins import get_plugins

ROOT = Path(__file__).resolve().parents[1]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def deploy_cfg(tmp_path: Path, **extra) -> Path:
    data = yaml.safe_load((ROOT / "examples" / "deploy_mavlink_hil.yaml").read_text())
    data["drive"]["connection"] = f"udpout:127.0.0.1:{free_udp_port()}"
    drive = extra.pop("drive", {})
    data["drive"].update(drive)
    data.update(extra)
    path = tmp_path / "deploy.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def make_deployment(trained_run: Path, tmp_path: Path, **extra) -> Deployment:
    """A deployment with --emulate; the fake vehicle's port is picked free, retried if taken."""
    plugins = get_plugins()
    agent, actions = load_agent(trained_run, plugins)
    for _ in range(5):
        cfg = load_deploy_config(deploy_cfg(tmp_path, **extra), plugins.registry)
        dep = Deployment(cfg, agent, actions, plugins, emulate=True)
        try:
            dep.emulator.start()
        except OSError:
            continue
        dep.emulator.stop()
        return dep
    raise RuntimeError("no free UDP port on 127.0.0.1")


@pytest.mark.parametrize("motion", ["rc_override", "guided_px4"])
def test_trained_agent_kicks_the_ball_over_mavlink(trained_run, tmp_path, motion):
    before = threading.active_count()
    drive = {} if motion == "rc_override" else {"firmware": "px4", "motion": "guided_velocity"}
    dep = make_deployment(trained_run, tmp_path, episodes=4, duration_s=30, drive=drive)
    stop = threading.Event()
    kicked_at: list[int] = []
    ball_speed: list[float] = []

    def on_cycle(stats):
        env = dep.perception.env
        if env.kicks > 0:
            kicked_at.append(stats.cycles)
            ball_speed.append(float(sum(v * v for v in env.view.ball_velocity) ** 0.5))
            if len(kicked_at) >= 5:
                stop.set()

    summary = dep.run(on_cycle=on_cycle, stop=stop)
    assert summary["status"] in ("stopped", "completed"), summary["status"]
    assert kicked_at or any(e["kicks"] for e in summary["episodes"]), summary["episodes"]
    assert not ball_speed or max(ball_speed) > 1.0
    assert dep.emulator.kicks > 0  # the kick went over MAVLink and was acknowledged
    assert summary["kicks"] > 0 and summary["kicks"] == sum(e["kicks"] for e in summary["episodes"])  # one count
    assert summary["drive"]["health"] in ("OK", "DEGRADED") and not summary["drive"]["estop"]
    # the loop ran on its 30 Hz clock; its jitter is for benchmarks/bench_can_loop.py to judge on a quiet machine
    assert 20 < summary["rate_hz"] < 35 and summary["p99_jitter_ms"] >= 0
    # told to stop at the end: a zero setpoint, then disarmed (the vehicle then brakes at its own
    # deceleration, so the test may end while it still rolls)
    assert dep.emulator.target == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert not dep.emulator.armed
    assert dep.drive.lifecycle.value == "unconfigured" and dep.perception.lifecycle.value == "unconfigured"
    assert threading.active_count() == before


def test_heartbeat_loss_stops_the_deployment(trained_run, tmp_path):
    dep = make_deployment(trained_run, tmp_path, episodes=None, duration_s=10)

    def on_cycle(stats):
        if stats.cycles == 20:
            dep.emulator.silent = True  # the autopilot's link dies
        if stats.cycles == 150:
            raise AssertionError("the loop should have stopped on the lost heartbeat")

    summary = dep.run(on_cycle=on_cycle)
    assert summary["status"].startswith("fault") and "heartbeat" in summary["status"]
    assert summary["drive"]["health"] == "DEAD"
    assert dep.emulator.target == (0.0, 0.0, 0.0) and dep.emulator.mode == 4 and not dep.emulator.armed
    assert dep.drive.lifecycle.value == "unconfigured"


def test_deploy_command_over_mavlink(trained_run, tmp_path):
    from modlearn.cli import app
    from typer.testing import CliRunner

    path = deploy_cfg(tmp_path, episodes=None, duration_s=None)
    res = CliRunner().invoke(app, ["deploy", str(path), "--run", str(trained_run), "--emulate", "--duration", "1",
                                   "--quiet", "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output[res.output.index("{"):])
    assert summary["status"] == "completed" and summary["cycles"] > 20
    assert summary["drive"]["counters"]["vehicle_heartbeats"] >= 3


def test_fake_vehicle_strafes_the_simulated_passer_and_kicks(tmp_path):
    """Without a trained policy: the HIL loop (RobotEnvironment) with a scripted strafe moves the
    pymunk passer sideways through MAVLink telemetry, and a kick request reaches the simulator
    as an executed kick."""
    import math
    import time

    from modlearn.hardware import BodyVelocity, RobotEnvironment

    before = threading.active_count()
    plugins = get_plugins()
    cfg = load_deploy_config(deploy_cfg(tmp_path), plugins.registry)
    drive = plugins.registry.build(cfg.drive, "drive")
    perception = plugins.registry.build(cfg.perception, "perception")
    vehicle = drive.make_emulator()
    vehicle.start()
    robot = RobotEnvironment(drive, perception)
    try:
        robot.start()
        robot.reset(seed=0)
        x0, y0, th0 = perception.env.view.passer
        for _ in range(20):
            robot.cycle(BodyVelocity(0.0, 0.5, 0.0))
            time.sleep(1 / 30)
        x1, y1, th1 = perception.env.view.passer
        dx, dy = x1 - x0, y1 - y0
        ahead = math.cos(th0) * dx + math.sin(th0) * dy
        left = -math.sin(th0) * dx + math.cos(th0) * dy
        assert left > 0.15 and abs(ahead) < 0.3 * left, (ahead, left)  # sideways, to the left
        assert abs(th1 - th0) < 0.1
        kicks_before = perception.kicks_received
        robot.drive.command(BodyVelocity(), kick=True)
        robot.drive.write()
        for _ in range(5):
            robot.cycle(BodyVelocity())
            time.sleep(1 / 30)
        assert vehicle.kicks == 1 and perception.kicks_received == kicks_before + 1
    finally:
        robot.stop()
        vehicle.stop()
    assert threading.active_count() == before
