"""The core's environment contract, gymnasium's checker, registration and the light plugin."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium
import modlearn_sim_pymunk.plugin as plugin
import pytest
from gymnasium.utils.env_checker import check_env
from modlearn import Outcome
from modlearn.plugins import load_plugins, set_plugins
from modlearn.testing import check_environment
from modlearn_sim_pymunk import GYM_ID, PassingEnv
from modlearn_sim_pymunk.opponents import StandStill


def test_check_environment_held_actions() -> None:
    check_environment(lambda: PassingEnv())


def test_check_environment_per_frame() -> None:
    check_environment(lambda: PassingEnv(PassingEnv.Config(hold_action=False)))


def test_spaces_and_names() -> None:
    env = PassingEnv()
    assert env.n_states == 61952 == 11 * 11 * 8 * 8 * 8
    assert env.n_actions == 27
    assert env.state_shape == (11, 11, 8, 8, 8)
    assert env.opponent_policies[:2] == ("block_left", "block_right")
    assert {"mark_passer", "chase_ball"} <= set(env.opponent_policies)


def test_unknown_policy_names_the_valid_ones() -> None:
    env = PassingEnv()
    with pytest.raises(ValueError, match="block_left.*block_right"):
        env.reset(seed=0, options={"opponent_policy": "nobody"})


def test_gymnasium_checker_and_make() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings are failures here
        check_env(gymnasium.make(f"modlearn_sim_pymunk:{GYM_ID}", render_mode="rgb_array").unwrapped)
        check_env(PassingEnv(hold_action=False), skip_render_check=True)
    env = gymnasium.make(f"modlearn_sim_pymunk:{GYM_ID}", hold_action=False)
    assert env.observation_space == gymnasium.spaces.Discrete(61952)
    assert env.action_space == gymnasium.spaces.Discrete(27)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs) and info["outcome"] is Outcome.NONE
    assert env.unwrapped.config.hold_action is False
    env.close()


def test_registered_through_the_hook() -> None:
    plugins = load_plugins({"sim_pymunk": plugin}, entry_points=False)
    reg = plugins.registry
    assert reg.get("environment", "pymunk_passing") is PassingEnv
    assert {"block_left", "block_right", "mark_passer", "chase_ball"} <= set(reg.kinds("opponent_policy"))
    env = reg.build({"kind": "pymunk_passing", "max_frames": 50}, "environment")
    assert isinstance(env, PassingEnv) and env.config.max_frames == 50


def test_another_plugin_can_add_a_policy() -> None:
    class Statue(StandStill):
        pass

    class Other:
        from modlearn import hookimpl

        @staticmethod
        @hookimpl
        def modlearn_register_components(registry):  # noqa: ANN001, ANN205
            registry.add_object("opponent_policy", "statue", Statue)

    previous = set_plugins(load_plugins({"sim_pymunk": plugin, "other": Other}, entry_points=False))
    try:
        env = PassingEnv()
        assert "statue" in env.opponent_policies
        _, info = env.reset(seed=0, options={"opponent_policy": "statue"})
        assert info["opponent_policy"] == "statue" and isinstance(env.policy, Statue)
    finally:
        set_plugins(previous)


def test_plugin_module_does_not_import_pymunk() -> None:
    code = "import sys, modlearn_sim_pymunk.plugin; assert 'pymunk' not in sys.modules, 'pymunk imported'"
    subprocess.run([sys.executable, "-c", code], check=True)
