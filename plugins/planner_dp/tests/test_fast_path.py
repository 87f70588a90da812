"""The fast path (the compact structure kept while the model's structure lasts, the returns'
outcome mixed in by the kernel, the returns in sorted arrays, scalar acting) gives exactly what
the planners gave before it (``reference_d0d6e81``): the same V and Q bits, the same actions and
the same generator draws, on random models and on a growing model re-planned warm."""

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from modlearn import PlanningModel, Transition
from modlearn_planner_dp import DPPlanner
from modlearn_planner_dp.robust import RobustDPPlanner

sys.path.insert(0, str(Path(__file__).parent))
from reference_d0d6e81 import OldRobust  # noqa: E402
from test_exact import random_model  # noqa: E402

CONFIGS = [
    ("dp", {}),
    ("dp", {"replan": "incremental", "gamma": 0.99}),
    ("dp", {"replan": "sweep", "epsilon": 0.3, "epsilon_visits": 2.0}),
    ("dp_robust", {"gamma": 0.99, "epsilon": 0.0, "return_weight": 1.0}),  # examples/passing.yaml's
    ("dp_robust", {"gamma": 0.9, "return_weight": 2.0, "replan": "incremental", "incremental_budget": 0.05}),
    ("dp_robust", {"gamma": 0.95, "posterior": True, "return_weight": 1.0, "epsilon": 0.1}),
    ("dp_robust", {"gamma": 0.95, "bonus": 0.3, "return_weight": 0.5, "unknown": "optimistic"}),
]


def pair(kind, cfg, S, A, seed=4):
    cls = DPPlanner if kind == "dp" else RobustDPPlanner
    config = cls.Config(**cfg)
    return cls(config, n_states=S, n_actions=A, seed=seed), OldRobust(config, S, A, seed=seed)


def assert_same(new, old, S, A):
    np.testing.assert_array_equal(new.V, old.V, strict=True)
    np.testing.assert_array_equal(new._qrow, old._qrow, strict=True)
    np.testing.assert_array_equal(new._state_ptr, old._state_ptr, strict=True)
    np.testing.assert_array_equal(new._row_action, old._row_action, strict=True)
    np.testing.assert_array_equal(new.state_visits(), old._state_visits, strict=True)
    assert new.stats["mode"] == old.stats["mode"] and new.stats["sweeps"] == old.stats["sweeps"]
    for s in range(S):
        np.testing.assert_array_equal(new.q_values(s), old.q_values(s), strict=True)
    states = np.random.default_rng(S).integers(0, S, 3 * S)
    assert [new.act(int(s)) for s in states] == [old.act(int(s)) for s in states]
    assert [new.act(int(s), explore=False) for s in states] == [old.act(int(s), explore=False) for s in states]
    assert new.rng.bit_generator.state == old.rng.bit_generator.state
    if isinstance(new, RobustDPPlanner):  # the returns' table, as the old dicts
        keys = sorted(old._ret_n)
        assert new._ret_key.tolist() == keys and new._ret_n.tolist() == [old._ret_n[x] for x in keys]
        np.testing.assert_array_equal(new._ret_sum, [old._ret_sum[x] for x in keys], strict=False)


def with_visits(model, rng):
    return PlanningModel(model.n_states, model.n_actions, model.row_state, model.row_action, model.indptr,
                         model.next_state, model.prob, model.reward, model.terminal,
                         row_visits=rng.integers(1, 9, model.n_rows))  # fmt: skip


def shuffled(model, rng):
    perm = rng.permutation(model.n_rows)
    indptr = np.concatenate([[0], np.cumsum(np.diff(model.indptr)[perm])])
    edges = np.concatenate([np.arange(model.indptr[k], model.indptr[k + 1]) for k in perm])
    return PlanningModel(model.n_states, model.n_actions, model.row_state[perm], model.row_action[perm], indptr,
                         model.next_state[edges], model.prob[edges], model.reward[edges], model.terminal[edges],
                         row_visits=model.row_visits[perm])  # fmt: skip


def random_trial(rng, S, A, n):
    s = int(rng.integers(S))
    out = []
    for i in range(n):
        a, s2 = int(rng.integers(A)), int(rng.integers(S))
        last = i == n - 1 or rng.random() < 0.1
        out.append(Transition(s, a, s2, float(rng.normal(0, 0.3)) if last else -0.01, last))
        if last:
            break
        s = s2
    return out


@pytest.mark.parametrize(("kind", "cfg"), CONFIGS)
@pytest.mark.parametrize("unsorted", [False, True])
def test_random_models_give_the_old_planners_bits(kind, cfg, unsorted):
    rng = np.random.default_rng(11)
    S, A = 25, 4
    new, old = pair(kind, cfg, S, A)
    for i in range(6):
        model = with_visits(random_model(rng, S=S, A=A), rng)
        if unsorted:
            model = shuffled(model, rng)
        for p in (new, old):
            p.begin_trial()
        for t in random_trial(rng, S, A, 12):
            new.observe(t)
            old.observe(t)
        new.plan(model)
        old.plan(model)
        assert_same(new, old, S, A)
        if i % 2:  # the same model's arrays again: the kept structure, new values and returns
            new.plan(model)
            old.plan(model)
            assert_same(new, old, S, A)


def ring_trial(rng, S, A, n=40):
    """A random walk on a ring (as test_replan's) that ends in success (0) or failure (S // 2)."""
    s = int(rng.integers(1, S))
    out = []
    for _ in range(n):
        a = int(rng.integers(A))
        s2 = (s + (a - 2) + int(rng.integers(-1, 2))) % S
        done = s2 in (0, S // 2)
        out.append(Transition(s, a, s2, 1.0 if s2 == 0 else (-1.0 if done else -0.01), done))
        if done:
            break
        s = s2
    return out


@pytest.mark.parametrize(("kind", "cfg"), CONFIGS)
def test_a_growing_model_re_planned_warm_gives_the_old_planners_bits(kind, cfg):
    from modlearn_predictor_counts import CountsPredictor

    S, A = 20, 5
    rng = np.random.default_rng(5)
    pred = CountsPredictor(CountsPredictor.Config(), n_states=S, n_actions=A)
    new, old = pair(kind, cfg, S, A)
    kept = 0
    for _ in range(80):
        trial = ring_trial(rng, S, A, n=10)
        for p in (new, old):
            p.begin_trial()
            for t in trial:
                p.observe(t)
        pred.update(*(np.array(c) for c in zip(*trial, strict=True)))
        before = new._compact
        model = pred.planning_model()
        new.plan(model)
        old.plan(model)
        kept += new._compact is before
        assert_same(new, old, S, A)
    assert kept >= 10  # re-plans on the kept structure were among them


def test_trial_memory_acts_on_the_rule_of_its_q_values():
    # trial_memory's Q (a dense vector per state of the trial) goes through the same tie rule
    from test_robust import model_of

    m = model_of(4, 3, [(0, 0, [(1, 1.0, -0.01, False)]), (0, 1, [(3, 1.0, -0.01, True)]),
                        (1, 0, [(2, 1.0, 1.0, True)])], visits=[1, 5, 1])  # fmt: skip
    p = RobustDPPlanner(RobustDPPlanner.Config(epsilon=0.0, trial_memory=True), n_states=4, n_actions=3, seed=1)
    twin = np.random.default_rng(1)
    p.plan(m)
    p.begin_trial()
    p.observe(Transition(0, 0, 0, -0.01, False))
    p.observe(Transition(1, 1, 1, 0.0, False))
    for s in [0, 1, 2, 3, 1, 0, 3]:
        q = p.q_values(s)
        ties = np.flatnonzero(q >= q.max() - 1e-9 * max(1.0, abs(q.max())))
        want = int(ties[0]) if len(ties) == 1 else int(ties[twin.integers(len(ties))])
        assert p.act(s) == want
    assert p.rng.bit_generator.state == twin.bit_generator.state


@settings(max_examples=60, deadline=None)
@given(table=st.sets(st.integers(0, 59), max_size=30),
       rows=st.lists(st.tuples(st.integers(0, 19), st.integers(0, 2)), max_size=40),
       k=st.floats(0.1, 5.0))  # fmt: skip
def test_row_returns_finds_each_rows_pair_in_the_table(table, rows, k):
    # the merge walk (rows in order) and the binary search (a row before its predecessor) give
    # each row its pair's entry of the table, as a dict lookup does
    from modlearn_planner_dp import kernels

    key = np.array(sorted(table), np.int64)
    n, total = np.arange(1, len(key) + 1, dtype=np.int64), key * 0.25 - 3.0
    entry = {int(x): (int(m), float(t)) for x, m, t in zip(key, n, total, strict=True)}
    for order in (rows, sorted(rows)):
        out = np.empty((2, len(order)))
        rs, ra = (np.array([p[i] for p in order], np.int64) for i in (0, 1))
        kernels.row_returns(key, n, total, rs, ra, 3, k, out)
        for r, (s, a) in enumerate(order):
            m, t = entry.get(s * 3 + a, (0, 0.0))
            assert (out[0, r], out[1, r]) == (m / (m + k), t / max(m, 1.0))
