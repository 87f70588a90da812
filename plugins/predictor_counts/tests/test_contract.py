from modlearn.testing import check_predictor
from modlearn_predictor_counts import CountsPredictor


def test_contract_dirichlet():
    check_predictor(lambda: CountsPredictor(CountsPredictor.Config(), n_states=40, n_actions=3, seed=0))


def test_contract_floor():
    check_predictor(
        lambda: CountsPredictor(CountsPredictor.Config(prior="floor", floor=1e-3), n_states=40, n_actions=3, seed=0)
    )


def test_registered(modlearn_plugins):
    assert modlearn_plugins.registry.get("predictor", "counts") is CountsPredictor
