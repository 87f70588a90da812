"""The built-in gates' evidence: module likelihoods, the fit test, trial outcomes, the paper's
literal test, the oracles, checkpoints, and exact resumes with the agent's options."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
import pytest
import yaml
from conftest import TOY_CONFIG
from modlearn.config import validate_config
from modlearn.gates import BayesGate, FitConfig, FitGate, OracleGate, OracleStepGate, PaperGate, TrialFit, module_likelihood
from modlearn.interfaces import Transition
from modlearn.testing import gate_input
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
    gate.selected = 0
    # module 0 predicted this transition of a pair it saw 200 times with unseen mass 0.005; module 1
    # never saw the pair
    d = gate.step(gate_input([1e-6, 1e-5], [200, 0], novelty=[0.005, 1.0]))
    assert d.selected == 1
    w = gate.weights()
    assert w.shape == (2,) and np.all(w >= 0) and w.sum() == pytest.approx(1.0) and w[1] > 0.99


def test_bayes_gate_learns_that_the_situation_persists_between_trials():
    gate = BayesGate(BayesGate.Config(persistence_rate=0.5))
    for _ in range(2):
        gate.add_module()
    obs = gate_input([0.01, 0.9], [50, 50], novelty=[0.02, 0.02])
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
        end = Transition(0, 0, 1, final_reward, True)
        return fit.llr(gate_input([0.5], [10], transition=end, novelty=[0.05]))[0]

    failed, passed = trial(0.0), None
    fit.end_trial(learn=False)
    passed = trial(1.0)
    known_only = fit.llr(gate_input([0.5], [10], novelty=[0.05]))[0]
    assert failed - known_only == pytest.approx(np.log((1 - 0.475) / (1 - 0.95)))
    assert passed - known_only == pytest.approx(np.log(0.5))


def test_fit_gate_fires_on_surprises_at_well_known_pairs_not_at_noisy_ones():
    def trials_until_alarm(novelty, n_trials=6):
        gate = FitGate(FitGate.Config(min_trials=0, learn_below=0.0))
        gate.add_module()
        for t in range(n_trials):
            gate.begin_trial()
            for k in range(30):
                d = gate.step(gate_input([1e-6], [80], novelty=[novelty], transition=Transition(k, 0, k + 1, 0.0, False)))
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
        obs = gate_input([0.76, 0.64], [1000, 100], transition=Transition(5, 13, 5, 0.0, False), stay_prob=[0.76, 0.64])
        chosen.append(gate.step(obs).selected)
    reveal = gate_input([0.0, 0.35], [1000, 100], transition=Transition(5, 13, 6, 0.0, False), stay_prob=[0.76, 0.64])
    d = gate.step(reveal)
    return chosen + [d.selected], d.signal


def test_fit_gate_scores_changes_of_state_not_the_self_loops_of_a_held_action():
    counted = FitGate(FitGate.Config(state_changes=False))
    changes = FitGate(FitGate.Config(state_changes=True))
    for gate in (counted, changes):
        for _ in range(2):
            gate.add_module()
    sel, signal = _opening_then_reveal(counted)
    assert sel == [0, 0, 0, 0]  # 3 x 0.76 + 0 against 3 x 0.64 + 0.35: the sharper counts win
    assert signal == pytest.approx([3 * 0.76, 3 * 0.64 + 0.35])
    sel, signal = _opening_then_reveal(changes)
    assert sel == [0, 0, 0, 1]  # no evidence until the state changes, then 0.35 / (1 - 0.64) for module 1
    assert signal == pytest.approx([0.0, 0.35 / 0.36])


def test_paper_gate_is_section_3_3_and_3_4_as_written():
    """log g_i = lambda sum_t p_i^t over the last T steps (self-loops too); a module is added when
    every module's mean p over the window's known steps is below the threshold."""
    gate = PaperGate(PaperGate.Config(window=3, lam=2.0, min_trials=0, min_evidence=2, signal_threshold=0.1))
    for _ in range(2):
        gate.add_module()
    gate.begin_trial()
    seq = [(0.5, 0.1), (0.2, 0.3), (0.1, 0.4), (0.0, 0.9)]
    for k, p in enumerate(seq):
        d = gate.step(gate_input(p, [9, 9], transition=Transition(k, 0, k, 0.0, False), stay_prob=[0.9, 0.9]))
    assert d.signal == pytest.approx([2.0 * 0.3, 2.0 * 1.6]) and d.selected == 1 and not d.all_bad
    bad = [gate.step(gate_input([0.05, 0.02], [9, 9])).all_bad for _ in range(3)]
    assert bad == [False, False, True]  # the window's mean falls below 0.1 for both at the third step
    young = PaperGate(PaperGate.Config(min_trials=1))  # a module never selected in a trial is not judged
    young.add_module()
    young.begin_trial()
    assert not any(young.step(gate_input([0.01], [9])).all_bad for _ in range(10))
    young.begin_trial()  # now it has been selected in one trial
    assert any(young.step(gate_input([0.01], [9])).all_bad for _ in range(10))


def test_oracles_read_the_truth_from_observe_truth_only():
    before, at_step = OracleGate(), OracleStepGate()
    for gate in (before, at_step):
        gate.add_module()
        gate.add_module()
        for policy in ("a", "b"):
            gate.begin_trial()
            gate.observe_truth(policy)
            gate.step(gate_input([0.5, 0.5], [1, 1]))
        gate.begin_trial()
        gate.observe_truth("a")
    assert before.current() == 0  # from the trial's first action on
    assert at_step.current() == 1  # still the last trial's module ...
    assert at_step.step(gate_input([0.5, 0.5], [1, 1])).selected == 0  # ... until the first transition


def _toy_cfg(registry, **agent):
    data = yaml.safe_load(TOY_CONFIG)
    data["agent"].update(agent)
    return validate_config(data, registry)


@pytest.mark.parametrize("agent_changes", [{"assign_experience": "trial"}, {"opening": {"action": 0}}])


def test_bayes_runs_with_the_agent_options_resume_exactly(toy_registry, tmp_path, agent_changes):
    cfg = _toy_cfg(toy_registry, gate={"kind": "bayes", "min_trials": 5}, **agent_changes)
    whole = read_metrics(train(cfg, run_dir=tmp_path / "whole").directory)
    train(cfg, run_dir=tmp_path / "split", stop_after=33)
    train(cfg, run_dir=tmp_path / "split", resume=True)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "seconds"} for r in rs]  # noqa: E731
    assert strip(read_metrics(tmp_path / "split")) == strip(whole)


@pytest.mark.parametrize("make", [lambda: FitGate(FitGate.Config(min_trials=0)), lambda: BayesGate()])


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
            gate.step(gate_input(p * (trial == 2), v, novelty=rng.uniform(0, 0.3, 2),
                                 transition=Transition(step, 1, step + 1, float(step == 11), step == 11),
                                 stay_prob=rng.uniform(0, 0.5, 2)))  # fmt: skip
    saved = json.loads(json.dumps(gate.state_dict()))  # through JSON, as agent.json stores it
    twin = make()
    twin.load_state_dict(saved)
    assert json.loads(json.dumps(twin.state_dict())) == saved
    for g in (gate, twin):
        g.begin_trial()
    assert json.loads(json.dumps(twin.state_dict())) == json.loads(json.dumps(gate.state_dict()))
    assert gate._fit.trials_selected == twin._fit.trials_selected and sum(gate._fit.trials_selected) == 3


def _llr_as_written(fit, tr, probs, visits, unseen):
    """TrialFit's step LLR computed from its norms at every step, as it was before its terms were
    kept between steps (the reference for the fast path)."""
    c = fit.c
    known = [v >= c.min_visits for v in visits]
    novel = [k and p * (v + 1) < 0.5 for k, p, v in zip(known, probs, visits, strict=True)]
    recounted = False
    if any(novel):
        t = (int(tr.state), int(tr.action), int(tr.next_state))
        recounted = t in fit._novel_seen
        fit._novel_seen.add(t)
    out = [0.0] * len(probs)
    for i, (is_known, is_novel, mass) in enumerate(zip(known, novel, unseen, strict=True)):
        if recounted and is_novel:
            continue
        cov = min(max(fit.coverage[i], 0.05), 0.98)
        nov = min(max(max(min(max(fit.novelty[i], 0.02), 0.6), mass), 0.02), 0.6)
        cov_w, nov_w = cov * (1 - c.coverage_drop), min(nov + c.novelty_rise, 0.95)
        fit._counts[i][0] += 1
        if not is_known:
            out[i] = math.log((1 - cov_w) / (1 - cov))
            continue
        fit._counts[i][1] += 1
        if is_novel:
            fit._counts[i][2] += 1
            out[i] = math.log(cov_w * nov_w / (cov * nov))
            fit._known_llr[i] += math.log(nov_w / nov)
        else:
            out[i] = math.log(cov_w * (1 - nov_w) / (cov * (1 - nov)))
            fit._known_llr[i] += math.log((1 - nov_w) / (1 - nov))
    if tr.terminal and any(fit._steps_selected):
        fit._final = r = min(max(float(tr.reward), 0.0), 1.0)
        i = fit._most_selected()
        rho = min(max(fit.outcome[i], 0.02), 0.98)
        rho_w = rho * (1 - c.outcome_drop)
        end = r * math.log(rho_w / rho) + (1 - r) * math.log((1 - rho_w) / (1 - rho))
        out[i] += end
        fit._outcome_llr[i] = end
    fit.total = [a + b for a, b in zip(fit.total, out, strict=True)]
    return out


@settings(max_examples=80, deadline=None)
@given(trials=st.lists(st.lists(st.tuples(
    st.tuples(st.integers(0, 3), st.integers(0, 1), st.integers(0, 3), st.sampled_from([0.0, 1.0, 0.4]), st.booleans()),
    st.lists(st.tuples(st.floats(1e-6, 1.0), st.sampled_from([0.0, 1.0, 2.0, 5.0, 40.0]), st.floats(0.0, 1.0)),
             min_size=3, max_size=3), st.integers(0, 2)), min_size=1, max_size=15), min_size=1, max_size=6))  # fmt: skip
def test_trial_fit_s_kept_terms_give_the_llr_as_written(trials):
    """The LLR terms that TrialFit keeps while a module's norms stay the same give, step by step
    and across trials that change the norms, exactly the LLR computed from the norms each step."""
    fast, ref = TrialFit(FitConfig(min_trials=0)), TrialFit(FitConfig(min_trials=0))
    for fit in (fast, ref):
        for _ in range(3):
            fit.add_module()
    for steps in trials:
        for tr, per_module, selected in steps:
            probs, visits, unseen = (list(col) for col in zip(*per_module, strict=True))
            tr = Transition(*tr)
            for fit in (fast, ref):
                fit.note_selected(selected)
            assert fast.step_llr(tr, probs, visits, unseen) == _llr_as_written(ref, tr, probs, visits, unseen)
            assert fast.state_dict() == ref.state_dict()
        for fit in (fast, ref):
            fit.end_trial(learn=True)  # the norms move: the kept terms must follow
        assert fast.state_dict() == ref.state_dict()


@settings(max_examples=100, deadline=None)
@given(ops=st.lists(st.one_of(st.just("clear"), st.lists(st.floats(0.0, 1.0), min_size=2, max_size=2)), max_size=30),
       lam=st.sampled_from([1.0, 0.5, 3.0]))  # fmt: skip
def test_the_window_s_kept_log_g_is_the_sum_of_its_steps(ops, lam):
    """log g_i = lambda sum_t p_i^t of the window's steps added oldest first, whether or not the
    window changed since the last call (section 3.3)."""
    from modlearn.gates.paper import SignalWindow

    window = SignalWindow(4)
    kept: list[list[float]] = []
    for op in ops:
        if op == "clear":
            window.clear()
            kept.clear()
        else:
            window.push(op, [True, False])
            kept = (kept + [op])[-4:]
        want = [0.0, 0.0]
        if kept:
            want = list(kept[0])
            for p in kept[1:]:
                want = [a + b for a, b in zip(want, p, strict=True)]
            want = [lam * x for x in want]
        assert window.log_g(lam, 2) == want
        assert window.log_g(lam, 2) == want  # again, from what it kept


@settings(max_examples=80, deadline=None)
@given(trials=st.lists(st.lists(st.tuples(
    st.tuples(st.integers(0, 3), st.integers(0, 1), st.integers(0, 3), st.sampled_from([0.0, 1.0, 0.4]), st.booleans()),
    st.lists(st.tuples(st.floats(1e-6, 1.0), st.sampled_from([0.0, 1.0, 2.0, 5.0, 40.0]), st.floats(0.0, 1.0)),
             min_size=2, max_size=2), st.integers(0, 1)), min_size=1, max_size=15), min_size=1, max_size=6),
       min_trials=st.integers(0, 3), outcome_alarm=st.sampled_from([None, 0.5, 5.0]),
       threshold=st.sampled_from([0.0, 0.5, 3.0, 20.0]))  # fmt: skip
def test_trial_fit_s_one_pass_queries_are_its_lists(trials, min_trials, outcome_alarm, threshold):
    """shown_wrong() and all_wrong(), which the fit gate asks at every step, are what the list
    queries say: [LLR > threshold and condemned()] and all(mature()) and all(wrong())."""
    fit = TrialFit(FitConfig(min_trials=min_trials, min_known=2, outcome_alarm=outcome_alarm))
    for _ in range(2):
        fit.add_module()

    def check():
        assert fit.shown_wrong(threshold) == [e > threshold and k for e, k in zip(fit.total, fit.condemned())]
        assert fit.all_wrong(threshold) == (all(fit.mature()) and all(fit.wrong(threshold)))

    for steps in trials:
        for tr, per_module, selected in steps:
            probs, visits, unseen = (list(col) for col in zip(*per_module, strict=True))
            fit.note_selected(selected)
            fit.step_llr(Transition(*tr), probs, visits, unseen)
            check()
        fit.end_trial(learn=True)
        check()


@settings(max_examples=150, deadline=None)
@given(rows=st.lists(st.tuples(st.floats(0.0, 1.0) | st.sampled_from([0.0, -0.0, 1.0]),
                               st.floats(0.0, 1.0) | st.sampled_from([0.0, 1.0, 1.0 - 1e-13])),
                     min_size=2, max_size=2))  # fmt: skip
def test_the_fit_gate_s_change_probability_is_the_clipped_ratio(rows):
    """With state_changes a change s -> s' enters the window as min(max(p / max(1 - stay, 1e-12), 0), 1)
    (FitGate.step writes the clip as comparisons), sign of zero included."""
    gate = FitGate(FitGate.Config(state_changes=True))
    gate.add_module()
    gate.add_module()
    p, stay = (list(col) for col in zip(*rows, strict=True))
    gate.step(gate_input(p, [9, 9], transition=Transition(1, 0, 2, 0.0, False), stay_prob=stay))
    want = [min(max(pi / max(1.0 - si, 1e-12), 0.0), 1.0) for pi, si in rows]
    got = gate._window.steps[-1][0]
    assert [repr(x) for x in got] == [repr(x) for x in want]
