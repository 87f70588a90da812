"""The fit gate's ``surprise_ends``: trials whose last transition no module foresaw, at a pair every
mature module knows, add a module once ``surprise_ends`` of them fall within ``surprise_window``
trials; a short trial's end is evidence its few steps cannot sum to ``alarm_llr``."""

import json

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest
from modlearn.gates import FitGate
from modlearn.interfaces import Transition
from modlearn.testing import gate_input

END = Transition(5, 13, 9, -1.0, True)  # the opening's pair, ending as no module has seen it end


def _gate(**config) -> FitGate:
    gate = FitGate(FitGate.Config(min_trials=0, **config))
    for _ in range(2):
        gate.add_module()
    return gate


def _trial(gate: FitGate, end_prob: tuple[float, ...], visits: tuple[int, ...] | None = None,
           end: Transition = END) -> bool:  # fmt: skip
    """A trial of three held steps at (5, 13), then its end with these probabilities (one per
    module; each module has seen the pair 500 times unless ``visits``): all_bad at the end."""
    n = len(end_prob)
    visits = list(visits) if visits is not None else [500] * n
    gate.begin_trial()
    for _ in range(2):
        gate.step(gate_input([0.9] * n, visits, transition=Transition(5, 13, 5, 0.0, False), stay_prob=[0.9] * n))
    return gate.step(gate_input(list(end_prob), visits, transition=end, stay_prob=[0.9] * n)).all_bad


def test_off_by_default():
    gate = _gate()
    assert gate.config.surprise_ends is None
    assert [_trial(gate, (0.0, 0.0)) for _ in range(5)] == [False] * 5
    assert "surprise" not in gate.state_dict()


def test_the_second_unforeseen_end_in_the_window_adds_a_module():
    gate = _gate(surprise_ends=2, surprise_window=50)
    assert _trial(gate, (0.0, 0.0)) is False  # the first: new to both modules
    assert _trial(gate, (0.9, 0.0), end=Transition(5, 13, 5, 1.0, True)) is False  # a foreseen end does not count
    # the same end again, now foreseen by the module that ran the first (it learned it): it counts
    assert _trial(gate, (1 / 500, 0.0)) is True
    gate.add_module()  # the learner adds the module: the surprise is spent
    assert _trial(gate, (0.0, 0.0, 0.0)) is False


def test_ends_further_apart_than_the_window_do_not_add_up():
    gate = _gate(surprise_ends=2, surprise_window=3)
    assert _trial(gate, (0.0, 0.0)) is False
    for _ in range(3):
        assert _trial(gate, (0.9, 0.9), end=Transition(5, 13, 5, 1.0, True)) is False
    assert _trial(gate, (0.0, 0.0), end=Transition(5, 13, 8, -1.0, True)) is False  # 4 trials on: the first left
    assert _trial(gate, (0.0, 0.0), end=Transition(5, 13, 7, -1.0, True)) is True


def test_a_pair_a_mature_module_does_not_know_is_no_evidence():
    gate = _gate(surprise_ends=1)
    assert _trial(gate, (0.0, 0.0), visits=(500, 1)) is False  # module 1 never saw (5, 13) twice
    assert _trial(gate, (0.0, 0.0)) is True


def test_young_modules_are_not_judged():
    gate = FitGate(FitGate.Config(min_trials=3, surprise_ends=1))
    gate.add_module()
    assert [_trial(gate, (0.0,), visits=(500,)) for _ in range(4)] == [False, False, False, True]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1), st.booleans()), min_size=1, max_size=12))
def test_the_state_through_json_resumes_the_count(trials):
    """A gate restored from its checkpoint (through JSON, as agent.json holds it) counts as the
    original from there on."""
    gate, twin = _gate(surprise_ends=3, surprise_window=5), _gate(surprise_ends=3, surprise_window=5)
    for p0, p1, other in trials:
        _trial(gate, (p0 * 1e-3, p1 * 1e-3), end=Transition(5, 13, 7 if other else 9, -1.0, True))
    twin.load_state_dict(json.loads(json.dumps(gate.state_dict())))
    for _ in range(3):  # the next trials: the same decisions, the same states
        assert _trial(twin, (0.0, 0.0)) == _trial(gate, (0.0, 0.0))
        assert json.loads(json.dumps(twin.state_dict())) == json.loads(json.dumps(gate.state_dict()))


@pytest.mark.parametrize(("surprise", "message"), [
    (None, "surprise: missing"),
    ({"trial": -1, "trials": [], "ends": []}, "surprise.trial: -1 is not a trial count"),
    ({"trial": 2, "trials": [3], "ends": []}, "surprise.trials: expected trial numbers up to 2"),
    ({"trial": 2, "trials": [1], "ends": [[5, 13]]}, "surprise.ends: expected [state, action, next_state] triples"),
    ({"trial": 2, "trials": [1], "ends": [[5, 13, -9]]}, "surprise.ends: expected"),
])  # fmt: skip
def test_a_damaged_state_is_named(surprise, message):
    gate = _gate(surprise_ends=2)
    _trial(gate, (0.0, 0.0))
    state = json.loads(json.dumps(gate.state_dict()))
    if surprise is None:
        del state["surprise"]
    else:
        state["surprise"] = surprise
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        _gate(surprise_ends=2).load_state_dict(state)
