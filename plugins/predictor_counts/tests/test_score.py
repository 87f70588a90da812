"""score() is transition_prob, visits, novelty and the probability of no change, bit for bit."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from modlearn import Predictor, Transition
from modlearn_predictor_counts import CountsPredictor

S, A = 6, 3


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
