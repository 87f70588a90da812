"""transition_batch: its one-reduction-per-check tests (states and actions seen as unsigned)
decide as the plain ones did (the oracle below, the function before issue 19), with the same
message."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from modlearn.interfaces import transition_batch


def plain_transition_batch(owner, n_states, n_actions, state, action, next_state, reward, terminal):
    s = np.asarray(state, np.int64).ravel()
    a = np.asarray(action, np.int64).ravel()
    s2 = np.asarray(next_state, np.int64).ravel()
    r = np.asarray(reward, np.float64).ravel()
    t = np.asarray(terminal, bool).ravel()
    if not (len(a) == len(s2) == len(r) == len(t) == len(s)):
        raise ValueError(f"{owner}: state, action, next_state, reward, terminal differ in length")
    if len(s):
        if s.min() < 0 or s.max() >= n_states or s2.min() < 0 or s2.max() >= n_states:
            raise ValueError(f"{owner}: a state is outside range({n_states})")
        if a.min() < 0 or a.max() >= n_actions:
            raise ValueError(f"{owner}: an action is outside range({n_actions})")
        if not np.all(np.isfinite(r)):
            raise ValueError(f"{owner}: rewards must be finite")
    return s, a, s2, r, t


def outcome(fn, *args):
    try:
        return fn(*args)
    except ValueError as exc:
        return str(exc)


ints = st.integers(-(2**63), 2**63 - 1)
small = st.integers(-3, 12)
rewards = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e308, -1e308, 0.5]))


@settings(max_examples=400, deadline=None)
@given(
    st.integers(1, 10), st.integers(1, 5), st.integers(0, 6),
    st.data(),
)  # fmt: skip
def test_transition_batch_decides_and_says_what_the_plain_checks_did(n_states, n_actions, n, data):
    cols = [data.draw(st.lists(st.one_of(small, ints), min_size=n, max_size=n + data.draw(st.integers(0, 1))))
            for _ in range(3)]  # fmt: skip
    reward = data.draw(st.lists(rewards, min_size=n, max_size=n))
    terminal = data.draw(st.lists(st.booleans(), min_size=n, max_size=n))
    args = ("P.update", n_states, n_actions, cols[0], cols[1], cols[2], reward, terminal)
    got, want = outcome(transition_batch, *args), outcome(plain_transition_batch, *args)
    if isinstance(want, str):
        assert got == want
    else:
        assert not isinstance(got, str), got
        for g, w in zip(got, want, strict=True):
            assert g.dtype == w.dtype and np.array_equal(g, w, equal_nan=True)


def test_transition_batch_names_the_owner_and_the_problem():
    with pytest.raises(ValueError, match=r"^P: a state is outside range\(4\)$"):
        transition_batch("P", 4, 2, [0, -1], [0, 0], [1, 1], [0.0, 0.0], [False, False])
    with pytest.raises(ValueError, match=r"^P: an action is outside range\(2\)$"):
        transition_batch("P", 4, 2, [0], [2], [1], [0.0], [False])
    with pytest.raises(ValueError, match=r"^P: rewards must be finite$"):
        transition_batch("P", 4, 2, [0], [1], [1], [np.nan], [False])
