"""Planner ``dp_robust``: each mechanism at unit level (posterior draws, the bonus' decay, the
return correction, the trial's memory), and that with all of them off it is ``dp``."""

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from modlearn import PlanningModel, Transition
from modlearn.testing import check_planner
from modlearn_planner_dp import DPPlanner
from modlearn_planner_dp.robust import (
    RobustDPPlanner,
    edge_counts,
    exploration_bonus,
    sample_posterior,
)

sys.path.insert(0, str(Path(__file__).parent))
from test_exact import planner_q, random_model  # noqa: E402


def model_of(S, A, rows, visits=None):
    """rows: [(s, a, [(s2, prob, reward, terminal), ...]), ...] in (s, a) order."""
    rs, ra, indptr, nxt, pr, rw, tm = [], [], [0], [], [], [], []
    for s, a, edges in rows:
        for s2, p, r, t in edges:
            nxt.append(s2), pr.append(p), rw.append(r), tm.append(t)
        rs.append(s), ra.append(a), indptr.append(len(nxt))
    f = np.asarray
    return PlanningModel(S, A, f(rs, np.int64), f(ra, np.int64), f(indptr, np.int64), f(nxt, np.int64),
                         f(pr, float), f(rw, float), f(tm, bool),
                         row_visits=None if visits is None else f(visits, np.int64))  # fmt: skip


def robust(**cfg):
    return RobustDPPlanner(RobustDPPlanner.Config(epsilon=0.0, tol=1e-9, **cfg), n_states=4, n_actions=3, seed=0)


def test_all_off_is_dp():
    rng = np.random.default_rng(3)
    m = random_model(rng)
    a = DPPlanner(DPPlanner.Config(gamma=0.9, tol=1e-8), n_states=m.n_states, n_actions=m.n_actions)
    b = RobustDPPlanner(RobustDPPlanner.Config(gamma=0.9, tol=1e-8), n_states=m.n_states, n_actions=m.n_actions)
    a.plan(m)
    b.plan(m)
    np.testing.assert_array_equal(planner_q(a, m.n_states), planner_q(b, m.n_states))


def test_posterior_draws_have_the_dirichlet_mean_and_variance():
    # one row seen 4 times: 3 times to state 1, once to state 2 (terminal); prior mass 1 for the unseen
    n = 20_000
    one = model_of(4, 1, [(0, 0, [(1, 0.75, 0.0, False), (2, 0.25, 1.0, True)])], visits=[4])
    assert edge_counts(one).tolist() == [3.0, 1.0]
    rep = PlanningModel(4, 1, np.zeros(n, np.int64), np.zeros(n, np.int64), np.arange(0, 2 * n + 1, 2),
                        np.tile(one.next_state, n), np.tile(one.prob, n), np.tile(one.reward, n),
                        np.tile(one.terminal, n), row_visits=np.full(n, 4))  # fmt: skip
    drawn, w_new = sample_posterior(rep, 1.0, np.random.default_rng(0))
    np.testing.assert_allclose(drawn.prob.reshape(n, 2).sum(axis=1), 1.0)  # given a seen outcome
    p = np.column_stack([drawn.prob.reshape(n, 2) * (1.0 - w_new)[:, None], w_new])  # the seen two, the unseen one
    alpha = np.array([3.0, 1.0, 1.0])
    a0 = alpha.sum()
    mean, var = alpha / a0, alpha * (a0 - alpha) / (a0**2 * (a0 + 1))
    np.testing.assert_allclose(p.mean(axis=0), mean, atol=4 * np.sqrt(var / n).max())
    np.testing.assert_allclose(p.var(axis=0), var, rtol=0.05)
    # the covariance of two components is negative: -a_i a_j / (a0^2 (a0 + 1))
    cov = np.cov(p[:, 0], p[:, 1])[0, 1]
    assert cov == pytest.approx(-3.0 / (a0**2 * (a0 + 1)), rel=0.1)


def test_posterior_concentrates_with_evidence():
    # Dir(n/2, n/2, 1): the first component's sd is sqrt(a (a0 - a) / (a0^2 (a0 + 1))), about 0.5 / sqrt(n)
    for visits in (4, 4000):
        m = model_of(4, 1, [(0, 0, [(1, 0.5, 0.0, False), (2, 0.5, 0.0, False)])], visits=[visits])
        rng = np.random.default_rng(1)
        draws = np.array([(lambda d, w: d.prob[0] * (1.0 - w[0]))(*sample_posterior(m, 1.0, rng)) for _ in range(1000)])
        a, a0 = visits / 2, visits + 1.0
        sd = np.sqrt(a * (a0 - a) / (a0**2 * (a0 + 1)))
        assert draws.mean() == pytest.approx(a / a0, abs=4 * sd / np.sqrt(1000))
        assert draws.std() == pytest.approx(sd, rel=0.1)


def test_bonus_decays_as_one_over_sqrt_n():
    b = exploration_bonus(np.array([1, 4, 16, 100]), 0.3)
    np.testing.assert_allclose(b, [0.3, 0.15, 0.075, 0.03])
    for n in (1, 9, 400):
        p = robust(gamma=0.5, bonus=0.2)
        p.plan(model_of(4, 3, [(0, 0, [(3, 1.0, 0.25, True)])], visits=[n]))  # one terminal step
        assert p.q_values(0)[0] == pytest.approx(0.25 + 0.2 / np.sqrt(n))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), w=st.floats(0.0, 1.0), value=st.floats(-2.0, 2.0))
def test_an_added_outcome_mixes_the_rows_value(seed, w, value):
    m = random_model(np.random.default_rng(seed), S=8, A=2)
    if m.n_rows == 0:
        return
    # Q with one more terminal outcome per row = (1 - w) * eq. 3 on the model's edges + w * value,
    # at the fixed point
    gamma = 0.8
    p = DPPlanner(DPPlanner.Config(gamma=gamma, tol=1e-10, epsilon=0.0), n_states=8, n_actions=2)
    p._solve(m, np.full((1, m.n_rows), w), np.full((1, m.n_rows), value))
    for k in range(m.n_rows):
        lo, hi = m.indptr[k], m.indptr[k + 1]
        nxt = np.where(m.terminal[lo:hi], 0.0, p.V[m.next_state[lo:hi]])
        backup = float(np.sum(m.prob[lo:hi] * (m.reward[lo:hi] + gamma * nxt)))
        q = p.q_values(int(m.row_state[k]))[int(m.row_action[k])]
        assert q == pytest.approx((1 - w) * backup + w * value, abs=1e-6)


def test_returns_correct_the_model_value():
    # the model: (0, 0) -> 1 with reward 0, then (1, 0) ends with reward 1: Q(0, 0) = gamma
    m = model_of(4, 3, [(0, 0, [(1, 1.0, 0.0, False)]), (1, 0, [(2, 1.0, 1.0, True)])], visits=[1, 1])
    p = robust(gamma=0.9, return_weight=1.0)
    # what happened: (0, 0) -> 1, then (1, 1) -> 1, (1, 1) -> 1 and the trial timed out: return -0.3
    p.begin_trial()
    for s, a, s2, r in [(0, 0, 1, -0.1), (1, 1, 1, -0.1), (1, 1, 1, -0.1)]:
        p.observe(Transition(s, a, s2, r, False))
    p.plan(m)
    g00 = -0.1 - 0.9 * 0.1 - 0.81 * 0.1
    # (1, 0) has no return (not tried), so Q(1, 0) = 1 and V(1) = 1; (0, 0) mixes model and return half-half
    assert p.q_values(1)[0] == pytest.approx(1.0)
    assert p.q_values(0)[0] == pytest.approx(0.5 * 0.9 * 1.0 + 0.5 * g00)
    # a second trial with the same return: weight 2/3 (first visit only: one return per trial)
    p.begin_trial()
    for s, a, s2, r in [(0, 0, 1, -0.1), (1, 1, 1, -0.1), (1, 1, 1, -0.1)]:
        p.observe(Transition(s, a, s2, r, False))
    p.plan(m)
    assert p.q_values(0)[0] == pytest.approx(0.9 / 3 + 2 * g00 / 3)


def test_returns_are_kept_in_the_state():
    m = model_of(4, 3, [(0, 0, [(1, 1.0, 0.0, False)]), (1, 0, [(2, 1.0, 1.0, True)])], visits=[1, 1])
    p = robust(gamma=0.9, return_weight=2.0)
    p.begin_trial()
    p.observe(Transition(0, 0, 3, 0.5, True))
    p.plan(m)
    q = robust(gamma=0.9, return_weight=2.0)
    q.load_state_dict(p.state_dict())
    np.testing.assert_array_equal(q.q_values(0), p.q_values(0))
    for got in (p, q):
        assert (got._ret_key.tolist(), got._ret_n.tolist(), got._ret_sum.tolist()) == ([0], [1], [0.5])
    q.plan(m)  # re-planning uses the loaded returns
    assert q.q_values(0)[0] == pytest.approx(p.q_values(0)[0])
    assert q.q_values(0)[0] == pytest.approx((0.9 * 2 + 0.5) / 3)  # weight 1 / (1 + 2) on the return 0.5


def test_behaviour_changed_forgets_the_returns_of_the_old_way_of_acting():
    m = model_of(4, 3, [(0, 0, [(1, 1.0, 0.0, False)]), (1, 0, [(2, 1.0, 1.0, True)])], visits=[1, 1])
    p = robust(gamma=0.9, return_weight=1.0)
    for _ in range(3):  # three trials of the old way: (0, 0) and the trial ended badly
        p.begin_trial()
        p.observe(Transition(0, 0, 3, -1.0, True))
        p.plan(m)
    assert p.q_values(0)[0] == pytest.approx(0.25 * 0.9 - 0.75)
    p.begin_trial()
    p.observe(Transition(0, 0, 3, -1.0, True))  # the trial in which the way of acting changes
    p.behaviour_changed()
    assert p.state_dict()["ret_key"].size == 0
    p.plan(m)
    fresh = robust(gamma=0.9, return_weight=1.0)
    fresh.plan(m)
    np.testing.assert_array_equal(p.q_values(0), fresh.q_values(0))  # the model's value alone
    p.begin_trial()  # that trial's transitions went too: nothing folded here
    p.observe(Transition(0, 0, 3, 0.5, True))  # the new way's first return
    p.plan(m)
    assert p.q_values(0)[0] == pytest.approx(0.5 * 0.9 + 0.5 * 0.5)
    assert (p._ret_n.tolist(), p._ret_sum.tolist()) == ([1], [0.5])


def test_dp_keeps_its_values_when_the_behaviour_changes():
    m = model_of(4, 3, [(0, 0, [(1, 1.0, 0.0, False)]), (1, 0, [(2, 1.0, 1.0, True)])], visits=[1, 1])
    p = DPPlanner(DPPlanner.Config(epsilon=0.0, gamma=0.9), n_states=4, n_actions=3, seed=0)
    p.plan(m)
    q = p.q_values(0)
    p.behaviour_changed()  # the interface's default: nothing to forget
    np.testing.assert_array_equal(p.q_values(0), q)


def test_a_bad_returns_array_is_refused_naming_it():
    p = robust(gamma=0.9, return_weight=1.0)
    p.begin_trial()
    p.observe(Transition(0, 0, 3, 0.5, True))
    state = p.state_dict()
    for name, value, problem in [("ret_key", np.array([99], np.int64), "ret_key: .*out of range"),
                                 ("ret_n", np.array([0], np.int64), "ret_n.*below 1"),
                                 ("ret_sum", np.array([np.nan]), "ret_sum: .*not finite"),
                                 ("ret_n", np.array([1, 1], np.int64), "ret_n.*inconsistent shapes"),
                                 ("ret_sum", np.array([1], np.int64), "ret_sum: .*wrong dtype")]:  # fmt: skip
        fresh = robust(gamma=0.9, return_weight=1.0)
        with pytest.raises(ValueError, match=problem):
            fresh.load_state_dict({**state, name: value})
        assert len(fresh._ret_key) == 0 and not fresh._solved  # nothing was changed
    dp_state = DPPlanner(DPPlanner.Config(gamma=0.9), n_states=4, n_actions=3).state_dict()
    with pytest.raises(ValueError, match="ret_key"):
        robust(gamma=0.9).load_state_dict(dp_state)  # a dp state is not a dp_robust one: the returns are missing


# (posterior and bonus need the model's counts, row_visits, which the kit's model does not have)
@pytest.mark.parametrize("cfg", [{}, {"return_weight": 1.0}, {"return_weight": 1.0, "trial_memory": True},
                                 {"return_weight": 1.0, "stuck_after": 2}])
def test_contract(cfg):
    check_planner(lambda: RobustDPPlanner(RobustDPPlanner.Config(**cfg), n_states=6, n_actions=2, seed=0))


def test_trial_memory_breaks_a_loop_the_model_believes_leads_to_a_pass():
    # the model: (0, 0) -> 1 (seen once), (1, 0) ends with reward 1; (0, 1) costs 0.01 and ends
    m = model_of(4, 3, [(0, 0, [(1, 1.0, -0.01, False)]), (0, 1, [(3, 1.0, -0.01, True)]),
                        (1, 0, [(2, 1.0, 1.0, True)])], visits=[1, 5, 1])  # fmt: skip
    for memory in (False, True):
        p = robust(gamma=0.9, trial_memory=memory)
        p.plan(m)
        p.begin_trial()
        assert p.act(0) == 0 and p.q_values(0)[0] == pytest.approx(-0.01 + 0.9)
        p.observe(Transition(0, 0, 0, -0.01, False))  # in this trial (0, 0) stayed in 0 (the hidden state repeats)
        if memory:
            # tried again it would stay again: one more step cost, then the best way out of state 0,
            # an untried action (worth 0), not the pass
            assert p.q_values(0)[0] == pytest.approx(-0.01 + 0.9 * 0.0, abs=1e-6)
            assert p.act(0) == 2  # an untried action (worth 0) beats both the loop and the known failure
        else:
            assert p.act(0) == 0  # the model alone tries the loop again
        p.begin_trial()  # a new trial forgets it: the model's belief is back
        assert p.q_values(0)[0] == pytest.approx(-0.01 + 0.9)


def test_stuck_after_a_pair_that_kept_the_state_is_worth_its_step_costs_for_the_trial():
    # the model: (0, 0) -> 1 (seen once; the hold a way to the pass), (1, 0) ends with reward 1;
    # (0, 1) costs 0.01 and ends
    m = model_of(4, 3, [(0, 0, [(1, 1.0, -0.01, False)]), (0, 1, [(3, 1.0, -0.01, True)]),
                        (1, 0, [(2, 1.0, 1.0, True)])], visits=[1, 5, 1])  # fmt: skip
    p = robust(gamma=0.9, stuck_after=3)
    p.plan(m)
    p.begin_trial()
    for _ in range(2):  # two stays in a row: a slow step, the model's belief holds
        p.observe(Transition(0, 0, 0, -0.01, False))
        assert p.act(0) == 0 and p.q_values(0)[0] == pytest.approx(-0.01 + 0.9)
    p.observe(Transition(0, 2, 0, -0.01, False))  # another pair's stay breaks the run
    p.observe(Transition(0, 0, 0, -0.01, False))
    p.observe(Transition(0, 0, 0, -0.01, False))
    assert p.act(0) == 0
    p.observe(Transition(0, 0, 0, -0.01, False))  # the third in a row: it keeps the state for this trial
    assert p.q_values(0)[0] == pytest.approx(-0.01 + 0.9 * 0.0, abs=1e-6)
    assert p.act(0) == 2  # an untried action (worth 0) beats the hold and the known failure
    p.observe(Transition(0, 2, 1, -0.01, False))  # a change of state does not undo what the trial showed
    assert p.q_values(0)[0] == pytest.approx(-0.01 + 0.9 * 0.0, abs=1e-6)
    p.begin_trial()  # a new trial forgets it
    assert p.act(0) == 0 and p.q_values(0)[0] == pytest.approx(-0.01 + 0.9)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 4), st.lists(st.tuples(st.integers(0, 2), st.integers(0, 1), st.integers(0, 2), st.booleans()),
                                   max_size=30))  # fmt: skip
def test_stuck_after_remembers_exactly_the_pairs_that_kept_the_state_k_times_in_a_row(k, steps):
    p = RobustDPPlanner(RobustDPPlanner.Config(epsilon=0.0, stuck_after=k), n_states=3, n_actions=2, seed=0)
    p.begin_trial()
    want, run, last = set(), 0, None
    for s, a, s2, t in steps:
        p.observe(Transition(s, a, s2, -0.01, t))
        if s2 == s and not t:
            run = run + 1 if last == (s, a) else 1
            last = (s, a)
            if run >= k:
                want.add((s, a))
        else:
            run, last = 0, None
    assert set(p._memory) == want
    assert all(p._memory[pair] == (pair[0], -0.01, False) for pair in want)
    p.begin_trial()
    assert p._memory == {}


def test_learner_feeds_the_trial_and_a_resumed_run_acts_like_an_uninterrupted_one(modlearn_plugins, tmp_path):
    pytest.importorskip("modlearn_sim_pymunk")
    pytest.importorskip("modlearn_predictor_counts")
    from modlearn.config import validate_config
    from modlearn.training import read_metrics, train

    data = {"name": "r", "seed": 3, "environment": {"kind": "pymunk_passing"},
            "agent": {"max_modules": 1, "new_module": {"enabled": False}, "opening": {"action": 13},
                      "predictor": {"kind": "counts"}, "gate": {"kind": "fit", "state_changes": True},
                      "planner": {"kind": "dp_robust", "gamma": 0.99, "epsilon": 0.0, "return_weight": 1.0}},
            "schedule": [{"trials": 8, "opponent": "block_left"}],
            "run": {"checkpoint_every": 2, "max_steps_per_trial": 25}}  # fmt: skip
    cfg = validate_config(data, modlearn_plugins.registry)
    full = read_metrics(train(cfg, run_dir=tmp_path / "full").directory)
    train(cfg, run_dir=tmp_path / "part", stop_after=5)
    train(cfg, run_dir=tmp_path / "part", resume=True)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "seconds"} for r in rs]  # noqa: E731
    assert strip(read_metrics(tmp_path / "part")) == strip(full)
    from modlearn.io import read_arrays
    from modlearn.learner import PLANNER_FILE_FORMAT, PLANNER_FILE_VERSION

    meta, arrays = read_arrays(tmp_path / "full" / "checkpoint" / "module0.planner", PLANNER_FILE_FORMAT,
                               PLANNER_FILE_VERSION)  # fmt: skip
    assert meta["kind"] == "dp_robust"
    assert len(arrays["ret_key"]) > 0 and arrays["ret_n"].min() >= 1  # the returns went into the checkpoint
