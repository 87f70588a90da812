"""numba kernels of the DP planner. Imported on first use, so that registering the plugin stays fast.

The sweep works on a compact copy of the model (see :func:`build`):

* rows grouped by their number of non-terminal edges (``bounds``/``gdeg``), in state order inside
  a group; ``g_state[r]`` is row r's state, ``g_rbar[r] = sum_e P_e R_e`` over all of its edges
  (terminal ones included), ``g_succ``/``g_sp`` its non-terminal edges from ``g_eptr[r]``;
* ``state_rows[state_ptr[s]:state_ptr[s+1]]`` are the rows of state s (for single backups);
* ``pred[pred_ptr[s]:pred_ptr[s+1]]`` the states with an edge to s;

so that eq. 3 becomes  Q(s,a) = rbar(s,a) + gamma * sum_{s' non-terminal} P(s'|s,a) V(s'),
with V(s) = max_a Q(s,a), and an unknown (s, a) worth ``unknown`` when s has one.

Everything but ``g_rbar`` and ``g_sp`` depends only on the model's structure (its rows and
edges): :func:`build` makes it once per structure, :func:`set_values` refills the two value
arrays from each model of that structure.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def build(n_states, n_actions, row_state, indptr, next_state, terminal, index):
    """The compact structure: rows grouped by their number of non-terminal edges, their states
    and successors. ``row_state`` must be sorted; state indices are stored with the dtype of
    ``index`` (uint16 when the states fit, which cuts the bytes a sweep reads). The edges' values
    (``g_rbar``, ``g_sp``) are filled by :func:`set_values`."""
    K = row_state.shape[0]
    state_ptr = np.zeros(n_states + 1, np.int64)
    for k in range(K):
        state_ptr[row_state[k] + 1] += 1
    n_active = 0
    for s in range(n_states):
        if state_ptr[s + 1] > 0:
            n_active += 1
        state_ptr[s + 1] += state_ptr[s]
    active = np.empty(n_active, index.dtype)
    has_unknown = np.zeros(n_states, np.bool_)
    j = 0
    for s in range(n_states):
        n_rows = state_ptr[s + 1] - state_ptr[s]
        if n_rows > 0:
            active[j] = s
            j += 1
        has_unknown[s] = n_rows < n_actions
    # degree of each row: its non-terminal edges
    deg = np.empty(K, np.int64)
    max_deg = 0
    for k in range(K):
        d = 0
        for e in range(indptr[k], indptr[k + 1]):
            d += not terminal[e]
        deg[k] = d
        if d > max_deg:
            max_deg = d
    # counting sort of rows by degree (stable, so states stay in order inside a group)
    n_of_deg = np.zeros(max_deg + 2, np.int64)
    for k in range(K):
        n_of_deg[deg[k] + 1] += 1
    for d in range(max_deg + 1):
        n_of_deg[d + 1] += n_of_deg[d]
    n_groups = 0
    for d in range(max_deg + 1):
        if n_of_deg[d + 1] > n_of_deg[d]:
            n_groups += 1
    bounds = np.empty(n_groups + 1, np.int64)
    gdeg = np.empty(n_groups, np.int64)
    g = 0
    for d in range(max_deg + 1):
        if n_of_deg[d + 1] > n_of_deg[d]:
            bounds[g] = n_of_deg[d]
            gdeg[g] = d
            g += 1
    bounds[n_groups] = K
    # one pass in row order (sequential reads) that writes each row and its edges at its slot in
    # its group (one sequential write stream per group)
    slot = n_of_deg[:-1].copy()
    edge_slot = np.zeros(max_deg + 1, np.int64)
    for d in range(max_deg):
        edge_slot[d + 1] = edge_slot[d] + d * (n_of_deg[d + 1] - n_of_deg[d])
    n_live = edge_slot[max_deg] + max_deg * (n_of_deg[max_deg + 1] - n_of_deg[max_deg])
    state_rows = np.empty(K, np.int32)  # grouped index of the k-th row in state order
    g_state = np.empty(K, index.dtype)
    g_eptr = np.empty(K + 1, np.int64)
    g_succ = np.empty(n_live, index.dtype)
    for k in range(K):
        d = deg[k]
        r = slot[d]
        slot[d] += 1
        state_rows[k] = r
        g_state[r] = row_state[k]
        j = edge_slot[d]
        edge_slot[d] += d
        g_eptr[r] = j
        for e in range(indptr[k], indptr[k + 1]):
            if not terminal[e]:
                g_succ[j] = next_state[e]
                j += 1
    g_eptr[K] = n_live
    return state_ptr, active, has_unknown, state_rows, bounds, gdeg, g_state, g_eptr, g_succ


@njit(cache=True)
def set_values(indptr, prob, reward, terminal, out_w, out_v, state_rows, g_eptr, g_rbar, g_sp):
    """The edges' values of the compact model, in place: per row ``g_rbar = sum_e P_e R_e`` over
    all of its edges (terminal ones included) and ``g_sp`` the probabilities of its non-terminal
    edges.

    ``out_w``/``out_v`` (n_out x K, n_out may be 0) are extra terminal outcomes of each row, added
    one after the other: outcome i has probability w_i and reward v_i, and every edge before it
    (the model's and the earlier outcomes') keeps 1 - w_i of its probability. The sums run in the
    order of the edges, the outcomes last, as over a model with the outcomes as its rows' last
    edges."""
    n_out = out_w.shape[0]
    for k in range(indptr.shape[0] - 1):
        r = state_rows[k]
        j = g_eptr[r]
        acc = 0.0
        for e in range(indptr[k], indptr[k + 1]):
            p = prob[e]
            for i in range(n_out):
                p = p * (1.0 - out_w[i, k])
            if terminal[e] or reward[e] != 0.0:
                acc += p * reward[e]
            if not terminal[e]:
                g_sp[j] = p
                j += 1
        for i in range(n_out):
            p = out_w[i, k]
            for later in range(i + 1, n_out):
                p = p * (1.0 - out_w[later, k])
            acc += p * out_v[i, k]
        g_rbar[r] = acc


@njit(cache=True)
def build_predecessors(n_states, g_state, g_eptr, g_succ):
    """The reverse index: ``pred[pred_ptr[s]:pred_ptr[s+1]]`` are the states with an edge to s."""
    pred_ptr = np.zeros(n_states + 1, np.int64)
    for e in range(g_succ.shape[0]):
        pred_ptr[g_succ[e] + 1] += 1
    for s in range(n_states):
        pred_ptr[s + 1] += pred_ptr[s]
    fill = pred_ptr[:-1].copy()
    pred = np.empty(g_succ.shape[0], np.int32)
    for r in range(g_state.shape[0]):
        s = g_state[r]
        for e in range(g_eptr[r], g_eptr[r + 1]):
            t = g_succ[e]
            pred[fill[t]] = s
            fill[t] += 1
    return pred_ptr, pred


@njit(cache=True, inline="always")
def _backup(s, state_ptr, state_rows, has_unknown, g_rbar, g_eptr, g_succ, g_sp, gamma, unknown, V):
    """max_a Q(s, a) with Q from eq. 3; unknown actions are worth ``unknown``."""
    best = unknown if has_unknown[s] else -np.inf
    for j in range(state_ptr[s], state_ptr[s + 1]):
        r = state_rows[j]
        acc = 0.0
        for e in range(g_eptr[r], g_eptr[r + 1]):
            acc += g_sp[e] * V[g_succ[e]]
        q = g_rbar[r] + gamma * acc  # eq. 3
        best = q if q > best else best
    return best


@njit(cache=True, inline="always")
def _group(lo, hi, e, d, g_rbar, g_state, g_succ, g_sp, gamma, V, Vn):
    """Rows lo..hi of one group, each with ``d`` edges from edge ``e``: Vn(s) <- max(Vn(s), Q)."""
    for r in range(lo, hi):
        acc = 0.0
        for j in range(d):
            acc += g_sp[e + j] * V[g_succ[e + j]]
        e += d
        s = g_state[r]
        q = g_rbar[r] + gamma * acc  # eq. 3
        old = Vn[s]
        Vn[s] = q if q > old else old  # a select, not max(): no branch
    return e


@njit(cache=True, inline="always")
def _values(active, has_unknown, bounds, gdeg, g_rbar, g_state, g_succ, g_sp, gamma, unknown, V, Vn):
    """Vn(s) = max_a Q(s, a), Q from V by eq. 3, for every state with rows.

    Rows are visited group by group, each group's rows having the same number of successors, so
    the inner loop has a fixed trip count (no branch misses; a literal one, unrolled, for the
    common degrees 1-4) and the max is taken by scatter."""
    for i in range(active.shape[0]):
        s = active[i]
        Vn[s] = unknown if has_unknown[s] else -np.inf
    e = 0
    for g in range(gdeg.shape[0]):
        d, lo, hi = gdeg[g], bounds[g], bounds[g + 1]
        if d == 1:
            e = _group(lo, hi, e, 1, g_rbar, g_state, g_succ, g_sp, gamma, V, Vn)
        elif d == 2:
            e = _group(lo, hi, e, 2, g_rbar, g_state, g_succ, g_sp, gamma, V, Vn)
        elif d == 3:
            e = _group(lo, hi, e, 3, g_rbar, g_state, g_succ, g_sp, gamma, V, Vn)
        elif d == 4:
            e = _group(lo, hi, e, 4, g_rbar, g_state, g_succ, g_sp, gamma, V, Vn)
        else:
            e = _group(lo, hi, e, d, g_rbar, g_state, g_succ, g_sp, gamma, V, Vn)


@njit(cache=True)
def sweep(active, has_unknown, bounds, gdeg, g_rbar, g_state, g_succ, g_sp, gamma, unknown, V, Vn, change, theta):
    """One synchronous value-iteration sweep of eq. 3 (V <- max_a Q). Returns the largest change
    of V and how many states changed by more than ``theta``; ``change[s]`` gets |dV(s)|."""
    _values(active, has_unknown, bounds, gdeg, g_rbar, g_state, g_succ, g_sp, gamma, unknown, V, Vn)
    delta = 0.0
    n_moved = 0
    for i in range(active.shape[0]):
        s = active[i]
        d = abs(Vn[s] - V[s])
        delta = d if d > delta else delta
        n_moved += d > theta
        change[s] = d
        V[s] = Vn[s]
    return delta, n_moved


@njit(cache=True)
def sweeps(active, has_unknown, bounds, gdeg, g_rbar, g_state, g_succ, g_sp, gamma, unknown, V, Vn, change, theta,
           max_sweeps, frontier, prev_moved):  # fmt: skip
    """Sweeps (:func:`sweep`) until V converges (the largest change <= ``theta``), ``max_sweeps``
    were made, or the states that moved by more than ``theta`` are few and no more than before:
    at most ``frontier`` of them and at most the previous sweep's (``prev_moved`` before the
    first), the moment to hand over to :func:`worklist`. Returns the sweeps made, the last
    largest change and whether it stopped for the work list."""
    n = 0
    delta = np.inf
    while n < max_sweeps:
        delta, n_moved = sweep(active, has_unknown, bounds, gdeg, g_rbar, g_state, g_succ, g_sp, gamma, unknown, V,
                               Vn, change, theta)  # fmt: skip
        n += 1
        if delta <= theta:
            return n, delta, False
        if n_moved <= frontier and n_moved <= prev_moved:
            return n, delta, True
        prev_moved = n_moved
    return n, delta, False


@njit(cache=True)
def worklist(active, has_unknown, g_rbar, g_succ, g_sp, gamma, unknown, V, change,
             state_ptr, state_rows, g_eptr, pred_ptr, pred, theta, budget, moved, queued, queue):  # fmt: skip
    """Finish a solve after a sweep whose per-state changes are ``change``: back up only the
    predecessors of states that moved by more than ``theta``, from a FIFO work list, until no
    state has moved by more than ``theta`` since its predecessors were last backed up.

    Every state then has a Bellman residual <= gamma * theta, the same stopping guarantee as a
    sweep with largest change <= theta. Returns (backups, finished); not finished when more than
    ``budget`` backups were needed (the caller then goes on with full sweeps from V).

    ``moved`` (float64), ``queued`` (bool) and ``queue`` (int32), of n_states each, are scratch:
    only the entries of active states are read, after being set here (predecessors have rows).
    """
    S = V.shape[0]
    for i in range(active.shape[0]):
        s = active[i]
        moved[s] = 0.0  # change of V(s) not yet propagated to its predecessors
        queued[s] = False
    head = 0
    tail = 0
    size = 0
    for i in range(active.shape[0]):
        s = active[i]
        if change[s] > theta:
            for j in range(pred_ptr[s], pred_ptr[s + 1]):
                p = pred[j]
                if not queued[p]:
                    queued[p] = True
                    queue[tail] = p
                    tail = tail + 1 if tail + 1 < S else 0
                    size += 1
        else:
            moved[s] = change[s]
    backups = 0
    while size > 0:
        if backups > budget:
            return backups, False
        s = queue[head]
        head = head + 1 if head + 1 < S else 0
        size -= 1
        queued[s] = False
        v = _backup(s, state_ptr, state_rows, has_unknown, g_rbar, g_eptr, g_succ, g_sp, gamma, unknown, V)
        moved[s] += abs(v - V[s])
        V[s] = v
        backups += 1
        if moved[s] > theta:
            moved[s] = 0.0
            for j in range(pred_ptr[s], pred_ptr[s + 1]):
                p = pred[j]
                if not queued[p]:
                    queued[p] = True
                    queue[tail] = p
                    tail = tail + 1 if tail + 1 < S else 0
                    size += 1
    return backups, True


@njit(cache=True)
def row_q(state_rows, g_eptr, g_rbar, g_succ, g_sp, gamma, V, q):
    """Q of every row from V (eq. 3) into ``q``, in state order (row k is the compact row
    ``state_rows[k]``)."""
    for k in range(state_rows.shape[0]):
        r = state_rows[k]
        acc = 0.0
        for e in range(g_eptr[r], g_eptr[r + 1]):
            acc += g_sp[e] * V[g_succ[e]]
        q[k] = g_rbar[r] + gamma * acc  # eq. 3


@njit(cache=True)
def rows_sorted(row_state, row_action, n_actions):
    """Whether the rows are strictly increasing in (state, action)."""
    for k in range(1, row_state.shape[0]):
        if row_state[k] * n_actions + row_action[k] <= row_state[k - 1] * n_actions + row_action[k - 1]:
            return False
    return True


@njit(cache=True)
def state_visits(n_states, row_state, row_visits):
    """The model's transitions from each state: the sum of its rows' visits."""
    out = np.zeros(n_states, np.float64)
    for k in range(row_state.shape[0]):
        out[row_state[k]] += row_visits[k]
    return out


@njit(cache=True)
def ties(q, out):
    """The greedy actions of ``q``: those within 1e-9 (relative to the best, absolute below 1) of
    the best, ascending, into ``out``; returns how many."""
    m = q.max()
    floor = m - 1e-9 * max(1.0, abs(m))
    n = 0
    for a in range(q.shape[0]):
        if q[a] >= floor:
            out[n] = a
            n += 1
    return n


@njit(cache=True)
def greedy(state_ptr, row_action, qrow, state, unknown, q, out):
    """:func:`ties` of the state's Q (``q`` is scratch of n_actions): its rows' Q, ``unknown`` for
    the actions that are not rows."""
    q[:] = unknown
    for j in range(state_ptr[state], state_ptr[state + 1]):
        q[row_action[j]] = qrow[j]
    return ties(q, out)


@njit(cache=True)
def fold_returns(ret_key, ret_n, ret_sum, keys, returns, out_key, out_n, out_sum):
    """Planner ``dp_robust``'s table of returns with one trial's added: pair ``keys[j]`` (distinct
    pairs s*A+a, ascending) has one more trial and ``returns[j]`` more in its sum; a pair new to
    the table enters with 0 trials and a sum of 0.0 first. The table is sorted by key. The new
    table goes to the first entries of ``out_key``, ``out_n``, ``out_sum`` (room for
    len(ret_key) + len(keys) each; arrays filled in place, as a returned array costs microseconds
    to box); returns its length."""
    n, m = ret_key.shape[0], keys.shape[0]
    n_new = 0
    i = 0
    for j in range(m):
        while i < n and ret_key[i] < keys[j]:
            i += 1
        n_new += i == n or ret_key[i] != keys[j]
    i = 0
    j = 0
    for o in range(n + n_new):
        if j < m and (i == n or keys[j] <= ret_key[i]):
            old_n, old_sum = 0, 0.0
            if i < n and ret_key[i] == keys[j]:
                old_n, old_sum = ret_n[i], ret_sum[i]
                i += 1
            out_key[o], out_n[o], out_sum[o] = keys[j], old_n + 1, old_sum + returns[j]
            j += 1
        else:
            out_key[o], out_n[o], out_sum[o] = ret_key[i], ret_n[i], ret_sum[i]
            i += 1
    return n + n_new


@njit(cache=True)
def row_returns(ret_key, ret_n, ret_sum, row_state, row_action, n_actions, k, out):
    """Each row's returns from the table of :func:`fold_returns`, into ``out`` (2 x n_rows): the
    weight m / (m + k) of the returns (m the pair's trials, 0 for a pair not in the table) and
    their mean (0 without).

    Rows in (state, action) order (the usual case) meet the table in one merge walk; a row
    before its predecessor finds its place by binary search."""
    K, n = row_state.shape[0], ret_key.shape[0]
    weight, mean = out[0], out[1]
    i = 0  # the first table entry >= the previous row's key
    prev = -1
    for r in range(K):
        key = row_state[r] * n_actions + row_action[r]
        if key < prev:
            i = np.searchsorted(ret_key, key)
        else:
            while i < n and ret_key[i] < key:
                i += 1
        prev = key
        hit = i < n and ret_key[i] == key
        m = float(ret_n[i]) if hit else 0.0
        total = ret_sum[i] if hit else 0.0
        mean[r] = total / max(m, 1.0)
        weight[r] = m / (m + k)


@njit(cache=True, fastmath=True)
def read_once(active, has_unknown, bounds, gdeg, g_rbar, g_state, g_succ, g_sp):
    """Read every model array a sweep reads, once, without the V gather and the max scatter:
    the memory floor of a sweep (separate vectorised sums, so memory, not adds, is the limit)."""
    n = 0
    for i in range(active.shape[0]):
        n += active[i]
    for i in range(has_unknown.shape[0]):
        n += has_unknown[i]
    for g in range(gdeg.shape[0]):
        n += bounds[g] + gdeg[g]
    for r in range(g_state.shape[0]):
        n += g_state[r]
    for e in range(g_succ.shape[0]):
        n += g_succ[e]
    acc = 0.0
    for r in range(g_rbar.shape[0]):
        acc += g_rbar[r]
    for e in range(g_sp.shape[0]):
        acc += g_sp[e]
    return acc + n
