"""Save/load of every built-in predictor, planner and gate round-trips exactly at the paper's full
size (61,952 states, 27 actions): after load, every method the learner calls gives identical
results, now and after more learning (property tests on random experience)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from modlearn.gates import BayesGate, FitGate, OracleGate, OracleStepGate, PaperGate, RLCDGate
from modlearn.interfaces import GateInput, Transition
from modlearn.io import FileFormatError, read_arrays, write_arrays
from modlearn_planner_dp import DPPlanner
from modlearn_predictor_counts import CountsPredictor
from modlearn_predictor_nn import NeuralPredictor

S, A = 61952, 27  # the simulator's state and action counts: (s*A+a)*S+s' passes 2**31
SETTINGS = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

# --- experience at the full size -----------------------------------------------------------------

#: rewards near one another (the moments must survive bit for bit), and any others
REWARDS = st.one_of(st.sampled_from([-0.5, -0.52, -0.48, 0.0, 1.0, -0.002]),
                    st.floats(-2.0, 2.0, allow_nan=False, width=64))  # fmt: skip


@st.composite
def experience(draw, max_batches: int = 4):
    """Batches of transitions over a few states anywhere in 0..S-1 (the top ones included), so
    that pairs and edges repeat."""
    pool = draw(st.lists(st.one_of(st.integers(0, S - 1), st.sampled_from([0, 1283, 1284, S - 2, S - 1])),
                         min_size=1, max_size=6, unique=True))  # fmt: skip
    acts = draw(st.lists(st.integers(0, A - 1), min_size=1, max_size=3, unique=True))
    row = st.tuples(st.sampled_from(pool), st.sampled_from(acts), st.sampled_from(pool), REWARDS, st.booleans())
    batches = draw(st.lists(st.lists(row, min_size=1, max_size=25), min_size=1, max_size=max_batches))
    return pool, acts, [tuple(np.array(col) for col in zip(*b, strict=True)) for b in batches]


def queries(pool, acts, rng):
    """(s, a, s', terminal, reward) to ask: every seen combination plus never-seen ones."""
    s = np.array([x for x in pool for _ in acts for _ in pool] + [int(rng.integers(S)) for _ in range(8)], np.int64)
    a = np.array([y for _ in pool for y in acts for _ in pool] + [int(rng.integers(A)) for _ in range(8)], np.int64)
    s2 = np.array([z for _ in pool for _ in acts for z in pool] + [int(rng.integers(S)) for _ in range(8)], np.int64)
    t = rng.random(len(s)) < 0.5
    r = rng.choice([-0.5, -0.51, 0.0, 1.0, 3.0], size=len(s))
    return s, a, s2, t, r


def assert_same_predictor(p, q, pool, acts, rng) -> None:
    """Every method the learner (and its planner) calls on a predictor, compared exactly."""
    s, a, s2, t, r = queries(pool, acts, rng)
    assert p.n_transitions == q.n_transitions
    for i in range(len(s)):  # the learner scores one transition at a time; batches of one ...
        assert p.score(Transition(s[i], a[i], s2[i], r[i], t[i])) == q.score(Transition(s[i], a[i], s2[i], r[i], t[i]))
        one = (s[i : i + 1], a[i : i + 1], s2[i : i + 1])
        assert p.prob(*one).tolist() == q.prob(*one).tolist()
        scored = (*one, t[i : i + 1], r[i : i + 1])  # with the reward, as the gate sees it
        assert p.transition_prob(*scored).tolist() == q.transition_prob(*scored).tolist()
        stay = (one[0], one[1], one[0], np.array([False]))  # the learner's P(the state stays the same)
        assert p.transition_prob(*stay).tolist() == q.transition_prob(*stay).tolist()
        assert p.visits(*one[:2]).tolist() == q.visits(*one[:2]).tolist()
        assert p.novelty(*one[:2]).tolist() == q.novelty(*one[:2]).tolist()
    # ... and batches of many
    assert p.prob(s, a, s2).tolist() == q.prob(s, a, s2).tolist()
    assert p.transition_prob(s, a, s2, t).tolist() == q.transition_prob(s, a, s2, t).tolist()
    assert p.visits(s, a).tolist() == q.visits(s, a).tolist()
    mp, mq = p.planning_model(), q.planning_model()
    for name in ("row_state", "row_action", "indptr", "next_state", "prob", "reward", "terminal", "row_visits"):
        x, y = getattr(mp, name), getattr(mq, name)
        assert (x is None and y is None) or (x.dtype == y.dtype and np.array_equal(x, y)), name
    ep, eq = p.experience(), q.experience()
    assert ep.keys() == eq.keys() and all(ep[k].dtype == eq[k].dtype and np.array_equal(ep[k], eq[k]) for k in ep)


@SETTINGS
@given(data=experience(), seed=st.integers(0, 2**32 - 1))
def test_counts_predictor_round_trips_exactly_at_full_size(tmp_path, data, seed):
    pool, acts, batches = data
    rng = np.random.default_rng(seed)
    p = CountsPredictor(n_states=S, n_actions=A, seed=seed)
    for b in batches[:-1] or batches:
        p.update(*b)
    p.save(tmp_path / "m.counts")
    q = CountsPredictor.load(tmp_path / "m.counts")
    assert_same_predictor(p, q, pool, acts, rng)
    p.update(*batches[-1])  # both keep learning the same way
    q.update(*batches[-1])
    assert_same_predictor(p, q, pool, acts, rng)


def test_counts_reward_moments_survive_past_state_1283(tmp_path):
    """The issue's case: the int32 log columns overflowed (s*A+a)*S+s' and float32 rewards were
    not bit-exact."""
    p = CountsPredictor(n_states=S, n_actions=A)
    for r in (-0.5, -0.52, -0.48):
        p.update([30000], [5], [30001], [r], [False])
    p.save(tmp_path / "m")
    q = CountsPredictor.load(tmp_path / "m")
    one = [30000], [5], [30001], [False], [-0.5]
    assert q.transition_prob(*one).tolist() == p.transition_prob(*one).tolist()
    assert p.transition_prob(*one)[0] == pytest.approx(0.75, abs=1e-3)


NN_SMALL = dict(embed_dim=2, hidden=8, layers=1, min_steps=2, max_steps=3, batch_size=16)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=experience(max_batches=3), seed=st.integers(0, 2**32 - 1), plan_rows=st.sampled_from(["visited_pairs", "visited_states"]))
def test_nn_predictor_round_trips_exactly_at_full_size(tmp_path, data, seed, plan_rows):
    pool, acts, batches = data
    rng = np.random.default_rng(seed)
    cfg = NeuralPredictor.Config(**NN_SMALL, plan_rows=plan_rows)
    p = NeuralPredictor(cfg, n_states=S, n_actions=A, seed=seed % 1000, state_shape=(11, 11, 8, 8, 8))  # the sim's
    for b in batches[:-1] or batches:
        p.update(*b)
    p.save(tmp_path / "m.nn")
    q = NeuralPredictor.load(tmp_path / "m.nn")
    assert (q.train_steps, q.last_loss) == (p.train_steps, p.last_loss)
    assert_same_predictor(p, q, pool, acts, rng)
    p.update(*batches[-1])  # the same mini-batches, the same optimiser state: the same network
    q.update(*batches[-1])
    assert q.last_loss == p.last_loss
    assert_same_predictor(p, q, pool, acts, rng)


@SETTINGS
@given(data=experience(), seed=st.integers(0, 2**32 - 1), epsilon_visits=st.sampled_from([None, 5.0]),
       unknown=st.sampled_from(["value", "optimistic"]))  # fmt: skip
def test_dp_planner_round_trips_exactly_at_full_size(tmp_path, data, seed, epsilon_visits, unknown):
    pool, acts, batches = data
    model = CountsPredictor(n_states=S, n_actions=A)
    for b in batches[:-1] or batches:
        model.update(*b)
    cfg = DPPlanner.Config(gamma=0.95, epsilon=0.3, epsilon_visits=epsilon_visits, unknown=unknown)
    p = DPPlanner(cfg, n_states=S, n_actions=A, seed=seed)
    p.plan(model.planning_model())
    p.act(pool[0])  # the generator has moved
    write_arrays(tmp_path / "dp", "test", 1, {}, p.state_dict())  # as the learner keeps it
    q = DPPlanner(cfg, n_states=S, n_actions=A, seed=seed + 1)
    q.load_state_dict(read_arrays(tmp_path / "dp", "test", 1).arrays)
    states = sorted(set(pool) | {0, S - 1})

    def same() -> None:
        assert np.array_equal(p.V, q.V)
        for x in states:
            assert p.q_values(x).tolist() == q.q_values(x).tolist()
            assert p.epsilon(x) == q.epsilon(x)
        assert [p.act(x) for x in states * 3] == [q.act(x) for x in states * 3]  # the generator too
        assert [p.act(x, explore=False) for x in states] == [q.act(x, explore=False) for x in states]

    same()
    for planner in (p, q):  # what the learner does at a trial's start
        planner.reseed(seed)
    same()
    model.update(*batches[-1])  # a warm re-plan from the loaded values is the same re-plan
    p.plan(model.planning_model())
    q.plan(model.planning_model())
    assert p.stats["sweeps"] == q.stats["sweeps"]
    same()


# --- gates ------------------------------------------------------------------------------------

GATES = {
    "fit": lambda: FitGate(FitGate.Config(window=4, min_trials=1, min_known=1, alarm_llr=2.0, state_changes=True)),
    "paper": lambda: PaperGate(PaperGate.Config(window=3, min_trials=0, min_evidence=1)),
    "bayes": lambda: BayesGate(BayesGate.Config(min_trials=1, min_known=1, decide=0.6)),
    "rlcd": lambda: RLCDGate(RLCDGate.Config(e_min=-0.05)),
    "oracle": lambda: OracleGate(),
    "oracle_step": lambda: OracleStepGate(),
}
POLICIES = ["block_left", "block_right", "random"]


@st.composite
def gate_trials(draw):
    """Trials of gate inputs for up to 4 modules; a module is added where a step asks for one
    (as the learner does) or at a random step."""
    trials = []
    for _ in range(draw(st.integers(1, 6))):
        steps = []
        for _ in range(draw(st.integers(1, 8))):
            steps.append(dict(
                prob=draw(st.lists(st.floats(1e-6, 1.0), min_size=4, max_size=4)),
                visits=draw(st.lists(st.integers(0, 12), min_size=4, max_size=4)),
                novelty=draw(st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4)),
                stay=draw(st.lists(st.floats(0.0, 0.99), min_size=4, max_size=4)),
                transition=draw(st.tuples(st.integers(0, 3), st.integers(0, 2), st.integers(0, 3))),
                reward=draw(st.sampled_from([0.0, 1.0, -0.002])), terminal=draw(st.booleans()),
                add=draw(st.booleans()) and draw(st.booleans()),
            ))  # fmt: skip
        trials.append((draw(st.sampled_from(POLICIES)), steps))
    return trials


def run_gate(gate, trials) -> list:
    """Drive ``gate`` as the learner does; return every answer it gave."""
    out = []
    for policy, steps in trials:
        gate.begin_trial()
        gate.observe_truth(policy)
        out.append(("current", gate.current()))
        for st_ in steps:
            n = gate.n_modules
            obs = GateInput(transition=Transition(*st_["transition"], st_["reward"], st_["terminal"]),
                            prob=np.array(st_["prob"][:n]), visits=np.array(st_["visits"][:n]),
                            novelty=np.array(st_["novelty"][:n]), stay_prob=np.array(st_["stay"][:n]))  # fmt: skip
            d = gate.step(obs)
            sig = None if d.signal is None else np.asarray(d.signal).tolist()
            out.append((d.selected, d.all_bad, sig))
            if (d.all_bad or st_["add"]) and gate.n_modules < 4:
                gate.add_module()
        out.append(answers(gate))
    return out


def answers(gate) -> tuple:
    """What the learner asks a gate between steps."""
    w = gate.weights() if isinstance(gate, BayesGate) else None
    doubt = gate.in_doubt()
    extra = gate.p_new() if isinstance(gate, BayesGate) else None
    return (gate.current(), None if w is None else w.tolist(), None if doubt is None else doubt.tolist(), extra)


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(sorted(GATES)), before=gate_trials(), after=gate_trials(), n0=st.integers(1, 3))
def test_gates_round_trip_exactly_through_json(kind, before, after, n0):
    gate = GATES[kind]()
    for _ in range(n0):
        gate.add_module()
    run_gate(gate, before)
    saved = json.loads(json.dumps(gate.state_dict()))  # through JSON, as agent.json stores it
    twin = GATES[kind]()
    for _ in range(gate.n_modules):  # the learner adds the checkpoint's modules, then loads
        twin.add_module()
    twin.load_state_dict(saved)
    assert answers(twin) == answers(gate)
    assert json.loads(json.dumps(twin.state_dict())) == saved
    assert run_gate(twin, after) == run_gate(gate, after)
    assert json.loads(json.dumps(twin.state_dict())) == json.loads(json.dumps(gate.state_dict()))


@pytest.mark.parametrize("kind", sorted(GATES))
def test_gate_state_with_a_wrong_field_is_refused_naming_it(kind):
    gate = GATES[kind]()
    for _ in range(2):
        gate.add_module()
    state = json.loads(json.dumps(gate.state_dict()))
    cases = [({**state, "selected": 9}, "selected"), ({**state, "n_modules": "x"}, "n_modules"), ({}, "")]
    if "fit" in state:
        cases.append(({**state, "fit": {**state["fit"], "coverage": [0.5]}}, "fit.coverage"))
    for bad, field in cases:
        twin = GATES[kind]()
        with pytest.raises(ValueError, match=field or None):
            twin.load_state_dict(bad)


# --- the container ------------------------------------------------------------------------------


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(arrays=st.dictionaries(st.text("abcdefgh_", min_size=1, max_size=6),
                              st.sampled_from(["<i8", "<i4", "<u2", "|u1", "<f8", "<f4", "|b1"]).flatmap(
                                  lambda dt: st.lists(st.integers(0, 5), min_size=0, max_size=3).map(
                                      lambda shape: np.arange(math.prod(shape)).astype(dt).reshape(shape))),
                              max_size=4),
       meta=st.dictionaries(st.text(min_size=1, max_size=5), st.one_of(st.integers(), st.floats(allow_nan=False), st.text(max_size=5)), max_size=3))  # fmt: skip
def test_container_round_trips_and_names_the_file_of_any_damage(tmp_path, arrays, meta):
    path = tmp_path / "c.bin"
    write_arrays(path, "test-format", 3, meta, arrays)
    got = read_arrays(path, "test-format", 3)
    assert got.meta == meta and got.arrays.keys() == arrays.keys()
    for k, v in arrays.items():
        assert got.arrays[k].dtype == v.dtype.newbyteorder("=") and got.arrays[k].shape == v.shape
        assert np.array_equal(got.arrays[k], v)
    data = path.read_bytes()
    for blob, word in [(data[:-3], "truncated"), (data + b"x", "trailing"), (b"", "truncated"),
                       (data[:20] + bytes([data[20] ^ 1]) + data[21:], "")]:  # fmt: skip
        path.write_bytes(blob)
        with pytest.raises(FileFormatError, match=word or None) as exc:
            read_arrays(path, "test-format", 3)
        assert str(path) in str(exc.value)
    write_arrays(path, "test-format", 2, meta, arrays)
    with pytest.raises(FileFormatError, match="version 2"):
        read_arrays(path, "test-format", 3)
    with pytest.raises(FileFormatError, match="other-format"):
        read_arrays(path, "other-format", 2)
