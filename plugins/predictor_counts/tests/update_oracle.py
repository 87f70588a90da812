"""The count predictor's update as it was before its numba kernel (``kernels.update``, issue 19),
kept as the test oracle: ``np.unique``, ``np.bincount``, a sorted merge and ``np.add.at`` on a
predictor's tables, the float sums in their order; the log's columns assigned by numpy; the
planning model's eq. 1 and 2 in numpy."""

from __future__ import annotations

import numpy as np


def _find(table_keys: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pos = np.searchsorted(table_keys, keys)
    found = np.zeros(len(keys), bool)
    inside = pos < len(table_keys)
    found[inside] = table_keys[pos[inside]] == keys[inside]
    return pos, found


def _merge(keys: np.ndarray, columns: list[np.ndarray], new_keys: np.ndarray, new_columns: list[np.ndarray | None]):
    """Add ``new_columns`` (rows of ``new_keys``: unique, sorted; ``None``: nothing to add) into
    the sorted table ``keys`` and its ``columns``: a key already there adds to its row, a new one
    inserts a row (0 in a ``None`` column). Returns (keys, columns, the positions of ``new_keys`` in them, whether a
    key was new); the arrays passed are not modified."""
    pos, found = _find(keys, new_keys)
    fresh = ~found
    new_rows = bool(fresh.any())
    if new_rows:
        at = pos[fresh]
        keys = np.insert(keys, at, new_keys[fresh])
        columns = [np.insert(col, at, 0 if new is None else new[fresh])
                   for col, new in zip(columns, new_columns, strict=True)]  # fmt: skip
        pos = np.searchsorted(keys, new_keys)
    else:
        columns = [col.copy() for col in columns]
    for col, new in zip(columns, new_columns, strict=True):
        if new is not None:
            col[pos[found]] += new[found]
    return keys, columns, pos, new_rows


def add_to_tables(self, s, a, s2, r, t) -> None:
    """The old ``CountsPredictor._add_to_tables`` on ``self``'s tables."""
    S, A = self.n_states, self.n_actions
    pair = s * A + a
    ekey = (pair * S + s2) * 2 + t
    uk, inv = np.unique(ekey, return_inverse=True)
    ucount = np.bincount(inv, minlength=len(uk)).astype(np.int64)
    usum = np.bincount(inv, weights=r, minlength=len(uk))
    self._ekey, (self._ecount, self._ersum, self._rsum, self._rsum2), at, new_edges = _merge(
        self._ekey, [self._ecount, self._ersum, self._rsum, self._rsum2], uk, [ucount, usum, None, None]
    )
    np.add.at(self._rsum, at[inv], r)  # ufunc.at adds one transition at a time, in arrival order
    np.add.at(self._rsum2, at[inv], r * r)
    upair, pcount = np.unique(pair, return_counts=True)
    self._rkey, (self._rn, self._rsingle), _, new_rows = _merge(
        self._rkey, [self._rn, self._rsingle], upair, [pcount.astype(np.int64), None]
    )
    # outcomes (s', terminal) seen exactly once, per pair (Good-Turing): in or out of the count
    new = self._ecount[at]
    change = (new == 1).astype(np.int64) - (new - ucount == 1)
    moved = change != 0
    np.add.at(self._rsingle, np.searchsorted(self._rkey, uk[moved] // (2 * S)), change[moved])
    self._model = None
    if new_edges or new_rows:
        self._structure = None


def append_to_log(log_cols: dict[str, np.ndarray], s, a, s2, r, t) -> dict[str, np.ndarray]:
    """The old ``_Log.append``'s result: each column with the batch assigned by numpy (cast to its dtype)."""
    out = {}
    for k, v in zip(("s", "a", "s2", "r", "term"), (s, a, s2, r, t), strict=True):
        col = np.empty(len(log_cols[k]) + len(v), log_cols[k].dtype)
        col[: len(log_cols[k])], col[len(log_cols[k]) :] = log_cols[k], v
        out[k] = col
    return out


def model_arrays(self) -> tuple[np.ndarray, np.ndarray]:
    """The old ``planning_model``'s prob (eq. 1) and reward (eq. 2) of ``self``'s tables."""
    erow = self._ekey // (2 * self.n_states)
    deg = np.diff(np.searchsorted(erow, self._rkey, side="left").tolist() + [len(erow)])
    return self._ecount / np.repeat(self._rn, deg), self._ersum / self._ecount
