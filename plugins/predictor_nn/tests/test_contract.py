import subprocess
import sys

import pytest
from modlearn.testing import check_predictor
from modlearn_predictor_nn import NeuralPredictor


@pytest.mark.parametrize(
    "cfg",
    [
        {"state_shape": (40,)},
        {"state_shape": (5, 8)},
        {"state_shape": (5, 8), "factor_groups": ((0, 1),), "combine": "network", "min_steps": 120},
        {"state_shape": (40,), "plan_rows": "visited_states"},
    ],
    ids=["one-factor", "two-factors", "network-only", "visited-states"],
)
def test_contract(cfg):
    check_predictor(lambda: NeuralPredictor(NeuralPredictor.Config(**cfg), n_states=40, n_actions=3, seed=0))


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


def test_default_config_is_the_simulator():
    cfg = NeuralPredictor.Config()
    assert cfg.state_shape == (11, 11, 8, 8, 8)
    with pytest.raises(ValueError, match="state_shape"):
        NeuralPredictor(cfg, n_states=40, n_actions=3, seed=0)
    with pytest.raises(ValueError, match="partition"):
        NeuralPredictor(NeuralPredictor.Config(state_shape=(5, 8), factor_groups=((0,),)), n_states=40, n_actions=3)
