"""numba kernels of the count predictor: its update and its scalar queries. Imported on first use,
so that registering the plugin stays fast; compiled once and cached on disk (``cache=True``).

They work on the predictor's one set of sorted tables, three 2-D arrays whose rows are its columns
(few arrays cross the numba boundary; each row is a contiguous view):

* ``pairs`` (int64, 3 x K): ``s*A+a`` (sorted), n(s,a), the outcomes (s', terminal) seen once there;
* ``edges`` (int64, 2 x E): ``((s*A+a)*S+s')*2+terminal`` (sorted), n(s,a,s',terminal);
* ``sums`` (float64, 3 x E): the reward sum as each batch added it (eq. 2's), the sums of r and
  r^2 added one transition at a time (the reward moments of ``transition_prob``).

The arithmetic is that of :class:`~modlearn_predictor_counts.CountsPredictor`'s methods and of
the numpy code they replaced operation for operation (no ``fastmath``), so the floats are the same.
"""

from __future__ import annotations

import math

import numpy as np

from numba import njit

#: the rows of the tables
KEY, N, SINGLE = 0, 1, 2  # pairs
COUNT = 1  # edges (and KEY)
BATCH_SUM, RSUM, RSUM2 = 0, 1, 2  # sums


@njit(cache=True, inline="always")
def index(keys, key):
    """The position of ``key`` in the sorted ``keys``, -1 if it is not there (a binary search,
    ``searchsorted``'s left side)."""
    lo, hi = 0, len(keys)
    while lo < hi:
        mid = (lo + hi) >> 1
        if keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    return lo if lo < len(keys) and keys[lo] == key else -1


@njit(cache=True)
def smooth(c, n, dirichlet, alpha, mass, mix, floor):
    """Eq. 1 with the prior: counts c of s' out of n visits of (s, a), n > 0 (scalars or arrays).

    dirichlet: P = (c + m/S) / (n + m), ``alpha = m/S``, ``mass = m``;
    floor:     P = (1 - S*f) c/n + f,   ``mix = 1 - S*f``, ``floor = f``.
    """
    if dirichlet:
        return (c + alpha) / (n + mass)
    return mix * (c / n) + floor


@njit(cache=True)
def usual(r, ne, rsum, rsum2, scale2):
    """How usual reward ``r`` is on an edge seen ``ne`` > 0 times with reward sums ``rsum`` and
    ``rsum2`` (of r and r^2): the two-sided tail probability of a normal law with the edge's mean
    and variance plus ``scale2`` (``reward_scale``^2), at least 1 / (2 (ne + 1))."""
    mean = rsum / ne
    var = rsum2 / ne - mean * mean
    sd = math.sqrt((var if var > 0.0 else 0.0) + scale2)  # max(0.0, var) + scale^2
    tail = math.erfc(abs(r - mean) / (sd * math.sqrt(2.0)))
    least = 0.5 / (ne + 1.0)
    return least if least > tail else tail  # max(tail, least)


@njit(cache=True)
def score(pairs, edges, sums, n_states, n_actions, s, a, s2, terminal, reward,
          p_unseen, dirichlet, alpha, mass, mix, floor, scale2):  # fmt: skip
    """(prob, visits, novelty, stay_prob) of one transition (see ``CountsPredictor.score``): three
    binary searches (the pair, the edge, the no-change edge unless it is the same one)."""
    k = s * n_actions + a
    i = index(pairs[KEY], k)
    if i < 0:
        return p_unseen, 0.0, 1.0, p_unseen
    n = pairs[N, i]
    novelty = (pairs[SINGLE, i] + 1.0) / (n + 1.0)  # Good-Turing's unseen mass, (n1 + 1) / (n + 1)
    base = k * n_states
    j = index(edges[KEY], (base + s2) * 2 + (1 if terminal else 0))
    ne = edges[COUNT, j] if j >= 0 else 0
    p = smooth(ne, n, dirichlet, alpha, mass, mix, floor)  # eq. 1 with the prior
    if ne:
        p *= usual(reward, ne, sums[RSUM, j], sums[RSUM2, j], scale2)
    if s2 != s or terminal:  # else the no-change edge is this one
        js = index(edges[KEY], (base + s) * 2)
        ne = edges[COUNT, js] if js >= 0 else 0
    stay = smooth(ne, n, dirichlet, alpha, mass, mix, floor)
    return p, float(n), novelty, stay


@njit(cache=True)
def _rows(keys, new_keys):
    """Where the sorted, unique ``new_keys`` go in the sorted table ``keys``: each one's row in
    the merged table, whether ``keys`` has it already, and the merged table's length."""
    u = len(new_keys)
    at, found = np.empty(u, np.int64), np.empty(u, np.bool_)
    fresh = 0
    for q in range(u):
        key = new_keys[q]
        lo, hi = 0, len(keys)
        while lo < hi:  # searchsorted's left side
            mid = (lo + hi) >> 1
            if keys[mid] < key:
                lo = mid + 1
            else:
                hi = mid
        found[q] = lo < len(keys) and keys[lo] == key
        at[q] = lo + fresh  # the old rows before it and the new ones before it
        if not found[q]:
            fresh += 1
    return at, found, len(keys) + fresh


@njit(cache=True)
def _grow(table, at, found, n):
    """A new table of ``n`` columns: ``table``'s columns, with a column of zeros inserted at
    ``at[q]`` for each new key q (not ``found``); the old columns are copied in blocks, row by row
    (a 1-D slice copies several times faster than a 2-D one)."""
    out = np.empty((table.shape[0], n), table.dtype)
    for k in range(table.shape[0]):
        old, new = table[k], out[k]
        i = o = 0
        for q in range(len(at)):
            if not found[q]:
                block = at[q] - o
                new[o : o + block] = old[i : i + block]
                i += block
                o += block
                new[o] = 0
                o += 1
        new[o:] = old[i:]
    return out


@njit(cache=True)
def model(pairs, edges, sums, n_states):
    """The planning model's edge arrays of the tables, (2 x E): each edge's probability (eq. 1,
    n(s,a,s',terminal) / n(s,a)) and mean reward (eq. 2, its reward sum / n(s,a,s',terminal)).
    The edges of a pair are contiguous and the pairs are in the same order."""
    n_e = edges.shape[1]
    out = np.empty((2, n_e), np.float64)
    i = 0
    for e in range(n_e):
        while edges[KEY, e] >= (pairs[KEY, i] + 1) * (2 * n_states):  # past pair i's keys (no division)
            i += 1
        out[0, e] = edges[COUNT, e] / pairs[N, i]  # eq. 1
        out[1, e] = sums[BATCH_SUM, e] / edges[COUNT, e]  # eq. 2
    return out


@njit(cache=True)
def update(log_s, log_a, log_s2, log_r, log_term, n_log, pairs, edges, sums, s, a, s2, r, terminal,
           n_states, n_actions):  # fmt: skip
    """``CountsPredictor.update`` of a checked batch (s, a, s', r, terminal in arrival order):

    * writes it into the log's columns at rows ``n_log:`` (they have room; cast to their dtypes);
    * folds it into the tables, returning new ones (pairs, edges, sums): the tables passed are not
      modified (a planning model handed out keeps viewing them);
    * returns the planning model's new prob and reward of the new tables (:func:`model`) and
      whether a pair or an edge was new (the model's structure changed).

    The float sums keep their order: ``BATCH_SUM`` adds each edge's batch sum (its rewards added
    in arrival order from 0.0, as ``np.bincount`` adds them) to the old sum; ``RSUM`` and ``RSUM2``
    add one transition at a time in arrival order (as ``np.add.at`` does). A new edge starts at 0
    (0.0 + x is x: a sum from 0.0 is never -0.0)."""
    m = len(s)
    pair = np.empty(m, np.int64)  # s*A+a
    edge = np.empty(m, np.int64)  # ((s*A+a)*S+s')*2+terminal
    for t in range(m):
        log_s[n_log + t] = s[t]
        log_a[n_log + t] = a[t]
        log_s2[n_log + t] = s2[t]
        log_r[n_log + t] = r[t]
        log_term[n_log + t] = terminal[t]
        pair[t] = s[t] * n_actions + a[t]
        edge[t] = (pair[t] * n_states + s2[t]) * 2 + (1 if terminal[t] else 0)
    uk = np.unique(edge)  # the batch's edges, sorted
    u = len(uk)
    at_u = np.empty(m, np.int64)  # each transition's edge among uk
    ucount = np.zeros(u, np.int64)
    usum = np.zeros(u, np.float64)
    for t in range(m):
        q = index(uk, edge[t])
        at_u[t] = q
        ucount[q] += 1
        usum[q] += r[t]
    # the edges: n(s,a,s',terminal) and the batch's reward sum add; a new edge is a new column
    at, found, n_e = _rows(edges[KEY], uk)
    new_edges, new_sums = _grow(edges, at, found, n_e), _grow(sums, at, found, n_e)
    for q in range(u):
        j = at[q]
        new_edges[KEY, j] = uk[q]
        new_edges[COUNT, j] += ucount[q]
        new_sums[BATCH_SUM, j] += usum[q]
    for t in range(m):  # the reward moments, one transition at a time in arrival order
        j = at[at_u[t]]
        new_sums[RSUM, j] += r[t]
        new_sums[RSUM2, j] += r[t] * r[t]
    # the pairs: n(s, a) adds the batch's visits
    up = np.unique(pair)
    pcount = np.zeros(len(up), np.int64)
    for t in range(m):
        pcount[index(up, pair[t])] += 1
    pat, pfound, n_r = _rows(pairs[KEY], up)
    new_pairs = _grow(pairs, pat, pfound, n_r)
    for q in range(len(up)):
        new_pairs[KEY, pat[q]] = up[q]
        new_pairs[N, pat[q]] += pcount[q]
    # outcomes (s', terminal) seen exactly once, per pair (Good-Turing): in or out of the count
    for q in range(u):
        c = new_edges[COUNT, at[q]]
        change = (1 if c == 1 else 0) - (1 if c - ucount[q] == 1 else 0)
        if change != 0:
            new_pairs[SINGLE, index(new_pairs[KEY], uk[q] // (2 * n_states))] += change
    changed = n_e > edges.shape[1] or n_r > pairs.shape[1]
    return new_pairs, new_edges, new_sums, model(new_pairs, new_edges, new_sums, n_states), changed
