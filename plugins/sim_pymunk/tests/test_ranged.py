"""Environment ``pymunk_passing_ranged``: the paper's state with the opponent's distance bin."""

from math import hypot

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest
from modlearn.testing import check_environment
from modlearn_sim_pymunk import PassingEnv
from modlearn_sim_pymunk.ranged import RangedConfig, RangedPassingEnv
from modlearn_sim_pymunk.spaces import N_STATES, STATE_SHAPE


def test_check_environment() -> None:
    check_environment(lambda: RangedPassingEnv())


def test_its_sizes_follow_the_bins() -> None:
    env = RangedPassingEnv(RangedConfig(distance_bins=5))
    assert env.n_states == N_STATES * 5 and env.state_shape == (*STATE_SHAPE, 5)
    assert env.observation_space.n == env.n_states
    assert RangedPassingEnv(distance_bins=3).n_states == N_STATES * 3  # keyword fields, as gymnasium.make passes them


@settings(max_examples=200, deadline=None)
@given(st.tuples(*(st.integers(0, n - 1) for n in (*STATE_SHAPE, 8))))
def test_encode_and_decode_are_inverse(components) -> None:
    env = RangedPassingEnv()
    index = env.encode_state(components)
    assert 0 <= index < env.n_states and env.decode_state(index) == components


@pytest.mark.parametrize("index", [-1, N_STATES * 8])
def test_an_index_out_of_range_is_named(index) -> None:
    with pytest.raises(ValueError, match=f"state index {index} not in range"):
        RangedPassingEnv().decode_state(index)


def test_a_distance_out_of_range_is_named() -> None:
    with pytest.raises(ValueError, match="distance=8 not in range"):
        RangedPassingEnv().encode_state((0, 0, 0, 0, 0, 8))


@pytest.mark.parametrize("opponent", ["block_left", "mark_passer", "chase_ball"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_paper_part_is_the_paper_state_and_the_last_the_distance(opponent, seed) -> None:
    ranged, paper = RangedPassingEnv(), PassingEnv()
    state, _ = ranged.reset(seed=seed, options={"opponent_policy": opponent})
    assert state // 8 == paper.reset(seed=seed, options={"opponent_policy": opponent})[0]
    for _ in range(4):  # held stops: the opponent comes nearer or goes to its post
        state, _, terminated, _, _ = ranged.step(13)
        (px, py, _), (ox, oy, _) = ranged.view.passer, ranged.view.opponent
        assert state % 8 == min(int(hypot(ox - px, oy - py) / 0.25), 7) == ranged.state_components()[-1]
        if terminated:
            break


def test_the_distance_tells_the_marker_from_the_blocker_in_the_opening() -> None:
    def distances(opponent: str) -> list[int]:
        env = RangedPassingEnv()
        env.reset(seed=0, options={"opponent_policy": opponent})
        return [env.step(13)[0] % 8 for _ in range(4)]

    blocker, marker = distances("block_left"), distances("mark_passer")
    assert blocker[-1] == 5 and marker[-1] == 4  # 1.46 m and 1.24 m from the passer
