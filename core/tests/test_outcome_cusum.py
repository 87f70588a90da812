"""The new-module test's outcome run (the trial-fit evidence's FitConfig.outcome_alarm): a CUSUM
over the trials' ends."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from modlearn.gates import FitConfig, FitGate, TrialFit
from modlearn.interfaces import Transition
from modlearn.testing import gate_input

RHO = 0.98


def end_llr(r: float, rho: float = RHO, drop: float = 0.5) -> float:
    """The outcome evidence of one trial's end, by hand (TrialFit's class doc)."""
    w = rho * (1 - drop)
    return r * np.log(w / rho) + (1 - r) * np.log((1 - w) / (1 - rho))


def short_trial(fit: TrialFit, final: float, steps: int = 6) -> None:
    """A trial of ``steps`` known, unsurprising steps (nothing for the per-step test) ending in ``final``
    (the baseline learns from trials of 5 steps or more)."""
    for k in range(steps):
        fit.note_selected(0)
        fit.llr(gate_input([0.9], [200], novelty=[0.01], transition=Transition(k, 0, k + 1, final, k == steps - 1)))


def mature_fit(**changes) -> TrialFit:
    fit = TrialFit(FitConfig(min_trials=0, **changes))
    fit.add_module()
    fit.outcome[0] = RHO
    return fit


def test_off_by_default_nothing_changes():
    fit = mature_fit()
    for _ in range(30):
        short_trial(fit, 0.0)
        assert not fit.outcome_wrong()[0] and not fit.wrong(20.0)[0]
        fit.end_trial(learn=True)
    assert fit.outcome_cusum[0] == 0.0
    assert fit.outcome[0] < 0.5  # the baseline learned the failures, as before


def test_a_run_of_failed_short_trials_makes_a_module_wrong_at_the_alarm():
    alarm = 20.0
    fit = mature_fit(outcome_alarm=alarm)
    needed = int(np.ceil(alarm / end_llr(0.0)))  # the baseline stays put while the run lasts
    for k in range(1, needed + 1):
        short_trial(fit, 0.0)
        # the per-step evidence of these trials says "right"; the ends alone decide
        assert fit.total[0] - fit._outcome_llr[0] < 0
        assert bool(fit.wrong(alarm)[0]) == (k == needed), k
        fit.end_trial(learn=True)
    assert fit.outcome_cusum[0] == pytest.approx(needed * end_llr(0.0))
    assert fit.outcome[0] == RHO  # failures during the run did not become the module's norm


def test_successes_pull_the_sum_back_and_it_never_goes_below_zero():
    fit = mature_fit(outcome_alarm=20.0)
    short_trial(fit, 0.0)
    fit.end_trial(learn=True)
    short_trial(fit, 1.0)
    fit.end_trial(learn=True)
    assert fit.outcome_cusum[0] == pytest.approx(end_llr(0.0) + end_llr(1.0))
    for _ in range(20):
        short_trial(fit, 1.0)
        fit.end_trial(learn=True)
    assert fit.outcome_cusum[0] == 0.0


def test_a_young_module_is_not_judged_and_an_added_module_spends_the_run():
    fit = TrialFit(FitConfig(min_trials=5, outcome_alarm=1.0))
    fit.add_module()
    fit.outcome[0] = RHO
    for _ in range(4):  # young (selected in fewer than min_trials): the trials teach its baseline, no run is summed
        short_trial(fit, 0.0)
        assert not fit.outcome_wrong()[0]
        fit.end_trial(learn=True)
    assert fit.outcome_cusum[0] == 0.0
    fit.outcome[0] = RHO
    short_trial(fit, 0.0)
    fit.end_trial(learn=True)
    assert fit.outcome_cusum[0] > 1.0
    fit.add_module()
    assert list(fit.outcome_cusum) == [0.0, 0.0]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.sampled_from([0.0, 0.3, 1.0]), min_size=1, max_size=30))
def test_the_sum_is_page_s_cusum_of_the_ends(finals):
    fit = mature_fit(outcome_alarm=1e9)
    expected = 0.0
    for r in finals:
        short_trial(fit, r)
        rho = float(np.clip(fit.outcome[0], 0.02, 0.98))
        expected = max(0.0, expected + end_llr(r, rho))
        before = fit.outcome[0]
        fit.end_trial(learn=True)
        assert fit.outcome_cusum[0] == pytest.approx(expected)
        if expected > 0.0:  # while the run lasts its ends do not become the module's norm
            assert fit.outcome[0] == before


def test_fit_gate_calls_for_a_module_after_the_run_and_a_restored_gate_agrees():
    def gate_after(trials: int) -> tuple[FitGate, bool]:
        gate = FitGate(FitGate.Config(min_trials=0, outcome_alarm=6.0))
        gate.add_module()
        gate._fit.outcome[0] = RHO
        for _ in range(trials):
            gate.begin_trial()
            for k in range(3):
                d = gate.step(gate_input([0.9], [200], novelty=[0.01], transition=Transition(k, 0, k + 1, 0.0, k == 2)))
        return gate, d.all_bad

    needed = int(np.ceil(6.0 / end_llr(0.0)))
    assert not gate_after(needed - 1)[1]
    gate, all_bad = gate_after(needed)
    assert all_bad
    g1, _ = gate_after(needed - 1)
    saved = json.loads(json.dumps(g1.state_dict()))
    twin = FitGate(FitGate.Config(min_trials=0, outcome_alarm=6.0))
    twin.load_state_dict(saved)
    for g in (g1, twin):
        g.begin_trial()
    assert twin._fit.outcome_cusum == pytest.approx(g1._fit.outcome_cusum) and g1._fit.outcome_cusum[0] > 0
    del saved["fit"]["outcome_cusum"]
    with pytest.raises(ValueError, match="outcome_cusum"):
        FitGate(FitGate.Config(min_trials=0, outcome_alarm=6.0)).load_state_dict(saved)


def test_off_the_gate_state_is_today_s():
    gate = FitGate(FitGate.Config())
    gate.add_module()
    state = gate.state_dict()
    assert "outcome_cusum" not in state["fit"] and "outcome_llr" not in state["fit"]["open_trial"]


def test_opening_with_min_modules_waits_only_once_the_gate_has_a_choice(toy_registry):
    from test_gates import _toy_cfg

    from modlearn.learner import ModularAgent

    cfg = _toy_cfg(toy_registry, opening={"action": 0, "max_steps": 3, "min_modules": 2})
    agent = ModularAgent(cfg.agent, toy_registry, n_states=6, n_actions=2, seed=0)
    agent.modules[0].planner.config.__dict__["epsilon"] = 0.0
    agent.modules[0].planner.q[2] = [0.0, 1.0]
    agent.begin_trial(0)
    assert agent.opening_left == 0 and agent.act(2) == 1  # one module: it acts from the first step
    agent.add_module()
    agent.begin_trial(1)
    assert agent.opening_left == 3 and agent.act(2) == 0  # two: the opening is held first
    agent.observe(2, 0, 3, 0.0, False)  # the state changed: the opening ends
    assert agent.opening_left == 0


def test_opening_min_modules_defaults_to_today_s_opening(toy_registry):
    from test_gates import _toy_cfg

    cfg = _toy_cfg(toy_registry, opening={"action": 0})
    assert cfg.agent.opening.min_modules == 1
