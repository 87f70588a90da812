"""The task is mirror-symmetric: mirrored actions against the mirrored blocker give mirrored states."""

import numpy as np
import pytest
from modlearn_sim_pymunk import PassingEnv


def mirror_action(a: int) -> int:
    ix, iy, iw = a // 9, (a // 3) % 3, a % 3  # (x_d ahead, y_d left, w_d counter-clockwise)
    return 9 * ix + 3 * (2 - iy) + (2 - iw)


def mirror_state(s: tuple[int, ...]) -> tuple[int, ...]:
    col, row, opp, left, right = s  # image column, row; bearings from the ball, counter-clockwise
    return (10 - col, row, (8 - opp) % 8, (8 - right) % 8, (8 - left) % 8)


# random actions from these seeds: 40 steps through 15-31 states (1, 6), out of bounds after 15
# steps (8), a pass after 6 (10)
@pytest.mark.parametrize("seed", [1, 6, 8, 10])
def test_mirrored_actions_against_the_mirrored_blocker_give_the_mirrored_states(seed):
    rng = np.random.default_rng(seed)
    actions = rng.integers(27, size=40)
    runs = []
    for policy, acts in (("block_right", actions), ("block_left", [mirror_action(int(a)) for a in actions])):
        env = PassingEnv()
        s, _ = env.reset(seed=seed, options={"opponent_policy": policy})
        states, outcome = [tuple(env.decode_state(s))], None
        for a in acts:
            s, _, term, trunc, info = env.step(int(a))
            states.append(tuple(env.decode_state(s)))
            if term or trunc:
                outcome = info["outcome_detail"]
                break
        runs.append((states, outcome))
    (right, out_r), (left, out_l) = runs
    assert len(right) > 5 and len(set(right)) > 4
    assert [mirror_state(x) for x in right] == left
    # a pass to the left teammate becomes one to the right
    mirrored_outcome = {"success_left": "success_right", "success_right": "success_left"}.get(out_r, out_r)
    assert out_l == mirrored_outcome
