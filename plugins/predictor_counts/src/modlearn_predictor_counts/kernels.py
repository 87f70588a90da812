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
def add_batch(rkey, rn, rsingle, ekey, ecount, ersum, rsum, rsum2, pair, edge, r, n_states):
    """Fold a batch of transitions (``pair`` = s*A+a, ``edge`` = its edge key, ``r`` its reward, in
    arrival order) into the sorted tables; returns new arrays (rkey, rn, rsingle, ekey, ecount,
    ersum, rsum, rsum2) and whether an edge or a pair was new. The tables passed are not modified
    (a planning model handed out keeps viewing them).

    The float sums keep their order: ``ersum`` adds each edge's batch sum (its rewards added in
    arrival order from 0.0, as ``np.bincount`` adds them) to the old sum; ``rsum`` and ``rsum2``
    add one transition at a time in arrival order (as ``np.add.at`` does)."""
    m = len(edge)
    uk = np.unique(edge)  # the batch's edges, sorted
    u = len(uk)
    at_u = np.empty(m, np.int64)  # each transition's edge among uk
    ucount = np.zeros(u, np.int64)
    usum = np.zeros(u, np.float64)
    for t in range(m):
        lo, hi = 0, u
        while lo < hi:
            mid = (lo + hi) >> 1
            if uk[mid] < edge[t]:
                lo = mid + 1
            else:
                hi = mid
        at_u[t] = lo
        ucount[lo] += 1
        usum[lo] += r[t]
    # merge the edges: the new table's rows in key order
    E = len(ekey)
    fresh = 0
    for q in range(u):
        if index(ekey, uk[q]) < 0:
            fresh += 1
    n_e = E + fresh
    k2, c2 = np.empty(n_e, np.int64), np.empty(n_e, np.int64)
    s2, rs2, rq2 = np.empty(n_e, np.float64), np.empty(n_e, np.float64), np.empty(n_e, np.float64)
    pos_u = np.empty(u, np.int64)  # each batch edge's row in the new table
    i = q = o = 0
    while o < n_e:
        if q < u and (i >= E or uk[q] < ekey[i]):  # a new edge
            k2[o], c2[o], s2[o], rs2[o], rq2[o] = uk[q], ucount[q], usum[q], 0.0, 0.0
            pos_u[q] = o
            q += 1
        elif q < u and uk[q] == ekey[i]:  # an edge seen before: its counts add
            k2[o], c2[o], s2[o], rs2[o], rq2[o] = ekey[i], ecount[i] + ucount[q], ersum[i] + usum[q], rsum[i], rsum2[i]
            pos_u[q] = o
            q += 1
            i += 1
        else:
            k2[o], c2[o], s2[o], rs2[o], rq2[o] = ekey[i], ecount[i], ersum[i], rsum[i], rsum2[i]
            i += 1
        o += 1
    for t in range(m):  # the reward moments, one transition at a time in arrival order
        j = pos_u[at_u[t]]
        rs2[j] += r[t]
        rq2[j] += r[t] * r[t]
    # merge the pairs the same way: n(s, a) adds the batch's visits
    up = np.unique(pair)
    v = len(up)
    pcount = np.zeros(v, np.int64)
    for t in range(m):
        pcount[index(up, pair[t])] += 1
    K = len(rkey)
    fresh_pairs = 0
    for q in range(v):
        if index(rkey, up[q]) < 0:
            fresh_pairs += 1
    n_r = K + fresh_pairs
    rk2, rn2, single2 = np.empty(n_r, np.int64), np.empty(n_r, np.int64), np.empty(n_r, np.int64)
    i = q = o = 0
    while o < n_r:
        if q < v and (i >= K or up[q] < rkey[i]):
            rk2[o], rn2[o], single2[o] = up[q], pcount[q], 0
            q += 1
        elif q < v and up[q] == rkey[i]:
            rk2[o], rn2[o], single2[o] = rkey[i], rn[i] + pcount[q], rsingle[i]
            q += 1
            i += 1
        else:
            rk2[o], rn2[o], single2[o] = rkey[i], rn[i], rsingle[i]
            i += 1
        o += 1
    # outcomes (s', terminal) seen exactly once, per pair (Good-Turing): in or out of the count
    for q in range(u):
        new = c2[pos_u[q]]
        change = (1 if new == 1 else 0) - (1 if new - ucount[q] == 1 else 0)
        if change != 0:
            single2[index(rk2, uk[q] // (2 * n_states))] += change
    return rk2, rn2, single2, k2, c2, s2, rs2, rq2, fresh > 0, fresh_pairs > 0
