"""DPPlanner against a dense reference solution of eq. 3 on small MDPs."""

import numpy as np
import pytest
from modlearn import PlanningModel
from modlearn_planner_dp import DPPlanner


def random_model(rng, S=25, A=4, visited=0.6, max_succ=3, p_term=0.15):
    rs, ra, indptr, nxt, pr, rw, tm = [], [], [0], [], [], [], []
    for s in range(S):
        for a in range(A):
            if rng.random() > visited:
                continue  # unvisited (s, a)
            k = rng.integers(1, max_succ + 1)
            succ = rng.choice(S, size=k, replace=False)
            w = rng.random(k) + 0.1
            for j, s2 in enumerate(succ):
                term = rng.random() < p_term
                rs_ = rng.choice([1.0, -1.0]) if term else rng.normal(0, 0.1)
                nxt.append(int(s2)), pr.append(w[j] / w.sum()), rw.append(rs_), tm.append(term)
            rs.append(s), ra.append(a), indptr.append(len(nxt))
    f = np.asarray
    return PlanningModel(S, A, f(rs, np.int64), f(ra, np.int64), f(indptr, np.int64), f(nxt, np.int64),
                         f(pr, float), f(rw, float), f(tm, bool))  # fmt: skip


def dense_reference(model, gamma, unknown, iters=20000):
    """Q on dense arrays: P[s, a, s'] and R[s, a, s'] with terminal outcomes as an extra sink state."""
    S, A = model.n_states, model.n_actions
    P = np.zeros((S, A, S + 1))
    R = np.zeros((S, A, S + 1))
    known = np.zeros((S, A), bool)
    for k in range(model.n_rows):
        s, a = model.row_state[k], model.row_action[k]
        known[s, a] = True
        for e in range(model.indptr[k], model.indptr[k + 1]):
            j = S if model.terminal[e] else model.next_state[e]
            # two edges may share (s2, terminal=True) -> the sink; keep the expected reward right
            R[s, a, j] = (R[s, a, j] * P[s, a, j] + model.reward[e] * model.prob[e]) / (P[s, a, j] + model.prob[e])
            P[s, a, j] += model.prob[e]
    V = np.zeros(S + 1)
    for _ in range(iters):
        Q = np.einsum("ijk,ijk->ij", P, R + gamma * V[None, None, :])  # eq. 3
        Q[~known] = unknown
        V_new = np.append(Q.max(axis=1), 0.0)  # the sink (after a terminal edge) is worth 0
        if np.max(np.abs(V_new - V)) < 1e-13:
            break
        V = V_new
    return Q


def planner_q(planner, S):
    return np.array([planner.q_values(s) for s in range(S)])


@pytest.mark.parametrize("gamma", [0.0, 0.5, 0.9, 0.99])
@pytest.mark.parametrize("unknown", [("value", 0.0), ("value", -0.5), ("optimistic", None)])
def test_equals_dense_reference(gamma, unknown):
    rng = np.random.default_rng(int(gamma * 100) + 7)
    model = random_model(rng)
    mode, value = unknown
    cfg = DPPlanner.Config(gamma=gamma, tol=1e-6, unknown=mode, unknown_value=value or 0.0, r_max=1.0)
    planner = DPPlanner(cfg, n_states=model.n_states, n_actions=model.n_actions, seed=0)
    planner.plan(model)
    assert planner.stats["converged"]
    u = 1.0 / (1 - gamma) if mode == "optimistic" else value
    ref = dense_reference(model, gamma, u)
    np.testing.assert_allclose(planner_q(planner, model.n_states), ref, atol=1e-6 * (1 + abs(u)))


def test_unsorted_rows_give_the_same_values():
    rng = np.random.default_rng(3)
    model = random_model(rng)
    perm = rng.permutation(model.n_rows)
    lengths = np.diff(model.indptr)[perm]
    indptr = np.concatenate([[0], np.cumsum(lengths)])
    edges = np.concatenate([np.arange(model.indptr[k], model.indptr[k + 1]) for k in perm])
    shuffled = PlanningModel(model.n_states, model.n_actions, model.row_state[perm], model.row_action[perm], indptr,
                             model.next_state[edges], model.prob[edges], model.reward[edges], model.terminal[edges])  # fmt: skip
    shuffled.validate()
    a = DPPlanner(DPPlanner.Config(tol=1e-8), n_states=25, n_actions=4)
    b = DPPlanner(DPPlanner.Config(tol=1e-8), n_states=25, n_actions=4)
    a.plan(model)
    b.plan(shuffled)
    np.testing.assert_allclose(planner_q(a, 25), planner_q(b, 25), atol=1e-8)


def test_states_without_rows_and_empty_model():
    S, A = 5, 3
    empty = PlanningModel(S, A, *(np.zeros(0, np.int64) for _ in range(2)), np.zeros(1, np.int64),
                          np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0, bool))  # fmt: skip
    p = DPPlanner(DPPlanner.Config(unknown_value=0.25), n_states=S, n_actions=A)
    p.plan(empty)
    np.testing.assert_array_equal(planner_q(p, S), np.full((S, A), 0.25))
    assert p.act(0, explore=False) in range(A)


def _quick_failure_chain(k: int) -> PlanningModel:
    """State 0: action 0 fails at once (terminal, reward -0.04: a known quick failure), action 1
    walks a known corridor 1 .. k-1 (reward -0.01 a step; action 1 there ends a trial at -0.5)
    to state k, whose pairs were never tried (no rows)."""
    rows = [(0, 0, 0, -0.04, True), (0, 1, 1, -0.01, False)]
    for s in range(1, k):
        rows += [(s, 0, s + 1, -0.01, False), (s, 1, s, -0.5, True)]
    st, ac, nx, rw, tm = (np.array(c) for c in zip(*rows, strict=True))
    return PlanningModel(k + 1, 2, st.astype(np.int64), ac.astype(np.int64), np.arange(len(rows) + 1, dtype=np.int64),
                         nx.astype(np.int64), np.ones(len(rows)), rw.astype(float), tm.astype(bool))  # fmt: skip


@pytest.mark.parametrize(("unknown_value", "explores"), [(0.0, False), (0.3, True)])
def test_a_known_quick_failure_against_a_pair_never_tried_eight_steps_away(unknown_value, explores):
    """docs/results.md, "a pair never tried is worth 0.3": with unknown pairs worth 0 a known
    failure that costs 0.04 beats walking 8 known steps to try one; with 0.3 the walk wins."""
    p = DPPlanner(DPPlanner.Config(gamma=0.99, tol=1e-9, unknown_value=unknown_value, epsilon=0.0),
                  n_states=9, n_actions=2)  # fmt: skip
    p.plan(_quick_failure_chain(8))
    walk = sum(-0.01 * 0.99**i for i in range(8)) + 0.99**8 * unknown_value  # eq. 3 along the corridor
    np.testing.assert_allclose(p.q_values(0), [-0.04, walk], atol=1e-6)
    assert p.act(0, explore=False) == (1 if explores else 0)
