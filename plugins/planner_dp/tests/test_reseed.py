"""reseed() builds its generator when first used: what is drawn is what numpy's default_rng of
the last seed draws, however many reseeds came before and whether or not one was used."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from modlearn_planner_dp import DPPlanner


@settings(max_examples=60, deadline=None)
@given(seeds=st.lists(st.tuples(st.integers(0, 2**63 - 1), st.booleans()), min_size=1, max_size=5))
def test_the_generator_of_the_last_reseed_is_numpy_s(seeds):
    planner = DPPlanner(n_states=4, n_actions=3, seed=1)
    for seed, used in seeds:
        planner.reseed(seed)
        if used:
            planner.rng.random()
    seed, used = seeds[-1]
    want = np.random.default_rng(seed)
    if used:
        want.random()
    assert planner.rng.bit_generator.state == want.bit_generator.state
    words = planner.state_dict()["rng"]
    twin = DPPlanner(n_states=4, n_actions=3, seed=2)
    twin.load_state_dict(planner.state_dict())
    assert np.array_equal(twin.state_dict()["rng"], words)
    assert twin.rng.integers(1 << 30) == want.integers(1 << 30)
