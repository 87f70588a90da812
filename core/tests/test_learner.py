"""The learner's own behaviour (modlearn.learner.ModularAgent): what it gives the gate per step,
the opening, trial-level assignment, doubtful trials held back, the hand-over to a new module,
freeze(), the rollout shared by training and evaluation, and the planner's state in checkpoints."""

import types

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
import pytest
import yaml
from conftest import TOY_CONFIG
from modlearn.config import validate_config
from modlearn.interfaces import GateDecision, GateInput, Outcome, Transition
from modlearn.learner import ModularAgent, derive_seed
from modlearn.training import rollout, run_length, run_trial
from toys import ToyEnv


def test_learner_gives_the_gate_each_module_s_probability_of_no_change(toy_registry):
    seen = []
    cfg = _toy_cfg(toy_registry)
    agent = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
    step = agent.gate.step
    agent.gate.step = lambda obs: seen.append(obs) or step(obs)
    agent.begin_trial(0)
    agent.observe(2, 0, 2, 0.0, False)
    agent.observe(2, 0, 2, 0.0, False)
    agent.observe(2, 0, 3, 0.0, False)
    agent.end_trial()
    agent.begin_trial(1)
    agent.observe(2, 0, 4, 0.0, False)
    p = agent.modules[0].predictor
    expected = p.transition_prob(np.array([2]), np.array([0]), np.array([2]), np.array([False]))[0]
    assert expected > 0 and seen[-1].stay_prob == pytest.approx([expected])
    assert seen[0].stay_prob.shape == (1,)


def _toy_cfg(registry, **agent):
    data = yaml.safe_load(TOY_CONFIG)
    data["agent"].update(agent)
    return validate_config(data, registry)


def test_each_predictor_is_built_with_the_environment_s_state_shape(toy_registry, monkeypatch):
    seen = []
    build = toy_registry.build
    monkeypatch.setattr(toy_registry, "build", lambda c, slot, **ctx: seen.append((slot, ctx)) or build(c, slot, **ctx))
    cfg = _toy_cfg(toy_registry)
    ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0, state_shape=(2, 3)).add_module()
    ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)  # no shape given: one component
    assert [ctx["state_shape"] for slot, ctx in seen if slot == "predictor"] == [(2, 3), (2, 3), (6,)]
    assert not any("state_shape" in ctx for slot, ctx in seen if slot != "predictor")  # planners, gates: as before
    assert ToyEnv().state_shape == (5,)  # the contract's default, which training passes on


def test_trial_assignment_gives_the_whole_trial_to_the_final_module(toy_registry):
    cfg = _toy_cfg(toy_registry, assign_experience="trial", gate={"kind": "bayes", "min_trials": 0})
    agent = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
    agent.add_module()
    agent.feed_left = agent.feed_trials_left = 0
    agent.begin_trial(0)
    agent.modules[0].pending.append(Transition(0, 1, 1, 0.0, False))
    agent.modules[1].pending.append(Transition(1, 1, 2, 0.0, False))
    agent.gate.selected = 1
    assert agent.end_trial() == [1]
    assert agent.modules[1].predictor.n_transitions == 2 and agent.modules[0].predictor.n_transitions == 0


def test_opening_holds_its_action_until_the_state_changes(toy_registry):
    cfg = _toy_cfg(toy_registry, opening={"action": 0, "max_steps": 3})
    agent = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
    agent.modules[0].planner.config.__dict__["epsilon"] = 0.0
    agent.modules[0].planner.q[2] = [0.0, 1.0]
    agent.begin_trial(0)
    assert agent.act(2) == 0
    agent.observe(2, 0, 2, 0.0, False)  # nothing moved: still looking
    assert agent.act(2) == 0
    res = agent.observe(2, 0, 3, 0.0, False)  # the world changed: the gate has seen it, the module acts
    assert res.selected == 0 and [p[:3] for p in agent.modules[0].pending] == [(2, 0, 2), (2, 0, 3)]
    assert agent.act(2) == 1
    agent.begin_trial(1)
    for _ in range(3):  # at most max_steps
        assert agent.act(2) == 0
        agent.observe(2, 0, 2, 0.0, False)
    assert agent.act(2) == 1


def _count_behaviour_changes(agent, monkeypatch):
    """Per module built from now on, how often its planner heard that the behaviour changed."""
    calls: list[int] = []
    build = agent._build_module

    def counting(i):
        m = build(i)
        calls.append(0)
        monkeypatch.setattr(m.planner, "behaviour_changed", lambda: calls.__setitem__(i, calls[i] + 1))
        return m

    monkeypatch.setattr(agent, "_build_module", counting)
    return calls


def test_the_planners_hear_that_the_behaviour_changed_when_the_opening_starts(toy_registry, monkeypatch):
    cfg = _toy_cfg(toy_registry, opening={"action": 0, "min_modules": 2}, max_modules=4)
    agent = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
    first = agent.modules[0]
    told = []
    monkeypatch.setattr(first.planner, "behaviour_changed", lambda: told.append(len(agent.modules)))
    replanned = []
    monkeypatch.setattr(first, "replan", lambda: replanned.append(len(agent.modules)))
    calls = _count_behaviour_changes(agent, monkeypatch)
    agent.add_module()  # the second module: trials begin with the opening from now on
    assert told == [2] and replanned == [2] and calls == [0]  # the old module, not the new one
    agent.add_module()  # a third: the opening was already there
    agent.add_module()
    assert told == [2] and calls == [0, 0, 0]


def test_without_an_opening_the_behaviour_does_not_change(toy_registry, monkeypatch):
    cfg = _toy_cfg(toy_registry, max_modules=3)
    agent = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
    told = []
    monkeypatch.setattr(agent.modules[0].planner, "behaviour_changed", lambda: told.append(1))
    agent.add_module()
    agent.add_module()
    assert told == []


def test_a_module_re_plans_on_its_model_as_it_is(toy_registry):
    cfg = _toy_cfg(toy_registry)
    agent = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
    m = agent.modules[0]
    m.pending.append(Transition(2, 1, 5, 1.0, True))
    m.flush()
    q = m.planner.q_values(2)
    m.planner.q[:] = 0.0
    m.pending.append(Transition(2, 0, 5, -1.0, True))  # pending: not in the model yet
    m.replan()
    np.testing.assert_array_equal(m.planner.q_values(2), q)
    assert m.seconds["plan"] > 0 and m.pending


def test_opening_action_outside_the_action_space_is_a_clear_error(toy_registry):
    cfg = _toy_cfg(toy_registry, opening={"action": 5})
    with pytest.raises(ValueError, match=r"agent.opening.action: 5 .*range\(2\)"):
        ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)


def test_doubtful_trials_are_held_back_until_a_trial_decides(toy_registry, tmp_path):
    cfg = _toy_cfg(toy_registry, new_module={"feed_steps": 0, "feed_trials": 0, "hold_doubtful": 2})
    agent = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
    model = agent.modules[0].predictor
    doubt = [True]
    agent.gate.in_doubt = lambda: np.array(doubt)

    def trial(t, s):
        agent.begin_trial(t)
        agent.observe(s, 1, s + 1, 0.0, False)
        return agent.end_trial()

    assert trial(0, 0) == [] and model.n_transitions == 0  # in doubt: held
    assert trial(1, 1) == [] and model.n_transitions == 0  # two held
    assert trial(2, 2) == [0] and model.n_transitions == 1  # beyond two: the oldest goes in
    agent.save(tmp_path)
    again = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
    again.load(tmp_path)
    assert again.modules[0].held == agent.modules[0].held == [[(1, 1, 2, 0.0, False)], [(2, 1, 3, 0.0, False)]]
    doubt[0] = False
    assert trial(3, 3) == [0] and model.n_transitions == 4  # a trial that looks right lets them in
    assert agent.modules[0].held == []


@pytest.mark.parametrize("changes", [{"new_module": {"enabled": False, "hold_doubtful": 2}},
                                     {"max_modules": 1, "new_module": {"hold_doubtful": 2}}])  # fmt: skip
def test_nothing_is_held_when_no_module_can_be_added(toy_registry, changes):
    agent = ModularAgent(_toy_cfg(toy_registry, **changes).agent, toy_registry, n_states=6, n_actions=2, seed=0)
    agent.gate.in_doubt = lambda: np.array([True])
    agent.begin_trial(0)
    agent.observe(0, 1, 1, 0.0, False)
    assert agent.end_trial() == [0] and agent.modules[0].held == []


def test_held_trials_go_to_the_module_that_is_added(toy_registry):
    cfg = _toy_cfg(toy_registry, new_module={"feed_steps": 0, "feed_trials": 0, "hold_doubtful": 1})
    agent = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
    agent.gate.in_doubt = lambda: np.array([True])
    agent.begin_trial(0)
    agent.observe(0, 1, 1, 0.0, False)
    agent.end_trial()
    agent.begin_trial(1)
    agent.gate.step = lambda obs: GateDecision(0, True, None)
    res = agent.observe(1, 0, 0, 0.0, False)
    assert res.added_module and agent.n_modules == 2
    agent.end_trial()
    assert agent.modules[0].predictor.n_transitions == 0
    assert agent.modules[1].predictor.n_transitions == 2  # the held trial and the alarming step


def test_the_gate_gets_every_field_of_the_step_input_one_entry_per_module(toy_registry):
    agent = ModularAgent(_toy_cfg(toy_registry).agent, toy_registry, n_states=6, n_actions=2, seed=0)
    agent.add_module()
    seen = []
    step = agent.gate.step
    agent.gate.step = lambda obs: seen.append(obs) or step(obs)
    agent.begin_trial(0)
    agent.observe(1, 1, 2, 0.5, True)
    (obs,) = seen
    assert isinstance(obs, GateInput) and obs.transition == Transition(1, 1, 2, 0.5, True)
    for name in ("prob", "visits", "novelty", "stay_prob"):
        assert getattr(obs, name).shape == (2,), name
    assert np.all(obs.novelty == 1.0) and np.all(obs.visits == 0)  # nothing seen yet
    assert agent.modules[agent.active].pending == [Transition(1, 1, 2, 0.5, True)]  # stored as a named transition


def test_the_hand_over_window_is_the_learner_s_own_setting(toy_registry):
    """When a module is added, the last ``new_module.window`` transitions go to it, whatever the gate."""
    for window in (1, 3):
        cfg = _toy_cfg(toy_registry, new_module={"feed_steps": 0, "feed_trials": 0, "window": window},
                       gate={"kind": "oracle"})  # fmt: skip
        agent = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
        agent.begin_trial(0, "push")
        for s in range(4):
            agent.observe(s, 1, s + 1, 0.0, False)
        agent.gate.step = lambda obs: GateDecision(0, True, np.zeros(1))
        agent.observe(4, 1, 5, 0.0, False)  # every module is bad: a module is added
        assert agent.n_modules == 2
        assert len(agent.modules[1].pending) == window + 1  # the window's last steps and the alarming one
        assert len(agent.modules[0].pending) == 4 - window


def test_freeze_stops_learning_and_feeding(toy_registry):
    agent = ModularAgent(_toy_cfg(toy_registry).agent, toy_registry, n_states=6, n_actions=2, seed=0)
    agent.feed_left = 7
    agent.freeze()
    agent.begin_trial(0)
    agent.observe(0, 1, 1, 0.0, False)
    assert agent.end_trial() == [] and agent.modules[0].predictor.n_transitions == 0 and agent.feed_left == 0


def test_run_trial_is_the_rollout_plus_the_trial_s_end(toy_registry):
    cfg = _toy_cfg(toy_registry)
    agents = [ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=cfg.seed) for _ in range(2)]
    envs = [ToyEnv(ToyEnv.Config(length=6)) for _ in range(2)]
    rec = run_trial(envs[0], agents[0], 0, "push", cfg.seed, max_steps=4)
    ep = rollout(envs[1], agents[1], 0, "push", derive_seed(cfg.seed, 0, 5), max_steps=4)
    assert ep.steps <= 4 and len(ep.selected) == ep.steps
    assert (rec["steps"], rec["selected"], rec["outcome"], rec["reward"]) == (
        ep.steps, run_length(ep.selected), ep.detail, round(ep.reward, 6))
    assert agents[1].end_trial() == rec["updated_modules"]


def test_rollout_reports_each_step_once_and_acts_as_without_it(toy_registry):
    cfg = _toy_cfg(toy_registry)
    agents = [ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=cfg.seed) for _ in range(2)]
    envs = [ToyEnv(ToyEnv.Config(length=6)) for _ in range(2)]
    steps = []
    plain = rollout(envs[0], agents[0], 0, "push", 7, max_steps=5)
    seen = rollout(envs[1], agents[1], 0, "push", 7, max_steps=5, on_step=steps.append)
    assert (seen.steps, seen.selected, seen.detail, seen.reward) == (plain.steps, plain.selected, plain.detail,
                                                                     plain.reward)  # fmt: skip
    assert len(steps) == seen.steps and [s.ended for s in steps] == [False] * (seen.steps - 1) + [True]
    assert [s.result.selected for s in steps] == seen.selected
    assert all(0 <= s.action < 2 and "outcome" in s.info for s in steps)


def _trained_toy_agent(registry):
    cfg = _toy_cfg(registry)
    agent = ModularAgent(cfg.agent, registry, n_states=6, n_actions=2, seed=0)
    agent.begin_trial(0)
    for s in range(5):
        agent.observe(s, 1, s + 1, 1.0 if s == 4 else 0.0, s == 4)
    agent.end_trial()
    return cfg, agent


class PushAgent:
    """Always pushes (action 1); learns nothing."""

    def begin_trial(self, trial, opponent=None):
        pass

    def act(self, state, *, explore=True):
        return 1

    def observe(self, state, action, next_state, reward, terminal):
        return types.SimpleNamespace(selected=0, added_module=False, signal=np.zeros(1))


class NamedEnds(ToyEnv):
    """The toy corridor naming its own ends in ``info["outcome_detail"]``."""

    def step(self, action):
        state, reward, terminated, truncated, info = super().step(action)
        info["outcome_detail"] = "goal" if terminated else "out_of_time" if truncated else "running"
        return state, reward, terminated, truncated, info


@pytest.mark.parametrize(("env", "max_steps", "outcome", "detail"), [
    (NamedEnds(ToyEnv.Config(length=2, max_steps=50)), None, Outcome.SUCCESS, "goal"),
    (NamedEnds(ToyEnv.Config(length=6, max_steps=1)), None, Outcome.TIMEOUT, "out_of_time"),
    (NamedEnds(ToyEnv.Config(length=6, max_steps=50)), 1, Outcome.TIMEOUT, "timeout"),  # cut short by the rollout
    (ToyEnv(ToyEnv.Config(length=2, max_steps=50)), None, Outcome.SUCCESS, "success"),  # no detail: the name
    (ToyEnv(ToyEnv.Config(length=6, max_steps=1)), None, Outcome.TIMEOUT, "timeout"),
])  # fmt: skip
def test_an_episode_names_the_environment_s_detail_else_the_generic_outcome(env, max_steps, outcome, detail):
    ep = rollout(env, PushAgent(), 0, "push", 0, max_steps=max_steps)
    assert (ep.outcome, ep.detail) == (outcome, detail)


def test_a_planner_without_state_has_no_file_and_is_re_planned_on_load(toy_registry, tmp_path):
    cfg, agent = _trained_toy_agent(toy_registry)  # toy_vi keeps no state: state_dict() is None
    agent.save(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["agent.json", "module0.predictor"]
    again = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
    again.load(tmp_path)
    for s in range(6):
        assert again.modules[0].planner.q_values(s) == pytest.approx(agent.modules[0].planner.q_values(s), abs=1e-8)
    assert again.modules[0].planner.q_values(3)[1] > 0  # re-planned from the loaded predictor
    again.modules[0].planner.load_state_dict({})  # the default accepts the empty state only
    with pytest.raises(ValueError, match=r"arrays \['q'\]: this planner keeps no state"):
        again.modules[0].planner.load_state_dict({"q": np.zeros(2)})


def test_the_learner_keeps_a_planner_state_in_one_file_and_restores_it(toy_registry, tmp_path, monkeypatch):
    from modlearn.io import read_arrays
    from modlearn.learner import PLANNER_FILE_FORMAT, PLANNER_FILE_VERSION
    from toys import ToyPlanner

    def load_state_dict(self, state):
        self.q = state["q"].copy()  # a plugin planner that does not check: a KeyError on a bad state

    monkeypatch.setattr(ToyPlanner, "state_dict", lambda self: {"q": self.q.copy()})
    monkeypatch.setattr(ToyPlanner, "load_state_dict", load_state_dict)
    cfg, agent = _trained_toy_agent(toy_registry)
    agent.modules[0].planner.q[5] = [7.0, 8.0]  # not what a re-plan would give
    agent.save(tmp_path)
    meta, state = read_arrays(tmp_path / "module0.planner", PLANNER_FILE_FORMAT, PLANNER_FILE_VERSION)
    assert meta == {"kind": "toy_vi", "n_states": 6, "n_actions": 2}
    assert state["q"].tolist() == agent.modules[0].planner.q.tolist()
    monkeypatch.setattr(ToyPlanner, "plan", lambda self, model: pytest.fail("a kept state is not re-planned"))
    again = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
    again.load(tmp_path)
    assert again.modules[0].planner.q.tolist() == agent.modules[0].planner.q.tolist()
    monkeypatch.setattr(ToyPlanner, "state_dict", lambda self: {"values": self.q.copy()})  # what load cannot read
    bad = tmp_path / "bad"
    bad.mkdir()
    agent.save(bad)
    fresh = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
    with pytest.raises(ValueError, match=r"module0.planner: the planner cannot restore this state \(KeyError: 'q'\)"):
        fresh.load(bad)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.integers(0, 2**32), st.integers(0, 2**130)), max_size=12))
def test_derive_seed_is_numpy_s_seed_sequence_word_for_word(parts):
    """derive_seed computes SeedSequence's hash in Python integers: the seed numpy would give."""
    want = int(np.random.SeedSequence(parts).generate_state(2, np.uint64)[0] >> np.uint64(1))
    assert derive_seed(*parts) == want


def test_derive_seed_refuses_a_negative_part():
    with pytest.raises(ValueError, match="derive_seed: -1 is negative"):
        derive_seed(3, -1)
