import subprocess
import sys

import pytest
from modlearn.testing import check_predictor
from modlearn_predictor_nn import NeuralPredictor


# The kit checks the model after ONE update of 50 transitions, where the learner makes one per trial
# (about 12 transitions each). The default `min_steps: 10` is set for the learner's rounds (chosen by
# the learning check in docs/results-predictor-nn.md); one round of 10 steps does not yet fit the
# kit's terminal pair, so its planning row keeps non-terminal successors the network imagines
# (weight plan_prior_mass / (n + plan_prior_mass) = 1/11). The kit's round gets 30 (the former default).
KIT_ROUND = {"min_steps": 30}


@pytest.mark.parametrize(
    "cfg",
    [
        {"state_shape": (40,), **KIT_ROUND},
        {"state_shape": (5, 8), **KIT_ROUND},
        {"state_shape": (5, 8), "factor_groups": ((0, 1),), "combine": "network", "min_steps": 120},
        {"state_shape": (40,), "plan_rows": "visited_states", **KIT_ROUND},
    ],
    ids=["one-factor", "two-factors", "network-only", "visited-states"],
)
def test_contract(cfg):
    check_predictor(lambda: NeuralPredictor(NeuralPredictor.Config(**cfg), n_states=40, n_actions=3, seed=0))


def test_contract_with_the_environment_s_state_shape():
    check_predictor(lambda: NeuralPredictor(NeuralPredictor.Config(**KIT_ROUND), n_states=40, n_actions=3, seed=0,
                                            state_shape=(5, 8)))  # fmt: skip


def test_a_saved_model_keeps_the_environment_s_state_shape(tmp_path):
    pred = NeuralPredictor(NeuralPredictor.Config(min_steps=2, max_steps=2), n_states=40, n_actions=3, seed=0,
                           state_shape=(5, 8))  # fmt: skip
    pred.update([0, 9], [1, 2], [9, 17], [0.0, 1.0], [False, True])
    pred.save(tmp_path / "m.nn")
    back = NeuralPredictor.load(tmp_path / "m.nn")
    assert back.shape == (5, 8) and back.config == pred.config and back.config.state_shape is None
    s, a, s2 = [0, 9, 3], [1, 2, 0], [9, 17, 4]
    assert list(back.prob(s, a, s2)) == list(pred.prob(s, a, s2))


def test_registered(modlearn_plugins):
    assert modlearn_plugins.registry.get("predictor", "nn") is NeuralPredictor


def test_plugin_module_does_not_import_torch():
    code = (
        "import sys, modlearn_predictor_nn.plugin, modlearn_predictor_nn\n"
        "from modlearn.plugins import load_plugins\n"
        "load_plugins()\n"
        "print('torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr


def test_the_state_shape_is_the_environment_s_unless_the_config_sets_one():
    cfg = NeuralPredictor.Config()
    assert cfg.state_shape is None and cfg.factor_groups is None
    sim = NeuralPredictor(cfg, n_states=61952, n_actions=27, seed=0, state_shape=(11, 11, 8, 8, 8))
    assert sim.shape == (11, 11, 8, 8, 8) and sim.groups == ((0, 1), (2,), (3,), (4,))  # the ball cell jointly
    grid = NeuralPredictor(cfg, n_states=40, n_actions=3, seed=0, state_shape=(5, 8))
    assert grid.shape == (5, 8) and grid.groups == ((0,), (1,))
    assert NeuralPredictor(cfg, n_states=40, n_actions=3, seed=0).shape == (40,)  # no context: one component
    own = NeuralPredictor(NeuralPredictor.Config(state_shape=(40,)), n_states=40, n_actions=3, state_shape=(5, 8))
    assert own.shape == (40,)  # the config's wins
    with pytest.raises(ValueError, match="state_shape"):
        NeuralPredictor(cfg, n_states=40, n_actions=3, seed=0, state_shape=(11, 11, 8, 8, 8))
    with pytest.raises(ValueError, match="partition"):
        NeuralPredictor(NeuralPredictor.Config(state_shape=(5, 8), factor_groups=((0,),)), n_states=40, n_actions=3)
