"""The opponents, on a stand-in world (no simulator) and in the passing simulator itself."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from modlearn_plugin_example.opponents import BlockFacing, SwitchLane, lane_point


def world(**changes):
    w = SimpleNamespace(
        time=0.0, ball=[2.0, 1.5], ball_velocity=[0.0, 0.0], passer=[2.0, 0.7, math.pi / 2],
        opponent=[2.0, 2.4, -math.pi / 2], teammate_left=(0.8, 2.8), teammate_right=(3.2, 2.8),
        lane_fraction=0.5, react_delay=0.3, max_speed=0.8, kicked=False,
    )  # fmt: skip
    for k, v in changes.items():
        setattr(w, k, v)
    return w


def heads_to(cmd, w, point):
    return cmd[0] * (point[0] - w.opponent[0]) + cmd[1] * (point[1] - w.opponent[1]) > 0


def test_switch_lane_blocks_left_then_right():
    policy, w = SwitchLane(), world()
    policy.reset(w, np.random.default_rng(0))
    assert 1.0 <= policy.switch_time <= 2.5
    assert policy.command(w)[:2] == (0.0, 0.0)  # waits for the reaction delay
    w.time = 0.5
    assert heads_to(policy.command(w), w, lane_point(w, "left"))
    w.time = policy.switch_time + 0.01
    cmd = policy.command(w)
    assert heads_to(cmd, w, lane_point(w, "right")) and math.hypot(cmd[0], cmd[1]) <= w.max_speed + 1e-9


def test_switch_time_comes_from_the_environment_rng():
    times = []
    for seed in (1, 1, 2):
        p = SwitchLane()
        p.reset(world(), np.random.default_rng(seed))
        times.append(p.switch_time)
    assert times[0] == times[1] != times[2]


def test_block_facing_follows_the_passer_heading():
    policy, w = BlockFacing(), world(time=1.0)
    policy.reset(w, np.random.default_rng(0))
    left = math.atan2(2.8 - 0.7, 0.8 - 2.0)
    right = math.atan2(2.8 - 0.7, 3.2 - 2.0)
    w.passer = [2.0, 0.7, left]
    policy.command(w)
    w.time, w.passer = 2.0, [2.0, 0.7, left]
    assert policy.side(w) == "left"
    w.time, w.passer = 3.0, [2.0, 0.7, right]
    assert policy.side(w) == "right"
    w.time += 0.1
    w.passer = [2.0, 0.7, left]
    assert policy.side(w) == "right"  # holds its choice for 0.5 s


def test_a_kicked_ball_is_intercepted():
    policy, w = SwitchLane(), world(time=0.5)
    policy.reset(w, np.random.default_rng(0))
    policy.command(w)  # guards the left lane point
    guard = lane_point(w, "left")
    w.kicked, w.ball_velocity = True, [guard[0] - w.ball[0], guard[1] - w.ball[1]]
    w.time = policy.switch_time + 1  # even after the switch it chases the ball first
    assert heads_to(policy.command(w), w, guard)


@pytest.fixture
def passing_env(example_plugins):
    registry = example_plugins.registry
    if "pymunk_passing" not in registry.kinds("environment"):
        pytest.skip("the passing simulator plugin (modlearn-sim_pymunk) is not installed")
    return registry.build({"kind": "pymunk_passing", "hold_action": False}, "environment")


def test_the_simulator_runs_them(passing_env):
    env = passing_env
    assert {"switch_lane", "block_facing"} <= set(env.opponent_policies)
    env.reset(seed=3, options={"opponent_policy": "switch_lane"})
    xs = []
    for _ in range(120):  # 4 s of standing still (action 13): the opponent crosses over
        *_, info = env.step(13)
        xs.append(env.view.opponent[0])
    assert info["opponent_policy"] == "switch_lane"
    left_x, right_x = lane_point(env.view, "left")[0], lane_point(env.view, "right")[0]
    assert min(xs) < 0.5 * (2.0 + left_x) and xs[-1] > 0.5 * (2.0 + right_x)
    env.reset(seed=3, options={"opponent_policy": "switch_lane"})
    again = [env.step(13) and env.view.opponent[0] for _ in range(120)]
    assert again == xs  # reproducible from the seed
