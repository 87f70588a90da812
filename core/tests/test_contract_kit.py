import numpy as np
import pytest
from modlearn import Outcome
from modlearn.hardware import ZERO, ActionMap
from modlearn.gates import FitGate, OracleGate, PaperGate
from modlearn.testing import check_environment, check_gate, check_planner, check_predictor, gate_input
from toys import ToyEnv, ToyPlanner, ToyPredictor


def test_toys_pass_the_kit():
    check_environment(lambda: ToyEnv())
    check_predictor(lambda: ToyPredictor(n_states=40, n_actions=3))
    check_planner(lambda: ToyPlanner(n_states=6, n_actions=2, seed=0))


def _ends_with(**fields):
    """A toy corridor whose info at the trial's end is changed by ``fields``."""

    class Changed(ToyEnv):
        def step(self, action):
            state, reward, terminated, truncated, info = super().step(action)
            return state, reward, terminated, truncated, info | (fields if terminated or truncated else {})

    return Changed


@pytest.mark.parametrize(("fields", "problem"), [
    ({"outcome": Outcome.TIMEOUT}, "terminated trial must report Outcome.SUCCESS or Outcome.FAILURE"),
    ({"outcome": 7}, r"info\['outcome'\] must be a modlearn.Outcome"),
    ({"outcome_detail": 3}, r"info\['outcome_detail'\] must be a str"),
])  # fmt: skip
def test_kit_catches_an_environment_that_reports_its_end_wrongly(fields, problem):
    with pytest.raises(AssertionError, match=problem):
        check_environment(_ends_with(**fields))


def test_kit_catches_an_environment_that_reports_an_end_while_running():
    class Early(ToyEnv):
        def step(self, action):
            state, reward, terminated, truncated, info = super().step(action)
            return state, reward, terminated, truncated, {**info, "outcome": Outcome.FAILURE}

    with pytest.raises(AssertionError, match="Outcome.NONE until the trial ends"):
        check_environment(lambda: Early(ToyEnv.Config(length=40, max_steps=30)))


def test_kit_catches_a_state_shape_or_action_map_that_does_not_fit():
    class Misshapen(ToyEnv):
        state_shape = (2, 2)  # the toy has 5 states

    class Misdriven(ToyEnv):
        def action_map(self):
            return ActionMap((ZERO,) * 3)  # the toy has 2 actions

    with pytest.raises(AssertionError, match="state_shape"):
        check_environment(Misshapen)
    with pytest.raises(AssertionError, match="one velocity per action"):
        check_environment(Misdriven)


def test_kit_passes_an_environment_that_names_its_ends():
    check_environment(_ends_with(outcome_detail="reached_the_end"))


def test_paper_and_fit_gates_pass_the_kit():
    check_gate(lambda: PaperGate(PaperGate.Config(window=10, min_trials=0)))
    check_gate(lambda: FitGate(FitGate.Config(window=10, min_trials=0)))
    check_gate(lambda: FitGate(FitGate.Config(window=10, min_trials=0, state_changes=True)))


def test_kit_catches_a_gate_that_does_not_count_its_modules():
    class Forgetful(PaperGate):
        def add_module(self):
            pass

    with pytest.raises(AssertionError, match="n_modules must count"):
        check_gate(lambda: Forgetful(PaperGate.Config(min_trials=0)))


def test_kit_catches_a_planner_whose_reseed_does_not_restart_its_generator():
    class Unseeded(ToyPlanner):
        def reseed(self, seed):
            self.rng = np.random.default_rng()

    with pytest.raises(AssertionError, match="reseed"):
        check_planner(lambda: Unseeded(ToyPlanner.Config(epsilon=0.5), n_states=6, n_actions=2, seed=0))


class KeepsQ(ToyPlanner):
    def state_dict(self):
        return {"q": self.q.copy()}

    def load_state_dict(self, state):
        if set(state) != {"q"}:
            raise ValueError(f"arrays {sorted(state)} are not ['q']")
        self.q = state["q"].copy()


def test_kit_passes_a_planner_that_keeps_its_q():
    check_planner(lambda: KeepsQ(n_states=6, n_actions=2, seed=0))


def restores_nothing(self, state):
    pass


def checks_nothing(self, state):
    self.q = state.get("q", self.q)


def refuses_everything(self, state):
    raise ValueError("bad state")


def names_nothing(self, state):
    if "q" not in state:
        raise ValueError("bad state")
    self.q = state["q"].copy()


@pytest.mark.parametrize(
    ("load_state_dict", "words"),
    [
        (restores_nothing, "same Q values"),
        (checks_nothing, "without 'q' must raise"),
        (refuses_everything, "refused what state_dict"),
        (names_nothing, "does not name 'q'"),
    ],
)
def test_kit_catches_a_planner_state_that_does_not_round_trip(load_state_dict, words):
    broken = type("Broken", (KeepsQ,), {"load_state_dict": load_state_dict})
    with pytest.raises(AssertionError, match=words):
        check_planner(lambda: broken(n_states=6, n_actions=2, seed=0))


def test_kit_catches_a_planner_state_that_is_not_arrays():
    class Listy(KeepsQ):
        def state_dict(self):
            return {"q": self.q.tolist()}

    with pytest.raises(AssertionError, match="numpy arrays"):
        check_planner(lambda: Listy(n_states=6, n_actions=2, seed=0))


def test_kit_catches_a_broken_predictor():
    class Overconfident(ToyPredictor):
        def prob(self, state, action, next_state):
            return np.ones(len(state))

    with pytest.raises(AssertionError, match="never-seen successor"):
        check_predictor(lambda: Overconfident(n_states=40, n_actions=3))


def test_kit_catches_a_wrong_planner():
    class Myopic(ToyPlanner):
        def plan(self, model):
            self.q[:] = 0

    with pytest.raises(AssertionError, match="eq. 3"):
        check_planner(lambda: Myopic(n_states=6, n_actions=2))


def test_paper_gate_equation():
    gate = PaperGate(PaperGate.Config(window=3, lam=2.0))
    gate.add_module()
    gate.add_module()
    gate.begin_trial()
    seq = [(0.5, 0.1), (0.2, 0.3), (0.1, 0.4), (0.0, 0.9)]
    for p in seq:
        d = gate.step(gate_input(p, [9, 9]))
    # g_i = prod over the last T=3 steps of exp(lambda p_i)
    expected = np.log([np.prod(np.exp(2.0 * np.array([s[i] for s in seq[-3:]]))) for i in range(2)])
    assert np.allclose(d.signal, expected)
    assert d.selected == 1


def test_oracle_gate_maps_policies_and_requests_modules():
    gate = OracleGate()
    gate.add_module()
    gate.observe_truth("block_right")
    d = gate.step(gate_input([0.1], [1]))
    assert d.selected == 0 and not d.all_bad
    gate.observe_truth("block_left")
    d = gate.step(gate_input([0.1], [1]))
    assert d.all_bad
    gate.add_module()
    d = gate.step(gate_input([0.1, 0.1], [1, 1]))
    assert d.selected == 1 and not d.all_bad
    gate.observe_truth(None)
    with pytest.raises(ValueError, match="opponent policy"):
        gate.step(gate_input([0.1, 0.1], [1, 1]))


@pytest.mark.parametrize("gate_cls", ["bayes", "rlcd"])
def test_other_gates_pass_the_kit(gate_cls):
    from modlearn.gates import BayesGate, RLCDGate

    cls = {"bayes": BayesGate, "rlcd": RLCDGate}[gate_cls]
    check_gate(lambda: cls(cls.Config(**({"min_trials": 0} if gate_cls == "bayes" else {}))))


def test_bayes_gate_prefers_the_better_module():
    from modlearn.gates import BayesGate

    gate = BayesGate()
    gate.add_module()
    gate.add_module()
    gate.begin_trial()
    for _ in range(10):  # module 0 knows these pairs and predicts them better than a module that does not
        d = gate.step(gate_input(np.array([0.6, 1e-5]), np.array([9, 0])))
    assert d.selected == 0 and not d.all_bad
    for _ in range(20):
        d = gate.step(gate_input(np.array([0.01, 0.7]), np.array([9, 9])))
    assert d.selected == 1 and not d.all_bad
