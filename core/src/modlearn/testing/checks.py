"""The contract checks. Each takes a factory, so it can build fresh instances: a zero-argument one,
but for :func:`check_drive`, whose factory takes the :class:`~modlearn.hardware.SimClock` to run on."""

from __future__ import annotations

import json
import math
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from modlearn.hardware import (
    ZERO,
    ActionMap,
    Actuated,
    BodyVelocity,
    Drivable,
    Drive,
    DriveLimits,
    DriveStatus,
    HardwareComponent,
    HardwareError,
    Health,
    LifecycleError,
    LifecycleState,
    Observation,
    Perception,
    SafeDrive,
    SimClock,
    within_limits,
)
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


def _outcome(env: Environment, info: Any) -> tuple[Outcome, str | None]:
    """``info``'s outcome and detail, checked: an :class:`Outcome` and, if given, a ``str``."""
    try:
        outcome = Outcome(info["outcome"])
    except (KeyError, TypeError, ValueError):
        raise _fail(env, f"info['outcome'] must be a modlearn.Outcome, got {info.get('outcome')!r}") from None
    detail = info.get("outcome_detail")
    if detail is not None and not isinstance(detail, str):
        raise _fail(env, f"info['outcome_detail'] must be a str, got {detail!r}")
    return outcome, detail


def _run_trial(env: Environment, seed: int, actions: list[int], opponent: str | None) -> list[tuple]:
    options = {"opponent_policy": opponent} if opponent else None
    s, info = env.reset(seed=seed, options=options)
    out = [(s, 0.0, False, False, *_outcome(env, info))]
    for a in actions:
        s, r, term, trunc, info = env.step(a)
        out.append((s, r, term, trunc, *_outcome(env, info)))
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
    shape = env.state_shape
    if (not isinstance(shape, tuple) or not shape or not all(isinstance(n, int) and n >= 1 for n in shape)
            or math.prod(shape) != env.n_states):  # fmt: skip
        raise _fail(env, f"'state_shape' must be a tuple of positive ints whose product is n_states, got {shape!r}")
    if isinstance(env, Drivable):
        actions = env.action_map()
        if not isinstance(actions, ActionMap) or actions.n_actions != env.n_actions:
            raise _fail(env, "action_map() must be a modlearn.hardware.ActionMap with one velocity per action")

    state, info = env.reset(seed=seed)
    if not isinstance(state, int | np.integer) or not 0 <= int(state) < env.n_states:
        raise _fail(env, f"reset() state {state!r} is not an int in range(n_states)")
    if not isinstance(info, dict) or "outcome" not in info or "opponent_policy" not in info:
        raise _fail(env, "reset() info must be a dict with 'outcome' and 'opponent_policy'")
    if _outcome(env, info)[0] is not Outcome.NONE:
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
    if any(row[4] is not Outcome.NONE for row in first[:-1]):
        raise _fail(env, "the outcome must be Outcome.NONE until the trial ends")
    if end[2] and end[4] not in (Outcome.SUCCESS, Outcome.FAILURE):
        raise _fail(env, "a terminated trial must report Outcome.SUCCESS or Outcome.FAILURE")
    if end[3] and not end[2] and end[4] is not Outcome.TIMEOUT:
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
    (read from ``planner.config.gamma`` when present). A ``state_dict()`` that is not None must
    survive :func:`modlearn.io.write_arrays` / ``read_arrays``, restore the same Q and acting in a
    fresh planner, and without any one of its arrays be refused with a ``ValueError`` naming it.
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
    state = planner.state_dict()
    if state is None:
        return
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, np.ndarray) and v.dtype.kind in "biuf" for k, v in state.items()
    ):
        raise _fail(planner, "state_dict() must be None or a dict of named bool, integer or float numpy arrays")
    from modlearn.io import read_arrays, write_arrays

    with tempfile.TemporaryDirectory() as tmp:  # through a file, as the learner keeps it
        path = Path(tmp) / "planner"
        write_arrays(path, "check_planner", 1, {}, state)
        state = read_arrays(path, "check_planner", 1).arrays
    loaded = make()
    try:
        loaded.load_state_dict(state)
    except ValueError as exc:
        raise _fail(planner, f"load_state_dict() refused what state_dict() gave: {exc}") from None
    if not all(np.array_equal(loaded.q_values(s), planner.q_values(s)) for s in range(5)):
        raise _fail(planner, "load_state_dict(state_dict()) must give the same Q values")
    for p in (planner, loaded):
        p.reseed(7)
    if [planner.act(s) for s in range(5) for _ in range(20)] != [loaded.act(s) for s in range(5) for _ in range(20)]:
        raise _fail(planner, "a planner restored by load_state_dict(state_dict()) must act like the original")
    for name in sorted(state):
        try:
            make().load_state_dict({k: v for k, v in state.items() if k != name})
        except ValueError as exc:
            if name not in str(exc):
                raise _fail(planner, f"load_state_dict() of a state without '{name}' raised ValueError({exc!r}), "
                            f"which does not name '{name}'") from None  # fmt: skip
        else:
            raise _fail(planner, f"load_state_dict() of a state without '{name}' must raise ValueError naming it")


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


# --- hardware: the lifecycle -----------------------------------------------------------------

_ON_GRAPH = {
    LifecycleState.UNCONFIGURED: ("configure",),
    LifecycleState.INACTIVE: ("activate", "cleanup"),
    LifecycleState.ACTIVE: ("deactivate",),
}


def _expect_state(c: HardwareComponent, state: LifecycleState, after: str) -> None:
    if c.lifecycle is not state:
        raise _fail(c, f"after {after} the lifecycle must be {state.value}, not {c.lifecycle.value}")


def _check_off_graph(c: HardwareComponent) -> None:
    """Every transition not on the lifecycle graph from the current state raises LifecycleError
    and leaves the state as it was."""
    state = c.lifecycle
    for name in ("configure", "activate", "deactivate", "cleanup"):
        if name in _ON_GRAPH[state]:
            continue
        try:
            getattr(c, name)()
        except LifecycleError:
            pass
        else:
            raise _fail(c, f"{name}() in state {state.value} must raise LifecycleError (not on the lifecycle graph)")
        _expect_state(c, state, f"a refused {name}()")


def _check_close(c: HardwareComponent) -> None:
    c.close()
    _expect_state(c, LifecycleState.UNCONFIGURED, "close()")
    c.close()  # safe twice
    _expect_state(c, LifecycleState.UNCONFIGURED, "a second close()")


# --- drive -----------------------------------------------------------------------------------

#: floats a velocity command may hold: the non-finite ones must be refused, the huge and odd
#: finite ones limited before they reach the device
ADVERSARIAL_FLOATS = (math.nan, math.inf, -math.inf, 1e308, -1e308, 1.7976931348623157e308, 5e-324, -0.0)


def adversarial_velocities(n_random: int = 40, seed: int = 0) -> list[BodyVelocity]:
    """Velocity commands built from :data:`ADVERSARIAL_FLOATS`: each value alone in each
    component, all three components at once, and ``n_random`` seeded mixes with ordinary values."""
    out = []
    for v in ADVERSARIAL_FLOATS:
        out += [BodyVelocity(v, 0.0, 0.0), BodyVelocity(0.0, v, 0.0), BodyVelocity(0.0, 0.0, v),
                BodyVelocity(v, -v, v)]  # fmt: skip
    pool = ADVERSARIAL_FLOATS + (0.0, 0.3, -0.5, 2.0, -40.0)
    rng = np.random.default_rng(seed)
    out += [BodyVelocity(*(float(pool[i]) for i in rng.integers(0, len(pool), size=3))) for _ in range(n_random)]
    return out


class _DriveProbe:
    """One drive on simulated time: cycles, and what reached the device after each."""

    def __init__(self, drive: Drive, clock: SimClock, sent: Callable[[], Any] | None, dt: float, tol: float) -> None:
        self.drive, self.clock, self.sent, self.dt, self.tol = drive, clock, sent, dt, tol
        limits = getattr(drive.config, "limits", None)
        self.limits = limits if isinstance(limits, DriveLimits) else None
        speed = 0.2 if self.limits is None else min(0.2, self.limits.max_speed / 4)
        self.v0 = BodyVelocity(speed, 0.0, 0.0)
        accel = 3.0 if self.limits is None else self.limits.max_accel
        self.settle = math.ceil(speed / accel / dt) + 5  # cycles to reach v0 from rest

    def fail(self, promise: str) -> AssertionError:
        return _fail(self.drive, promise)

    def status(self) -> DriveStatus:
        st = self.drive.status()
        if not isinstance(st, DriveStatus):
            raise self.fail(f"status() must return a DriveStatus, got {type(st).__name__}")
        if not isinstance(st.health, Health) or not isinstance(st.estop, bool):
            raise self.fail("status().health must be a Health and status().estop a bool")
        od = st.odometry
        values = (*st.wheel_speeds, *st.wheel_commands, od.x, od.y, od.theta, *od.velocity.as_tuple())
        if not all(math.isfinite(float(v)) for v in values):
            raise self.fail(f"status() must hold finite wheel speeds, wheel commands and odometry, got {st}")
        return st

    def observe(self) -> tuple[float, float, float]:
        """One camera period later, after read(now): the velocity that reached the device."""
        self.clock.advance(self.dt)
        self.drive.read(self.clock())
        got = self.sent() if self.sent is not None else self.drive.status().odometry.velocity
        v = got.as_tuple() if isinstance(got, BodyVelocity) else (0.0, 0.0, 0.0) if got is None else tuple(got)
        v = tuple(float(x) for x in v)
        if not all(math.isfinite(x) for x in v):
            raise self.fail(f"a non-finite velocity {v} reached the device")
        if self.limits is not None and not within_limits(v, self.limits, rel=self.tol):  # type: ignore[arg-type]
            raise self.fail(f"the velocity {v} reached the device, outside config.limits "
                            f"(max_speed {self.limits.max_speed}, max_omega {self.limits.max_omega})")  # fmt: skip
        return v  # type: ignore[return-value]

    def cycle(self, velocity: BodyVelocity | None = None, *, kick: bool = False) -> tuple[float, float, float]:
        """observe, then command ``velocity`` (None: no command) and write(now)."""
        v = self.observe()
        if velocity is not None:
            self.drive.command(velocity, kick=kick)
        self.drive.write(self.clock())
        self.status()
        return v

    def run(self, velocity: BodyVelocity | None, n: int | None = None, **kw: Any) -> tuple[float, float, float]:
        for _ in range((n or self.settle) - 1):
            self.cycle(velocity, **kw)
        return self.cycle(velocity, **kw)

    def moving(self, v: tuple[float, float, float]) -> bool:
        return v[0] >= 0.5 * self.v0.vx

    def expect_moving(self, v: tuple[float, float, float], promise: str) -> None:
        if not self.moving(v):
            raise self.fail(f"{promise}: the device got {v} after commanding {self.v0.as_tuple()}")

    def expect_stopped(self, v: tuple[float, float, float], promise: str) -> None:
        if max(abs(x) for x in v) > 1e-6:
            raise self.fail(f"{promise}: the device got {v}")

    def write_refused(self, when: str) -> None:
        try:
            self.drive.write(self.clock())
        except LifecycleError:
            return
        raise self.fail(f"write() {when} must raise LifecycleError: nothing reaches the device before activate()")


def check_drive(
    make: Callable[[SimClock], Drive],
    *,
    sent: Callable[[], Any] | None = None,
    dt: float = 0.02,
    tol: float = 1e-6,
) -> None:
    """Check the :class:`~modlearn.hardware.Drive` contract (and :class:`~modlearn.hardware.SafeDrive`'s,
    for a drive built on it) on simulated time.

    ``make(clock)`` is called once and must build an unconfigured drive whose time is ``clock``
    (a :class:`~modlearn.hardware.SimClock`; the check passes ``now = clock()`` to ``read`` and
    ``write`` and advances it by ``dt`` per cycle), talking to a simulated device on that clock.
    What reached the device is ``sent()`` after each ``read`` (a :class:`BodyVelocity` or
    ``(vx, vy, omega)`` decoded from what the device last received; ``None``: nothing yet),
    by default ``status().odometry.velocity`` (right for a device that moves as commanded).
    It must be finite and, when ``config.limits`` is a :class:`DriveLimits`, inside the limits
    (up to the relative ``tol``: the wire's rounding). The watchdog's timeout is
    ``config.watchdog_s``; a drive with ``supervise(now)`` gets it every ``watchdog_s / 4``
    while the control loop is stalled, as its transport thread would call it.
    """
    clock = SimClock(100.0)
    drive = make(clock)
    if not isinstance(drive, Drive):
        raise _fail(drive, "is not a modlearn.hardware.Drive")
    watchdog_s = getattr(drive.config, "watchdog_s", None)
    if not isinstance(watchdog_s, float | int) or not 0 < watchdog_s < math.inf:
        raise _fail(drive, "config.watchdog_s must be a positive number of seconds (the host watchdog)")
    safe = isinstance(drive, SafeDrive)
    probe = _DriveProbe(drive, clock, sent, dt, tol)
    try:
        _drive_lifecycle(probe, safe)
        _drive_commands(probe)
        _drive_stops(probe, safe)
        _drive_watchdog(probe, float(watchdog_s), safe)
        _check_close(drive)
        drive.configure()
        drive.activate()
        _expect_state(drive, LifecycleState.ACTIVE, "close(), configure() and activate() (the lifecycle again)")
        probe.status()
        drive.deactivate()
        drive.cleanup()
        _expect_state(drive, LifecycleState.UNCONFIGURED, "deactivate() and cleanup()")
    finally:
        drive.close()


def _drive_lifecycle(p: _DriveProbe, safe: bool) -> None:
    d = p.drive
    _expect_state(d, LifecycleState.UNCONFIGURED, "construction")
    _check_off_graph(d)
    p.write_refused("before configure()")
    d.configure()
    _expect_state(d, LifecycleState.INACTIVE, "configure()")
    _check_off_graph(d)
    p.status()
    try:
        d.command(p.v0)  # a drive may refuse it (LifecycleError) or keep it: it must not be sent
    except LifecycleError:
        pass
    p.write_refused("while INACTIVE")
    d.activate()
    _expect_state(d, LifecycleState.ACTIVE, "activate()")
    _check_off_graph(d)
    if safe:
        p.expect_stopped(p.run(None, 5), "a target commanded before activate() must not move the drive after it "
                                         "(SafeDrive's on_activate starts with _rearm())")  # fmt: skip
    p.expect_moving(p.run(p.v0), "the drive must move on command() (if it does, pass sent= to show what "
                                 "reaches the device)")  # fmt: skip


def _drive_commands(p: _DriveProbe) -> None:
    d = p.drive
    for v in adversarial_velocities():
        if v.is_finite():
            d.command(v)
        else:
            try:
                d.command(v)
            except ValueError:
                pass
            else:
                raise p.fail(f"command({v}) must raise ValueError (a non-finite value)")
        p.cycle()
    p.expect_moving(p.run(p.v0), "the drive must move on command() after the adversarial commands")
    try:
        d.command(BodyVelocity(math.nan, 0.0, 0.0))
    except ValueError:
        pass
    else:
        raise p.fail("command(BodyVelocity(nan, 0, 0)) must raise ValueError")
    p.expect_moving(p.run(None), "a refused command must leave the previous target in place")


def _drive_stops(p: _DriveProbe, safe: bool) -> None:
    d = p.drive
    d.stop()
    p.expect_stopped(p.observe(), "stop() must send zero velocity at once (before the next write)")
    p.expect_stopped(p.run(None, 5), "stop() must leave the drive stopped until the next command")
    p.expect_moving(p.run(p.v0), "after stop() a new command must move the drive again (stop() is not latched)")

    kicks = p.status().kicks
    d.estop("check_drive")
    p.expect_stopped(p.observe(), "estop() must send zero velocity at once (before the next write)")
    if not p.status().estop:
        raise p.fail("status().estop must be True after estop()")
    p.expect_stopped(p.run(p.v0, kick=True), "a latched e-stop must keep the drive stopped whatever is commanded")
    if p.status().kicks != kicks:
        raise p.fail("no kick may fire while e-stopped")
    try:
        d.clear_estop()
    except LifecycleError:
        pass
    else:
        raise p.fail("clear_estop() while ACTIVE must raise LifecycleError")
    if not p.status().estop:
        raise p.fail("a refused clear_estop() must leave the e-stop latched")
    d.deactivate()
    if safe:
        try:
            d.activate()
        except (LifecycleError, HardwareError):
            pass
        else:
            raise p.fail("activate() with the e-stop latched must be refused (clear_estop() first)")
        _expect_state(d, LifecycleState.INACTIVE, "a refused activate()")
    if not p.status().estop:
        raise p.fail("the e-stop must stay latched through deactivate()")
    d.clear_estop()
    if p.status().estop:
        raise p.fail("clear_estop() while INACTIVE must release the e-stop")
    d.activate()
    p.expect_moving(p.run(p.v0), "after clear_estop() and activate() the drive must move on command() again")


def _drive_watchdog(p: _DriveProbe, watchdog_s: float, safe: bool) -> None:
    d = p.drive
    supervise = getattr(d, "supervise", None)
    end = p.clock() + 2 * watchdog_s
    while p.clock() < end:  # the control loop stalls: no write
        p.clock.advance(watchdog_s / 4)
        if callable(supervise):
            supervise(p.clock())
    p.expect_stopped(p.observe(), f"the watchdog must stop the drive when no write() came for watchdog_s "
                                  f"({watchdog_s} s)")  # fmt: skip
    if safe and p.status().counters.get("watchdog_trips", 0) < 1:
        raise p.fail("a watchdog stop must be counted in status().counters['watchdog_trips']")


# --- perception ------------------------------------------------------------------------------


def _check_observation(p: Perception, obs: Any, where: str) -> Observation:
    if not isinstance(obs, Observation):
        raise _fail(p, f"{where} must return an Observation, got {type(obs).__name__}")
    s = obs.state
    if isinstance(s, bool | np.bool_) or not isinstance(s, int | np.integer) or not 0 <= int(s) < p.n_states:
        raise _fail(p, f"{where}: state {s!r} is not an int in range(n_states) = range({p.n_states})")
    if not isinstance(obs.raw, Mapping) or not isinstance(obs.info, Mapping):
        raise _fail(p, f"{where}: raw and info must be mappings")
    if not all(isinstance(x, bool | np.bool_) for x in (obs.kick_ready, obs.done)):
        raise _fail(p, f"{where}: kick_ready and done must be bools")
    if not isinstance(obs.stamp, float | int) or not math.isfinite(obs.stamp):
        raise _fail(p, f"{where}: stamp {obs.stamp!r} must be a finite time in seconds")
    return obs


def check_perception(
    make: Callable[[], Perception], *, n_states: int | None = None, frames: int = 30, dt: float = 0.033, seed: int = 0
) -> None:
    """Check the :class:`~modlearn.hardware.Perception` contract.

    ``make()`` must build an unconfigured perception (for ``n_states`` states, when given). The
    check runs the lifecycle, ``reset(seed=seed)`` and ``frames`` cycles of ``read(now)`` and
    ``observe()`` on a :class:`~modlearn.hardware.SimClock` advanced by ``dt`` (an
    :class:`~modlearn.hardware.Actuated` perception first gets ``actuate(ZERO, 0, dt)``), starting
    an episode again with ``reset`` when an observation is ``done``.
    """
    p = make()
    if not isinstance(p, Perception):
        raise _fail(p, "is not a modlearn.hardware.Perception")
    n = getattr(p, "n_states", None)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise _fail(p, "'n_states' must be a positive int")
    if n_states is not None and n != n_states:
        raise _fail(p, f"n_states is {n}, configured {n_states}")
    try:
        _expect_state(p, LifecycleState.UNCONFIGURED, "construction")
        _check_off_graph(p)
        p.configure()
        _expect_state(p, LifecycleState.INACTIVE, "configure()")
        _check_off_graph(p)
        p.activate()
        _expect_state(p, LifecycleState.ACTIVE, "activate()")
        _check_off_graph(p)
        _perception_frames(p, frames, dt, seed)
        _check_close(p)
        p.configure()
        p.activate()
        _check_observation(p, p.reset(seed=seed), "reset() after the lifecycle ran again")
    finally:
        p.close()


def _perception_frames(p: Perception, frames: int, dt: float, seed: int) -> None:
    clock = SimClock()
    obs = _check_observation(p, p.reset(seed=seed), "reset()")
    stamp = obs.stamp
    for k in range(frames):
        clock.advance(dt)
        if isinstance(p, Actuated):
            p.actuate(ZERO, 0, dt)
        p.read(clock())
        obs = _check_observation(p, p.observe(), "observe()")
        again = p.observe()
        if again is not obs and (again.state, again.stamp, again.done) != (obs.state, obs.stamp, obs.done):
            raise _fail(p, "observe() must return the observation of the last read(): twice the same without a read")
        if obs.stamp < stamp:
            raise _fail(p, f"observation stamps must not go back ({obs.stamp} after {stamp})")
        stamp = obs.stamp
        if obs.done:
            obs = _check_observation(p, p.reset(seed=seed + k + 1), "reset() after a done observation")
            stamp = obs.stamp
