"""modlearn.deploy.load_agent: a run's frozen agent and the action map of the environment it was
trained in (a Drivable one), or a refusal that says why."""

from __future__ import annotations

import pytest
import yaml
from conftest import TOY_CONFIG
from modlearn.config import validate_config
from modlearn.deploy import load_agent
from modlearn.hardware import ZERO, ActionMap, BodyVelocity
from modlearn.plugins import get_plugins
from modlearn.training import train
from toys import ToyEnv


@pytest.fixture
def toy_run(toy_registry, tmp_path):
    data = yaml.safe_load(TOY_CONFIG)
    data["schedule"] = [{"trials": 3, "opponent": "push"}]
    return train(validate_config(data, toy_registry), run_dir=tmp_path / "run").directory


def test_a_run_whose_environment_drives_no_robot_is_refused(toy_run):
    with pytest.raises(ValueError, match="environment 'toy_corridor' has no action_map"):
        load_agent(toy_run, get_plugins())


def test_the_agent_comes_with_its_environment_s_action_map(toy_run, monkeypatch):
    wheels = ActionMap((BodyVelocity(-0.3, 0.0, 0.0), BodyVelocity(0.3, 0.0, 0.0)), hold_max_frames=4)
    monkeypatch.setattr(ToyEnv, "action_map", lambda self: wheels, raising=False)
    agent, actions = load_agent(toy_run, get_plugins())
    assert actions == wheels and agent.n_actions == 2 and not agent.learning


def test_an_action_map_of_another_size_is_refused(toy_run, monkeypatch):
    monkeypatch.setattr(ToyEnv, "action_map", lambda self: ActionMap((ZERO,) * 3), raising=False)
    with pytest.raises(ValueError, match="its action map has 3 actions, the environment 2"):
        load_agent(toy_run, get_plugins())
