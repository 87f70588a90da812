"""numba kernels of the count predictor's scalar queries. Imported on first use, so that
registering the plugin stays fast; compiled once and cached on disk (``cache=True``).

They read the predictor's one set of sorted tables (no copy of them is made): pairs ``rkey``
(``s*A+a``) with n(s,a) ``rn`` and the outcomes seen once there ``rsingle``; edges ``ekey``
(``((s*A+a)*S+s')*2+terminal``) with n(s,a,s',terminal) ``ecount`` and the reward moments
``rsum``/``rsum2``. The arithmetic is that of :class:`~modlearn_predictor_counts.CountsPredictor`'s
methods operation for operation (no ``fastmath``), so the floats are the same.
"""

from __future__ import annotations

import math

import numpy as np

from numba import njit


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
def score(rkey, rn, rsingle, ekey, ecount, rsum, rsum2, n_states, n_actions, s, a, s2, terminal, reward,
          p_unseen, dirichlet, alpha, mass, mix, floor, scale2):  # fmt: skip
    """(prob, visits, novelty, stay_prob) of one transition (see ``CountsPredictor.score``): three
    binary searches (the pair, the edge, the no-change edge unless it is the same one)."""
    k = s * n_actions + a
    i = index(rkey, k)
    if i < 0:
        return p_unseen, 0.0, 1.0, p_unseen
    n = rn[i]
    novelty = (rsingle[i] + 1.0) / (n + 1.0)  # Good-Turing's unseen mass, (n1 + 1) / (n + 1)
    base = k * n_states
    j = index(ekey, (base + s2) * 2 + (1 if terminal else 0))
    ne = ecount[j] if j >= 0 else 0
    p = smooth(ne, n, dirichlet, alpha, mass, mix, floor)  # eq. 1 with the prior
    if ne:
        p *= usual(reward, ne, rsum[j], rsum2[j], scale2)
    if s2 != s or terminal:  # else the no-change edge is this one
        js = index(ekey, (base + s) * 2)
        ne = ecount[js] if js >= 0 else 0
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
def _grow(col, at, found, n, fill):
    """A new column of length ``n``: ``col``'s rows, with ``fill[q]`` inserted at row ``at[q]`` for
    each new key q (not ``found``); the old rows are copied in blocks."""
    out = np.empty(n, col.dtype)
    i = o = 0
    for q in range(len(at)):
        if not found[q]:
            block = at[q] - o
            out[o : o + block] = col[i : i + block]
            i += block
            o += block
            out[o] = fill[q]
            o += 1
    out[o:] = col[i:]
    return out


@njit(cache=True)
def model(rkey, rn, ekey, ecount, ersum, n_states):
    """The planning model's edge arrays of the tables: each edge's probability (eq. 1,
    n(s,a,s',terminal) / n(s,a)) and mean reward (eq. 2, its reward sum / n(s,a,s',terminal)).
    The edges of a pair are contiguous and the pairs are in ``rkey``'s order."""
    n_e = len(ekey)
    prob, reward = np.empty(n_e, np.float64), np.empty(n_e, np.float64)
    i = 0
    for e in range(n_e):
        while rkey[i] != ekey[e] // (2 * n_states):
            i += 1
        prob[e] = ecount[e] / rn[i]  # eq. 1
        reward[e] = ersum[e] / ecount[e]  # eq. 2
    return prob, reward


@njit(cache=True)
def update(log_s, log_a, log_s2, log_r, log_term, n_log, rkey, rn, rsingle, ekey, ecount, ersum, rsum, rsum2,
           s, a, s2, r, terminal, n_states, n_actions):  # fmt: skip
    """``CountsPredictor.update`` of a checked batch (s, a, s', r, terminal in arrival order):

    * writes it into the log's columns at rows ``n_log:`` (they have room; cast to their dtypes);
    * folds it into the sorted tables, returning new arrays (rkey, rn, rsingle, ekey, ecount,
      ersum, rsum, rsum2): the tables passed are not modified (a planning model handed out keeps
      viewing them);
    * returns the planning model's new ``prob`` and ``reward`` of the new tables (:func:`model`)
      and whether a pair or an edge was new (the model's structure changed).

    The float sums keep their order: ``ersum`` adds each edge's batch sum (its rewards added in
    arrival order from 0.0, as ``np.bincount`` adds them) to the old sum; ``rsum`` and ``rsum2``
    add one transition at a time in arrival order (as ``np.add.at`` does)."""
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
    # the edges: n(s,a,s',terminal) and the batch's reward sum add; a new edge is a new row
    at, found, n_e = _rows(ekey, uk)
    zeros = np.zeros(u, np.float64)
    e_key = _grow(ekey, at, found, n_e, uk)
    e_count = _grow(ecount, at, found, n_e, ucount)
    e_rsum = _grow(ersum, at, found, n_e, usum)
    e_m1 = _grow(rsum, at, found, n_e, zeros)
    e_m2 = _grow(rsum2, at, found, n_e, zeros)
    for q in range(u):
        if found[q]:
            e_count[at[q]] += ucount[q]
            e_rsum[at[q]] += usum[q]
    for t in range(m):  # the reward moments, one transition at a time in arrival order
        j = at[at_u[t]]
        e_m1[j] += r[t]
        e_m2[j] += r[t] * r[t]
    # the pairs: n(s, a) adds the batch's visits
    up = np.unique(pair)
    v = len(up)
    pcount = np.zeros(v, np.int64)
    for t in range(m):
        pcount[index(up, pair[t])] += 1
    pat, pfound, n_r = _rows(rkey, up)
    p_key = _grow(rkey, pat, pfound, n_r, up)
    p_n = _grow(rn, pat, pfound, n_r, pcount)
    p_single = _grow(rsingle, pat, pfound, n_r, np.zeros(v, np.int64))
    for q in range(v):
        if pfound[q]:
            p_n[pat[q]] += pcount[q]
    # outcomes (s', terminal) seen exactly once, per pair (Good-Turing): in or out of the count
    for q in range(u):
        new = e_count[at[q]]
        change = (1 if new == 1 else 0) - (1 if new - ucount[q] == 1 else 0)
        if change != 0:
            p_single[index(p_key, uk[q] // (2 * n_states))] += change
    prob, reward = model(p_key, p_n, e_key, e_count, e_rsum, n_states)
    return p_key, p_n, p_single, e_key, e_count, e_rsum, e_m1, e_m2, prob, reward, n_e > len(ekey) or n_r > len(rkey)
