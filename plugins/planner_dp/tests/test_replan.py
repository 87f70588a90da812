"""Warm and incremental re-planning give the cold answer; acting is seeded and epsilon-greedy."""

import numpy as np
import pytest
from modlearn_planner_dp import DPPlanner

pytest.importorskip("modlearn_predictor_counts")
from modlearn_predictor_counts import CountsPredictor  # noqa: E402

S, A = 60, 5


def trial(rng, n=40):
    """A random walk on a ring that ends in success (state 0) or failure (state S//2), or times out."""
    s = [int(rng.integers(S))]
    acts, nxt, rew, term = [], [], [], []
    for _ in range(n):
        a = int(rng.integers(A))
        s2 = (s[-1] + (a - 2) + int(rng.integers(-1, 2))) % S
        done = s2 in (0, S // 2)
        acts.append(a), nxt.append(s2), rew.append(1.0 if s2 == 0 else (-1.0 if done else 0.0)), term.append(done)
        if done:
            break
        s.append(s2)
    s = s[: len(acts)]
    return np.array(s), np.array(acts), np.array(nxt), np.array(rew), np.array(term)


@pytest.mark.parametrize("gamma", [0.9, 0.99])
def test_warm_and_incremental_equal_cold(gamma):
    rng = np.random.default_rng(0)
    pred = CountsPredictor(CountsPredictor.Config(), n_states=S, n_actions=A)
    tol = 1e-5
    planners = [
        DPPlanner(DPPlanner.Config(gamma=gamma, tol=tol, **cfg), n_states=S, n_actions=A)
        for cfg in ({}, {"replan": "incremental"}, {"replan": "sweep"},
                    {"replan": "incremental", "incremental_budget": 0.05}, {"auto_frontier": 1.0})
    ]  # fmt: skip
    modes, fallbacks = set(), 0
    for _ in range(40):
        pred.update(*trial(rng))
        model = pred.planning_model()
        for p in planners:
            p.plan(model)
            modes.add(p.stats["mode"])
            fallbacks += p.stats["mode"].endswith("worklist") and not p.stats["worklist_finished"]
        cold = DPPlanner(DPPlanner.Config(gamma=gamma, tol=tol), n_states=S, n_actions=A)
        cold.plan(model)
        ref = np.array([cold.q_values(s) for s in range(S)])
        for p in planners:
            q = np.array([p.q_values(s) for s in range(S)])
            # each is within tol of the fixed point, so within 2 tol of each other
            np.testing.assert_allclose(q, ref, atol=2 * tol)
    assert {"sweep", "incremental+worklist", "auto+worklist"} <= modes
    assert fallbacks > 0  # the tiny budget sent some re-plans back to sweeps


def test_act_is_seeded_epsilon_greedy():
    pred = CountsPredictor(CountsPredictor.Config(), n_states=S, n_actions=A)
    rng = np.random.default_rng(1)
    for _ in range(30):
        pred.update(*trial(rng))
    model = pred.planning_model()
    greedy = DPPlanner(DPPlanner.Config(epsilon=0.0), n_states=S, n_actions=A, seed=5)
    greedy.plan(model)
    for s in range(S):
        q = greedy.q_values(s)
        assert q[greedy.act(s)] == q.max()
    # unknown states: all actions tie, the seeded generator picks, and picks the same for the same seed
    twin = DPPlanner(DPPlanner.Config(epsilon=0.0), n_states=S, n_actions=A, seed=5)
    twin.plan(model)
    tied = [s for s in range(S) if np.ptp(greedy.q_values(s)) == 0]
    assert tied  # the absorbing states 0 and S//2 have no known action
    greedy = DPPlanner(DPPlanner.Config(epsilon=0.0), n_states=S, n_actions=A, seed=5)
    greedy.plan(model)
    picks = [greedy.act(tied[0]) for _ in range(200)]
    assert picks == [twin.act(tied[0]) for _ in range(200)]
    assert len(set(picks)) == A
    explorer = DPPlanner(DPPlanner.Config(epsilon=1.0), n_states=S, n_actions=A, seed=2)
    explorer.plan(model)
    counts = np.bincount([explorer.act(3) for _ in range(5000)], minlength=A)
    assert counts.min() > 800
    assert all(explorer.act(3, explore=False) == explorer.act(3, explore=False) for _ in range(5))


def test_state_dict_round_trip(tmp_path):
    from modlearn.io import read_arrays, write_arrays

    pred = CountsPredictor(CountsPredictor.Config(), n_states=S, n_actions=A)
    rng = np.random.default_rng(2)
    for _ in range(20):
        pred.update(*trial(rng))
    p = DPPlanner(DPPlanner.Config(gamma=0.95), n_states=S, n_actions=A)
    p.plan(pred.planning_model())
    p.act(3)  # the generator has moved
    write_arrays(tmp_path / "dp", "test", 1, {}, p.state_dict())  # through a file, as the learner keeps it
    state = read_arrays(tmp_path / "dp", "test", 1).arrays
    q = DPPlanner(DPPlanner.Config(gamma=0.95), n_states=S, n_actions=A, seed=5)
    q.load_state_dict(state)
    for s in range(S):
        np.testing.assert_array_equal(p.q_values(s), q.q_values(s))
    assert [p.act(s) for s in range(S)] == [q.act(s) for s in range(S)]  # the generator's state too
    q.plan(pred.planning_model())  # warm from the loaded values: one sweep confirms convergence
    assert q.stats["sweeps"] == 1 and q.stats["converged"]
    kept = p.state_dict()
    frozen = {k: v.copy() for k, v in kept.items()}
    pred.update(*trial(rng))
    p.plan(pred.planning_model())  # changes V in place
    assert not np.array_equal(p.V, frozen["V"])
    assert all(np.array_equal(frozen[k], v) for k, v in kept.items())  # state_dict() gave copies


@pytest.mark.parametrize(
    ("change", "problem"),
    [
        (lambda st: st.pop("qrow"), "qrow"),
        (lambda st: st.update(extra=np.zeros(1)), "extra"),
        (lambda st: st.update(V=np.zeros(S + 1)), "inconsistent shapes"),
        (lambda st: st.update(V=st["V"].astype(np.float32)), "not float64"),
        (lambda st: st.update(row_action=np.full_like(st["row_action"], A)), "out of range"),
        (lambda st: st.update(gamma=np.array(0.5)), "computed with 0.5"),
        (lambda st: st.update(solved=np.array(1)), "solved"),
        (lambda st: st.update(rng=st["rng"][:5]), "rng"),
        (lambda st: st.update(rng=st["rng"].astype(np.int64)), "rng"),
    ],
)
def test_a_bad_state_is_refused_naming_the_problem_and_changes_nothing(change, problem):
    pred = CountsPredictor(CountsPredictor.Config(), n_states=S, n_actions=A)
    pred.update(*trial(np.random.default_rng(3)))
    p = DPPlanner(DPPlanner.Config(gamma=0.95), n_states=S, n_actions=A)
    p.plan(pred.planning_model())
    state = p.state_dict()
    change(state)
    q = DPPlanner(DPPlanner.Config(gamma=0.95), n_states=S, n_actions=A)
    before = q.state_dict()
    with pytest.raises(ValueError, match=problem):
        q.load_state_dict(state)
    assert all(np.array_equal(before[k], v) for k, v in q.state_dict().items())
