"""Contract checks for modlearn components, like Gymnasium's ``check_env``.

Each ``check_*`` raises ``AssertionError`` naming the broken promise. Use them in a plugin's
tests::

    from modlearn.testing import check_predictor
    def test_contract():
        check_predictor(lambda: MyPredictor(MyPredictor.Config(), n_states=50, n_actions=4, seed=0))

``check_drive`` and ``check_perception`` check the robot side (:mod:`modlearn.hardware`); a
drive's factory takes the :class:`~modlearn.hardware.SimClock` it must run on.

The pytest plugin (installed with modlearn) adds the ``modlearn_plugins`` fixture, which loads the
installed plugins plus the ones a test registers, for that test only.
"""

from modlearn.testing.checks import (
    ADVERSARIAL_FLOATS,
    adversarial_velocities,
    check_drive,
    check_environment,
    check_gate,
    check_perception,
    check_planner,
    check_predictor,
    gate_input,
    small_chain_model,
)

__all__ = [
    "check_environment",
    "check_predictor",
    "check_planner",
    "check_gate",
    "check_drive",
    "check_perception",
    "gate_input",
    "small_chain_model",
    "adversarial_velocities",
    "ADVERSARIAL_FLOATS",
]
