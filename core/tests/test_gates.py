"""The built-in gates' evidence: module likelihoods, the fit test, trial outcomes, and the agent's
mixture acting, trial-level assignment and the opening."""

import numpy as np
import pytest
import yaml
from conftest import TOY_CONFIG
from modlearn.config import validate_config
from modlearn.gates import BayesGate, FitConfig, PaperGate, TrialFit, module_likelihood
from modlearn.interfaces import GateDecision, GateInput
from modlearn.learner import ModularAgent
from modlearn.training import read_metrics, train


def test_module_likelihood_is_neutral_on_unknown_pairs_and_costs_the_unseen_mass_on_surprises():
    u = 0.005
    p = module_likelihood(np.array([0.0, 0.0, 0.9]), np.array([0, 99, 99]), np.array([0.3, 0.02, 0.02]), u)
    assert p[0] == u  # never saw (s, a): like a fresh module
    assert p[1] == pytest.approx(0.02 * u)  # saw it 99 times, never this outcome: pays its unseen mass
    assert p[2] == pytest.approx(0.98 * 0.9 + 0.02 * u)
    # with few visits the pseudo-count bounds the unseen mass from below
    assert module_likelihood(np.array([0.0]), np.array([1]), np.array([0.01]), u)[0] == pytest.approx(0.5 * u)


def test_bayes_gate_leaves_a_module_contradicted_where_it_knows_well():
    gate = BayesGate()
    for _ in range(2):
        gate.add_module()
    gate.begin_trial()
    assert gate.current() in (0, 1)
    gate._selected = 0
    # module 0 predicted this transition of a pair it saw 200 times with unseen mass 0.005; module 1
    # never saw the pair
    d = gate.step(GateInput(prob=np.array([1e-6, 1e-5]), visits=np.array([200, 0]), novelty=np.array([0.005, 1.0])))
    assert d.selected == 1
    w = gate.weights()
    assert w.shape == (2,) and np.all(w >= 0) and w.sum() == pytest.approx(1.0) and w[1] > 0.99


def test_bayes_gate_learns_that_the_situation_persists_between_trials():
    gate = BayesGate(BayesGate.Config(persistence_rate=0.5))
    for _ in range(2):
        gate.add_module()
    obs = GateInput(prob=np.array([0.01, 0.9]), visits=np.array([50, 50]), novelty=np.array([0.02, 0.02]))
    for _ in range(6):  # module 1 wins every trial
        gate.begin_trial()
        for _ in range(5):
            gate.step(obs)
    gate.begin_trial()
    assert gate._persist > 0.9
    assert gate.current() == 1 and gate.weights()[1] > 0.9  # before the trial's first transition


def test_trial_outcome_counts_against_a_module_whose_trials_used_to_end_well():
    fit = TrialFit(FitConfig())
    fit.add_module()
    fit.outcome[0] = 0.95

    def trial(final_reward):
        fit.note_selected(0)
        return fit.llr(GateInput(prob=np.array([0.5]), visits=np.array([10]), reward=final_reward, terminal=True))[0]

    failed, passed = trial(0.0), None
    fit.end_trial(learn=False)
    passed = trial(1.0)
    known_only = fit.llr(GateInput(prob=np.array([0.5]), visits=np.array([10])))[0]
    assert failed - known_only == pytest.approx(np.log((1 - 0.475) / (1 - 0.95)))
    assert passed - known_only == pytest.approx(np.log(0.5))


def test_fit_evidence_of_consecutive_wrong_trials_adds_up_with_run_trials():
    def run(run_trials):
        fit = TrialFit(FitConfig(min_trials=0, learn_below=0.0, run_trials=run_trials))
        fit.add_module()
        surprise = GateInput(prob=np.array([1e-6]), visits=np.array([100]), novelty=np.array([0.01]))
        for _ in range(3):  # three short trials, each surprised at pairs it knows well
            for _ in range(6):
                fit.note_selected(0)
                fit.llr(surprise)
            per_trial = float(fit.total[0])
            fit.end_trial(learn=True)
        return fit, per_trial

    alone, per_trial = run(1)
    assert per_trial > 0 and alone.evidence()[0] == 0.0
    three, _ = run(3)
    assert three.cusum[0] == pytest.approx(2 * per_trial)  # the two trials before the current one


def test_paper_gate_fit_test_fires_on_surprises_at_well_known_pairs_not_at_noisy_ones():
    def trials_until_alarm(novelty, n_trials=6):
        gate = PaperGate(PaperGate.Config(min_trials=0, learn_below=0.0))
        gate.add_module()
        for t in range(n_trials):
            gate.begin_trial()
            for _ in range(30):
                d = gate.step(GateInput(prob=np.array([1e-6]), visits=np.array([80]), novelty=np.array([novelty])))
                if d.all_bad:
                    return t
        return None

    assert trials_until_alarm(0.01) == 1  # the second trial that leans wrong
    assert trials_until_alarm(0.6) is None  # surprises are this pair's normal


def _opening_then_reveal(gate):
    """Three held self-loops that module 0 predicts more sharply (it has more visits), then the
    change of state that only module 1 expects: the selected module after each step."""
    gate.begin_trial()
    chosen = []
    for _ in range(3):
        obs = GateInput(prob=np.array([0.76, 0.64]), visits=np.array([1000, 100]), transition=(5, 13, 5),
                        terminal=False, stay_prob=np.array([0.76, 0.64]))  # fmt: skip
        chosen.append(gate.step(obs).selected)
    reveal = GateInput(prob=np.array([0.0, 0.35]), visits=np.array([1000, 100]), transition=(5, 13, 6),
                       terminal=False, stay_prob=np.array([0.76, 0.64]))  # fmt: skip
    d = gate.step(reveal)
    return chosen + [d.selected], d.signal


def test_paper_gate_scores_changes_of_state_not_the_self_loops_of_a_held_action():
    counted = PaperGate(PaperGate.Config(state_changes=False))
    changes = PaperGate(PaperGate.Config(state_changes=True))
    for gate in (counted, changes):
        for _ in range(2):
            gate.add_module()
    sel, signal = _opening_then_reveal(counted)
    assert sel == [0, 0, 0, 0]  # 3 x 0.76 + 0 against 3 x 0.64 + 0.35: the sharper counts win
    assert signal == pytest.approx([3 * 0.76, 3 * 0.64 + 0.35])
    sel, signal = _opening_then_reveal(changes)
    assert sel == [0, 0, 0, 1]  # no evidence until the state changes, then 0.35 / (1 - 0.64) for module 1
    assert signal == pytest.approx([0.0, 0.35 / 0.36])


def test_paper_gate_without_stay_prob_scores_every_step():
    gate = PaperGate(PaperGate.Config(state_changes=True))
    gate.add_module()
    gate.begin_trial()
    d = gate.step(GateInput(prob=np.array([0.5]), visits=np.array([3]), transition=(1, 0, 1)))
    assert d.signal == pytest.approx([0.5])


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


def test_mixture_acting_maximises_the_belief_weighted_q(toy_registry):
    cfg = _toy_cfg(toy_registry, act="mixture", gate={"kind": "bayes", "min_trials": 0})
    agent = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
    agent.add_module()
    for m in agent.modules:
        m.planner.config.__dict__["epsilon"] = 0.0
    agent.modules[0].planner.q[3] = [1.0, 0.0]
    agent.modules[1].planner.q[3] = [0.0, 0.8]
    agent.gate._log_post = np.log(np.array([0.3, 0.7]))
    agent.active = 0
    assert agent.act(3) == 1  # 0.3 * 1.0 < 0.7 * 0.8
    agent.gate._log_post = np.log(np.array([0.6, 0.4]))
    assert agent.act(3) == 0


def test_trial_assignment_gives_the_whole_trial_to_the_final_module(toy_registry):
    cfg = _toy_cfg(toy_registry, assign_experience="trial", gate={"kind": "bayes", "min_trials": 0})
    agent = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
    agent.add_module()
    agent.feed_left = agent.feed_trials_left = 0
    agent.begin_trial(0)
    agent.modules[0].pending.append((0, 1, 1, 0.0, False))
    agent.modules[1].pending.append((1, 1, 2, 0.0, False))
    agent.gate._selected = 1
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


@pytest.mark.parametrize("agent_changes", [{"act": "mixture"}, {"assign_experience": "trial"}, {"opening": {"action": 0}}])
def test_bayes_runs_with_the_agent_options_resume_exactly(toy_registry, tmp_path, agent_changes):
    cfg = _toy_cfg(toy_registry, gate={"kind": "bayes", "min_trials": 5}, **agent_changes)
    whole = read_metrics(train(cfg, run_dir=tmp_path / "whole").directory)
    train(cfg, run_dir=tmp_path / "split", stop_after=33)
    train(cfg, run_dir=tmp_path / "split", resume=True)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "seconds"} for r in rs]  # noqa: E731
    assert strip(read_metrics(tmp_path / "split")) == strip(whole)


@pytest.mark.parametrize("make", [lambda: PaperGate(PaperGate.Config(min_trials=0)), lambda: BayesGate()])
def test_a_gate_restored_between_trials_closes_the_last_trial_like_the_original(make):
    """A checkpoint is written between trials, before the gate has closed the trial that ended (it
    does so when the next one begins): the restored gate must close it the same way."""
    import json

    gate = make()
    for _ in range(2):
        gate.add_module()
    rng = np.random.default_rng(0)
    for trial in range(3):
        gate.begin_trial()
        for step in range(12):
            p, v = rng.uniform(0, 1, 2), rng.integers(0, 30, 2)
            gate.step(GateInput(prob=p * (trial == 2), visits=v, novelty=rng.uniform(0, 0.3, 2),
                                transition=(step, 1, step + 1), terminal=step == 11, reward=float(step == 11),
                                stay_prob=rng.uniform(0, 0.5, 2)))  # fmt: skip
    saved = json.loads(json.dumps(gate.state_dict()))  # through JSON, as agent.json stores it
    twin = make()
    twin.load_state_dict(saved)
    assert json.loads(json.dumps(twin.state_dict())) == saved
    for g in (gate, twin):
        g.begin_trial()
    assert json.loads(json.dumps(twin.state_dict())) == json.loads(json.dumps(gate.state_dict()))
    assert gate._fit.trials_selected == twin._fit.trials_selected and sum(gate._fit.trials_selected) == 3
