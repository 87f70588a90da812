"""Contract checks for modlearn components, like Gymnasium's ``check_env``.

Each ``check_*`` raises ``AssertionError`` naming the broken promise. Use them in a plugin's
tests::

    from modlearn.testing import check_predictor
    def test_contract():
        check_predictor(lambda: MyPredictor(MyPredictor.Config(), n_states=50, n_actions=4, seed=0))

The pytest plugin (installed with modlearn) adds the ``modlearn_plugins`` fixture, which loads the
installed plugins plus the ones a test registers, for that test only.
"""

from modlearn.testing.checks import (
    check_environment,
    check_gate,
    check_planner,
    check_predictor,
    gate_input,
    small_chain_model,
)

__all__ = ["check_environment", "check_gate", "check_planner", "check_predictor", "gate_input", "small_chain_model"]
