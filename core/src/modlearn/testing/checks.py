"""The contract checks. Each takes a zero-argument factory, so it can build fresh instances."""

from __future__ import annotations

import json
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from modlearn.interfaces import (
    Environment,
    Gate,
    GateDecision,
    GateInput,
    Outcome,
    Planner,
    PlanningModel,
    Predictor,
    Transition,
)


def _fail(component: Any, promise: str) -> AssertionError:
    return AssertionError(f"{type(component).__name__}: {promise}")


# --- environment -----------------------------------------------------------------------------


def _run_trial(env: Environment, seed: int, actions: list[int], opponent: str | None) -> list[tuple]:
    options = {"opponent_policy": opponent} if opponent else None
    s, info = env.reset(seed=seed, options=options)
    out = [(s, 0.0, False, False, int(info["outcome"]))]
    for a in actions:
        s, r, term, trunc, info = env.step(a)
        out.append((s, r, term, trunc, int(info["outcome"])))
        if term or trunc:
            break
    return out


def check_environment(make: Callable[[], Environment], *, max_steps: int = 5000, seed: int = 0) -> None:
    """Check the :class:`~modlearn.interfaces.Environment` contract."""
    env = make()
    if not isinstance(env, Environment):
        raise _fail(env, "is not a modlearn.Environment")
    for name in ("n_states", "n_actions"):
        if not isinstance(getattr(env, name, None), int) or getattr(env, name) < 1:
            raise _fail(env, f"'{name}' must be a positive int")
    if not env.opponent_policies:
        raise _fail(env, "'opponent_policies' must name at least one policy")

    state, info = env.reset(seed=seed)
    if not isinstance(state, int | np.integer) or not 0 <= int(state) < env.n_states:
        raise _fail(env, f"reset() state {state!r} is not an int in range(n_states)")
    if not isinstance(info, dict) or "outcome" not in info or "opponent_policy" not in info:
        raise _fail(env, "reset() info must be a dict with 'outcome' and 'opponent_policy'")
    if Outcome(info["outcome"]) is not Outcome.NONE:
        raise _fail(env, "reset() outcome must be Outcome.NONE")

    for policy in env.opponent_policies:
        _, info = env.reset(seed=seed, options={"opponent_policy": policy})
        if info["opponent_policy"] != policy:
            raise _fail(env, f"reset(options={{'opponent_policy': {policy!r}}}) was not applied")
    try:
        env.reset(seed=seed, options={"opponent_policy": "__no_such_policy__"})
    except ValueError:
        pass
    else:
        raise _fail(env, "an unknown opponent_policy must raise ValueError")

    rng = np.random.default_rng(seed)
    actions = [int(a) for a in rng.integers(0, env.n_actions, size=max_steps)]
    first = _run_trial(env, seed, actions, env.opponent_policies[0])
    infos: list[dict] = []
    env.reset(seed=seed)
    for _ in range(3):
        result = env.step(actions[0])
        if len(result) != 5:
            raise _fail(env, "step() must return (state, reward, terminated, truncated, info)")
        s, r, term, trunc, info = result
        if not 0 <= int(s) < env.n_states:
            raise _fail(env, f"step() state {s} out of range")
        if not isinstance(r, float | int | np.floating) or not np.isfinite(r):
            raise _fail(env, f"step() reward {r!r} is not a finite number")
        if any(info is old for old in infos):
            raise _fail(env, "step() must return a fresh info dict each call")
        infos.append(info)
        if term or trunc:
            break
    end = first[-1]
    if not (end[2] or end[3]):
        raise _fail(env, f"a trial of random actions did not end within {max_steps} steps")
    if end[2] and Outcome(end[4]) in (Outcome.NONE, Outcome.TIMEOUT):
        raise _fail(env, "a terminated trial must report a terminal outcome")
    if end[3] and not end[2] and Outcome(end[4]) is not Outcome.TIMEOUT:
        raise _fail(env, "a truncated trial must report Outcome.TIMEOUT")
    second = _run_trial(env, seed, actions, env.opponent_policies[0])
    if first != second:
        raise _fail(env, "the same seed, opponent and actions must give the same trajectory")
    env.close()


# --- predictor -------------------------------------------------------------------------------


def check_predictor(make: Callable[[], Predictor], *, n_states: int = 40, n_actions: int = 3) -> None:
    """Check the :class:`~modlearn.interfaces.Predictor` contract on a small random task.

    ``make()`` must build a predictor for ``n_states`` states and ``n_actions`` actions.
    """
    pred = make()
    if not isinstance(pred, Predictor):
        raise _fail(pred, "is not a modlearn.Predictor")
    rng = np.random.default_rng(0)
    i64 = np.int64
    # (s=1, a=0) -> 2 always; (s=3, a=1) -> 4 or 5; (s=6, a=2) -> 7, terminal, reward 1
    s = np.array([1] * 20 + [3] * 20 + [6] * 10, dtype=i64)
    a = np.array([0] * 20 + [1] * 20 + [2] * 10, dtype=i64)
    s2 = np.array([2] * 20 + list(rng.choice([4, 5], size=20)) + [7] * 10, dtype=i64)
    r = np.array([0.0] * 40 + [1.0] * 10)
    term = np.array([False] * 40 + [True] * 10)
    untouched = pred.prob(np.array([1], i64), np.array([0], i64), np.array([2], i64))
    if untouched.shape != (1,) or not (0 < float(untouched[0]) <= 1):
        raise _fail(pred, "prob() before any update must be in (0, 1] (the prior)")
    pred.update(s, a, s2, r, term)
    if pred.n_transitions != 50:
        raise _fail(pred, f"n_transitions is {pred.n_transitions} after 50 transitions")

    p = pred.prob(np.array([1, 1, 3, 0], i64), np.array([0, 0, 1, 2], i64), np.array([2, 9, 4, 0], i64))
    if p.shape != (4,) or not np.all((p > 0) & (p <= 1)):
        raise _fail(pred, f"prob() must give one value in (0, 1] per transition, got {p}")
    if not p[0] > 0.5:
        raise _fail(pred, f"a transition seen 20 of 20 times must have prob > 0.5, got {p[0]}")
    if not p[1] < p[0]:
        raise _fail(pred, "a never-seen successor must be less likely than the always-seen one")
    total = pred.prob(np.full(n_states, 1, i64), np.zeros(n_states, i64), np.arange(n_states, dtype=i64)).sum()
    if total > 1 + 1e-6:
        raise _fail(pred, f"P(.|s,a) over all successors sums to {total} > 1")

    v = pred.visits(np.array([1, 3, 6, 0], i64), np.array([0, 1, 2, 2], i64))
    if v.shape != (4,) or not (v[0] > 0 and v[1] > 0 and v[2] > 0 and v[3] == 0):
        raise _fail(pred, f"visits() must be > 0 for seen (s, a) and 0 for unseen, got {v}")

    nov = np.asarray(pred.novelty(np.array([1, 3, 0], i64), np.array([0, 1, 2], i64)), dtype=float)
    if nov.shape != (3,) or not np.all((nov > 0) & (nov <= 1)) or nov[2] != 1.0 or not nov[0] < 0.5:
        raise _fail(pred, f"novelty() must be in (0, 1], small for a pair seen 20 times, 1 for an unseen pair; got {nov}")
    one = np.array([6], i64), np.array([2], i64), np.array([7], i64)
    tp = np.asarray(pred.transition_prob(*one, np.array([True]), np.array([1.0])), dtype=float)
    if tp.shape != (1,) or not (0 < tp[0] <= 1) or not tp[0] > 0.5:
        raise _fail(pred, f"transition_prob() of the always-seen (s', terminal, reward) must be in (0.5, 1], got {tp}")

    model = pred.planning_model()
    if not isinstance(model, PlanningModel):
        raise _fail(pred, "planning_model() must return a PlanningModel")
    model.validate()
    rows = {(int(x), int(y)): k for k, (x, y) in enumerate(zip(model.row_state, model.row_action, strict=True))}
    for pair in [(1, 0), (3, 1), (6, 2)]:
        if pair not in rows:
            raise _fail(pred, f"planning_model() lacks the visited pair {pair}")
    k = rows[(6, 2)]
    edges = slice(model.indptr[k], model.indptr[k + 1])
    if not np.all(model.terminal[edges]) or not np.allclose(model.reward[edges], 1.0):
        raise _fail(pred, "a terminal, rewarded transition must appear as terminal with its reward")
    k = rows[(1, 0)]
    edges = slice(model.indptr[k], model.indptr[k + 1])
    if model.terminal[edges].any() or not np.isclose(model.prob[edges][model.next_state[edges] == 2].sum(), 1.0):
        raise _fail(pred, "a deterministic non-terminal transition must have probability 1 in the model")
    for t in (Transition(1, 0, 2, 0.0, False), Transition(6, 2, 7, 1.0, True), Transition(3, 1, 3, 0.0, False),
              Transition(0, 0, 5, 0.0, False)):  # fmt: skip
        s, a, s2 = np.array([t.state]), np.array([t.action]), np.array([t.next_state])
        want = (pred.transition_prob(s, a, s2, np.array([t.terminal]), np.array([t.reward]))[0], pred.visits(s, a)[0],
                pred.novelty(s, a)[0], pred.transition_prob(s, a, s, np.array([False]))[0])  # fmt: skip
        got = pred.score(t)
        if len(got) != 4 or not np.allclose([float(x) for x in got], [float(x) for x in want], rtol=1e-9, atol=0):
            raise _fail(pred, f"score({tuple(t)}) = {tuple(got)} must be (transition_prob, visits, novelty, "
                              f"probability of no change) = {want}")  # fmt: skip

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "model.bin"
        pred.save(path)
        loaded = type(pred).load(path)
        q = (np.array([1, 3, 3, 6], i64), np.array([0, 1, 1, 2], i64), np.array([2, 4, 5, 7], i64))
        if not np.allclose(loaded.prob(*q), pred.prob(*q)):
            raise _fail(pred, "load(save()) must give the same probabilities")
        if loaded.n_transitions != pred.n_transitions:
            raise _fail(pred, "load(save()) must keep n_transitions")
        data = path.read_bytes()
        for name, bad in [("truncated", data[: max(1, len(data) // 2)]), ("foreign", b"not a model file" * 8)]:
            bad_path = Path(tmp) / f"{name}.bin"
            bad_path.write_bytes(bad)
            try:
                type(pred).load(bad_path)
            except ValueError as exc:
                if str(bad_path) not in str(exc) and bad_path.name not in str(exc):
                    raise _fail(pred, f"the error for a {name} file must name the file: {exc}") from None
            else:
                raise _fail(pred, f"load() of a {name} file must raise ValueError")


# --- planner ---------------------------------------------------------------------------------


def small_chain_model(n_states: int = 6, n_actions: int = 2, reward: float = 1.0) -> PlanningModel:
    """A chain: action 1 moves right, action 0 stays; moving right from the last-but-one state
    ends the trial with ``reward``. Every (s, a) with s < n_states - 1 is known."""
    rs, ra, nxt, pr, rw, tm, indptr = [], [], [], [], [], [], [0]
    for s in range(n_states - 1):
        for a in range(n_actions):
            rs.append(s)
            ra.append(a)
            if a == 1:
                nxt.append(s + 1)
                last = s + 1 == n_states - 1
                rw.append(reward if last else 0.0)
                tm.append(last)
            else:
                nxt.append(s)
                rw.append(0.0)
                tm.append(False)
            pr.append(1.0)
            indptr.append(len(nxt))
    return PlanningModel(
        n_states, n_actions, np.array(rs, np.int64), np.array(ra, np.int64), np.array(indptr, np.int64),
        np.array(nxt, np.int64), np.array(pr), np.array(rw), np.array(tm, bool),
    )  # fmt: skip


def check_planner(make: Callable[[], Planner], *, gamma: float | None = None) -> None:
    """Check the :class:`~modlearn.interfaces.Planner` contract on :func:`small_chain_model`.

    ``make()`` must build a planner for 6 states and 2 actions with a discount ``gamma`` < 1
    (read from ``planner.config.gamma`` when present).
    """
    planner = make()
    if not isinstance(planner, Planner):
        raise _fail(planner, "is not a modlearn.Planner")
    g = gamma if gamma is not None else float(getattr(planner.config, "gamma", 0.9))
    model = small_chain_model()
    planner.plan(model)
    for s in range(5):
        q = planner.q_values(s)
        if q.shape != (2,):
            raise _fail(planner, f"q_values({s}) has shape {q.shape}, expected (2,)")
        expected = g ** (4 - s)
        if not np.isclose(q[1], expected, rtol=1e-3, atol=1e-4):
            raise _fail(planner, f"Q({s}, right) = {q[1]}, expected {expected} (eq. 3)")
        if planner.act(s, explore=False) != 1:
            raise _fail(planner, f"greedy act({s}) must move right")
    before = [planner.q_values(s).copy() for s in range(5)]
    planner.plan(model)
    after = [planner.q_values(s) for s in range(5)]
    if not all(np.allclose(x, y, atol=1e-6) for x, y in zip(before, after, strict=True)):
        raise _fail(planner, "re-planning on the same model must not change Q")
    twin = make()
    twin.plan(model)
    picks = [planner.act(s) for s in range(5) for _ in range(20)]
    twin_picks = [twin.act(s) for s in range(5) for _ in range(20)]
    if picks != twin_picks:
        raise _fail(planner, "two planners with the same seed must act the same")
    for p in (planner, twin):
        p.reseed(123)
    if [planner.act(s) for s in range(5) for _ in range(20)] != [twin.act(s) for s in range(5) for _ in range(20)]:
        raise _fail(planner, "reseed(seed) must restart the generator: two reseeded planners act the same")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "planner"
        if planner.save(path):
            loaded = make()
            loaded.load(path)
            for s in range(5):
                if not np.allclose(loaded.q_values(s), planner.q_values(s)):
                    raise _fail(planner, "load(save()) must give the same Q values")
        elif path.exists():
            raise _fail(planner, "save() wrote a file but returned False (the learner would not keep it)")


# --- gate ------------------------------------------------------------------------------------


def gate_input(
    prob: Any, visits: Any, *, transition: Transition | None = None, novelty: Any = None, stay_prob: Any = None
) -> GateInput:
    """A :class:`~modlearn.interfaces.GateInput` with every field set: the given per-module
    ``prob`` and ``visits``; by default the transition 0 --0--> 1 (no reward, not terminal), each
    module's novelty 1 / (visits + 1) (the :meth:`Predictor.novelty` default) and stay_prob 0."""
    prob = np.asarray(prob, dtype=float)
    visits = np.asarray(visits, dtype=float)
    return GateInput(
        transition=transition if transition is not None else Transition(0, 0, 1, 0.0, False),
        prob=prob,
        visits=visits,
        novelty=np.asarray(novelty, dtype=float) if novelty is not None else 1.0 / (visits + 1.0),
        stay_prob=np.asarray(stay_prob, dtype=float) if stay_prob is not None else np.zeros(len(prob)),
    )


def check_gate(make: Callable[[], Gate], *, steps: int = 60) -> None:
    """Check the :class:`~modlearn.interfaces.Gate` contract with two synthetic modules."""
    gate = make()
    if not isinstance(gate, Gate):
        raise _fail(gate, "is not a modlearn.Gate")
    gate.add_module()
    gate.add_module()
    if gate.n_modules != 2:
        raise _fail(gate, "n_modules must count the modules added (call super().add_module())")
    gate.begin_trial()
    gate.observe_truth(None)
    if gate.current() not in (0, 1):
        raise _fail(gate, "current() must be a module index")
    visits = np.array([50.0, 50.0])
    novelty = np.array([0.02, 0.02])

    def moves(k: int, p: Any, v: Any, nov: Any, *, end: bool = False) -> GateInput:
        """Step k of a trial walking 0 -> 1 -> ... (the last one terminal if ``end``)."""
        t = Transition(k % 20, k % 3, (k + 1) % 20, 1.0 if end else -0.002, end)
        return gate_input(p, v, transition=t, novelty=nov, stay_prob=np.array([0.05, 0.05]))

    decision = None
    for k in range(steps):
        decision = gate.step(moves(k, [0.02, 0.9], visits, novelty, end=k == steps - 1))
        if not isinstance(decision, GateDecision):
            raise _fail(gate, "step() must return a GateDecision")
    assert decision is not None
    if decision.selected != 1 or gate.current() != 1:
        raise _fail(gate, "after many steps where module 1 predicts far better, module 1 must be selected")
    if decision.all_bad:
        raise _fail(gate, "all_bad must be False while one module predicts well")
    doubt = gate.in_doubt()
    if doubt is not None and (np.asarray(doubt).shape != (2,) or np.asarray(doubt).dtype != bool):
        raise _fail(gate, "in_doubt() must be None or one bool per module")
    if np.asarray(decision.signal).shape != (2,):
        raise _fail(gate, "signal must have one entry per module")

    fired = False
    for _ in range(3):  # a gate may want the evidence of more than one trial
        gate.begin_trial()
        gate.observe_truth(None)
        for k in range(steps):
            fired |= gate.step(moves(k, [1e-4, 1e-4], visits, novelty)).all_bad
    if not fired:
        raise _fail(gate, "all_bad must become True when every experienced module predicts very badly "
                          "for three trials")  # fmt: skip

    fresh = make()
    fresh.add_module()
    fresh.add_module()
    fired = False
    for _ in range(3):
        fresh.begin_trial()
        fresh.observe_truth(None)
        for k in range(steps):
            fired |= fresh.step(moves(k, [1e-4, 1e-4], np.zeros(2), np.ones(2))).all_bad
    if fired:
        raise _fail(gate, "transitions no module has seen (visits 0) are state novelty and must not set all_bad")

    state = gate.state_dict()
    json.dumps(state)
    twin = make()
    twin.add_module()
    twin.add_module()
    twin.load_state_dict(state)
    if twin.current() != gate.current():
        raise _fail(gate, "load_state_dict(state_dict()) must restore the selection")
