"""score() is transition_prob, visits, novelty and the probability of no change, bit for bit."""

import importlib.util
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from modlearn import Predictor, Transition
from modlearn_predictor_counts import CountsPredictor

S, A = 6, 3

# the pure-Python score() the kernel replaced (tests run with --import-mode=importlib: load it by path)
_spec = importlib.util.spec_from_file_location("score_oracle", Path(__file__).with_name("score_oracle.py"))
score_oracle = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(score_oracle)


@settings(max_examples=60, deadline=None)
@given(
    data=st.lists(st.tuples(st.integers(0, S - 1), st.integers(0, A - 1), st.integers(0, S - 1),
                            st.sampled_from([0.0, 1.0, -0.002, 0.5]), st.booleans()), max_size=40),
    query=st.tuples(st.integers(0, S - 1), st.integers(0, A - 1), st.integers(0, S - 1),
                    st.floats(-2.0, 2.0), st.booleans()),
    prior=st.sampled_from(["dirichlet", "floor"]),
)  # fmt: skip
def test_score_is_the_four_calls_exactly(data, query, prior):
    pred = CountsPredictor(CountsPredictor.Config(prior=prior), n_states=S, n_actions=A)
    if data:
        pred.update(*(np.array(col) for col in zip(*data, strict=True)))
    t = Transition(*query)
    assert pred.score(t) == Predictor.score(pred, t)  # the base's default: the four methods, batches of one


@settings(max_examples=300, deadline=None)
@given(
    n_states=st.integers(1, 40),
    n_actions=st.integers(1, 5),
    data=st.data(),
    prior=st.sampled_from(["dirichlet", "floor"]),
    prior_mass=st.floats(1e-3, 50.0),
    reward_scale=st.floats(1e-4, 3.0),
)
def test_score_kernel_equals_the_python_formulas(n_states, n_actions, data, prior, prior_mass, reward_scale):
    """kernels.score against the pure-Python score() it replaced (score_oracle.py), float for float,
    over table sizes, priors, reward scales, any finite rewards and repeated batches."""
    floor = data.draw(st.floats(1e-9, 0.99 / n_states), label="floor")
    cfg = CountsPredictor.Config(prior=prior, prior_mass=prior_mass, floor=floor, reward_scale=reward_scale)
    pred = CountsPredictor(cfg, n_states=n_states, n_actions=n_actions)
    rewards = st.floats(-1e6, 1e6, allow_nan=False) | st.sampled_from([0.0, 1.0, -0.002, 0.5])
    row = st.tuples(st.integers(0, n_states - 1), st.integers(0, n_actions - 1), st.integers(0, n_states - 1),
                    rewards, st.booleans())  # fmt: skip
    for batch in data.draw(st.lists(st.lists(row, max_size=30), max_size=4), label="batches"):
        if batch:
            pred.update(*(np.array(col) for col in zip(*batch, strict=True)))
        for q in data.draw(st.lists(row, min_size=1, max_size=8), label="queries"):
            t = Transition(*q)
            got, want = pred.score(t), score_oracle.score(pred, t)
            assert got == want, (t, got, want)
            assert all(type(x) is float for x in got)


@settings(max_examples=40, deadline=None)
@given(
    batches=st.lists(st.lists(st.tuples(st.integers(0, S - 1), st.integers(0, A - 1), st.integers(0, S - 1),
                                        st.sampled_from([0.0, 1.0, -0.002, 0.5]), st.booleans()), min_size=1,
                              max_size=20), min_size=1, max_size=3),
    queries=st.lists(st.tuples(st.integers(0, S - 1), st.integers(0, A - 1), st.integers(0, S - 1),
                               st.floats(-2.0, 2.0), st.booleans()), min_size=1, max_size=6),
)  # fmt: skip
def test_score_follows_the_tables_through_updates_and_loading(batches, queries):
    """score() reads the tables as they are: after each update, and in a predictor loaded from
    a file, it equals the four calls."""
    import tempfile

    pred = CountsPredictor(n_states=S, n_actions=A)
    for batch in batches:
        for q in queries:  # scored before the update too
            pred.score(Transition(*q))
        pred.update(*(np.array(col) for col in zip(*batch, strict=True)))
        for q in queries:
            assert pred.score(Transition(*q)) == Predictor.score(pred, Transition(*q))
    with tempfile.TemporaryDirectory() as tmp:
        pred.save(Path(tmp) / "m")
        loaded = CountsPredictor.load(Path(tmp) / "m")
    for q in queries:
        assert loaded.score(Transition(*q)) == pred.score(Transition(*q))
