import pytest
from modlearn.testing import check_planner
from modlearn_planner_dp import DPPlanner


@pytest.mark.parametrize("replan", ["incremental", "sweep"])
def test_contract(replan):
    check_planner(lambda: DPPlanner(DPPlanner.Config(replan=replan), n_states=6, n_actions=2, seed=0))


def test_contract_gamma099():
    check_planner(lambda: DPPlanner(DPPlanner.Config(gamma=0.99), n_states=6, n_actions=2, seed=0))


def test_registered(modlearn_plugins):
    assert modlearn_plugins.registry.get("planner", "dp") is DPPlanner
