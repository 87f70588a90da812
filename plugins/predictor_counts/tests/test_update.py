"""update()'s kernel (kernels.update) against the numpy update it replaced (update_oracle.py):
the same tables, log and planning model arrays, bit for bit, batch after batch."""

import importlib.util
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from modlearn_predictor_counts import CountsPredictor

# the numpy update the kernel replaced (tests run with --import-mode=importlib: load it by path)
_spec = importlib.util.spec_from_file_location("update_oracle", Path(__file__).with_name("update_oracle.py"))
update_oracle = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(update_oracle)

TABLES = ("_rkey", "_rn", "_rsingle", "_ekey", "_ecount", "_ersum", "_rsum", "_rsum2")


@settings(max_examples=300, deadline=None)
@given(n_states=st.integers(1, 30), n_actions=st.integers(1, 5), data=st.data())
def test_the_kernel_builds_the_tables_of_the_numpy_update(n_states, n_actions, data):
    rewards = st.floats(-1e6, 1e6, allow_nan=False) | st.sampled_from([0.0, 1.0, -0.002, 0.5, 0.1, 0.7])
    row = st.tuples(st.integers(0, n_states - 1), st.integers(0, n_actions - 1), st.integers(0, n_states - 1),
                    rewards, st.booleans())  # fmt: skip
    pred = CountsPredictor(n_states=n_states, n_actions=n_actions)
    # the oracle's tables: one array per column, as the numpy update kept them
    oracle = SimpleNamespace(n_states=n_states, n_actions=n_actions, **{k: getattr(pred, k).copy() for k in TABLES})
    log = {k: v.copy() for k, v in pred.experience().items()}
    for batch in data.draw(st.lists(st.lists(row, min_size=1, max_size=30), min_size=1, max_size=5), label="batches"):
        cols = [np.array(c) for c in zip(*batch, strict=True)]
        before = {k: getattr(pred, k).copy() for k in TABLES}
        held = {k: getattr(pred, k) for k in TABLES}
        model = pred.planning_model()
        held_model = [x.copy() for x in (model.prob, model.reward)]
        oracle._structure = "cached"  # the numpy update drops it when a key is new, as update() drops pred's
        pred.update(*cols)
        s, a, s2 = (c.astype(np.int64) for c in cols[:3])
        r, t = cols[3].astype(np.float64), cols[4].astype(bool)
        update_oracle.add_to_tables(oracle, s, a, s2, r, t)
        log = update_oracle.append_to_log(log, s, a, s2, r, t)
        for k in TABLES:
            got, want = getattr(pred, k), getattr(oracle, k)
            assert got.dtype == want.dtype and got.tobytes() == want.tobytes(), k
            assert np.array_equal(held[k], before[k]), f"{k}: the old table was modified"
        assert (pred._structure is None) == (oracle._structure is None)  # dropped when a key was new
        assert np.array_equal(model.row_visits, before["_rn"])  # the model handed out is unchanged
        assert all(np.array_equal(x, y) for x, y in zip((model.prob, model.reward), held_model, strict=True))
        for k, col in pred.experience().items():
            assert col.dtype == log[k].dtype and col.tobytes() == log[k].tobytes(), f"log {k}"
        new_model = pred.planning_model()
        for got, want in zip((new_model.prob, new_model.reward), update_oracle.model_arrays(oracle), strict=True):
            assert got.dtype == want.dtype and got.tobytes() == want.tobytes()
