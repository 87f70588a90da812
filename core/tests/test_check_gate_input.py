"""check_gate gives a gate what the learner gives it: every field of every GateInput set, one
entry per module in each array, and ground truth only through observe_truth."""

import numpy as np
from modlearn import GateInput, Transition
from modlearn.gates import PaperGate
from modlearn.testing import check_gate, gate_input


class Recording(PaperGate):
    inputs: list = []
    truths: list = []

    def observe_truth(self, opponent_policy):
        Recording.truths.append((self.n_modules, opponent_policy))

    def step(self, observation):
        Recording.inputs.append((self.n_modules, observation))
        return super().step(observation)


def test_every_step_gets_every_field_of_gate_input():
    Recording.inputs, Recording.truths = [], []
    check_gate(lambda: Recording(PaperGate.Config(window=10, min_trials=0)))
    assert Recording.inputs and Recording.truths
    names = list(GateInput._fields)
    assert names == ["transition", "prob", "visits", "novelty", "stay_prob"]
    for n, x in Recording.inputs:
        assert isinstance(x, GateInput) and all(getattr(x, name) is not None for name in names)
        t = x.transition
        assert isinstance(t, Transition)
        assert [type(v) for v in t] == [int, int, int, float, bool]
        for name in names[1:]:
            a = getattr(x, name)
            assert isinstance(a, np.ndarray) and a.shape == (n,) and np.all(np.isfinite(a)), (name, a)
    ends = [x.transition.terminal for _, x in Recording.inputs]
    assert any(ends) and not all(ends)  # moving transitions and a terminal one
    assert {x.transition.reward for _, x in Recording.inputs} == {-0.002, 1.0}
    assert all(truth is None for _, truth in Recording.truths)


def test_gate_input_sets_every_field_by_default():
    x = gate_input([0.5, 0.2], [3, 0])
    assert x.transition == Transition(0, 0, 1, 0.0, False)
    assert np.allclose(x.novelty, [0.25, 1.0]) and np.allclose(x.stay_prob, [0.0, 0.0])
