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


def test_save_load_state(tmp_path):
    pred = CountsPredictor(CountsPredictor.Config(), n_states=S, n_actions=A)
    rng = np.random.default_rng(2)
    for _ in range(20):
        pred.update(*trial(rng))
    p = DPPlanner(DPPlanner.Config(gamma=0.95), n_states=S, n_actions=A)
    p.plan(pred.planning_model())
    p.save(tmp_path / "dp.npz")
    q = DPPlanner(DPPlanner.Config(gamma=0.95), n_states=S, n_actions=A)
    q.load(tmp_path / "dp.npz")
    for s in range(S):
        np.testing.assert_array_equal(p.q_values(s), q.q_values(s))
    q.plan(pred.planning_model())  # warm from the loaded values: one sweep confirms convergence
    assert q.stats["sweeps"] == 1 and q.stats["converged"]
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(ValueError, match="junk.npz"):
        q.load(tmp_path / "junk.npz")
    with pytest.raises(ValueError, match="dp.npz"):
        DPPlanner(DPPlanner.Config(), n_states=S + 1, n_actions=A).load(tmp_path / "dp.npz")


def test_a_file_of_the_older_format_is_refused_naming_file_and_version(tmp_path):
    old = tmp_path / "v1.npz"  # version 1 was an .npz of its own
    np.savez(old, V=np.zeros(S))
    with pytest.raises(ValueError, match=r"version 1 \(an .npz\), written by an older modlearn") as exc:
        DPPlanner(DPPlanner.Config(), n_states=S, n_actions=A).load(old)
    assert str(old) in str(exc.value)
