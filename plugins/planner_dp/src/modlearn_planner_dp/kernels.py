"""numba kernels of the DP planner. Imported on first use, so that registering the plugin stays fast.

The sweep works on a compact copy of the model (see :func:`build`):

* rows grouped by their number of non-terminal edges (``bounds``/``gdeg``), in state order inside
  a group; ``g_state[r]`` is row r's state, ``g_rbar[r] = sum_e P_e R_e`` over all of its edges
  (terminal ones included), ``g_succ``/``g_sp`` its non-terminal edges from ``g_eptr[r]``;
* ``state_rows[state_ptr[s]:state_ptr[s+1]]`` are the rows of state s (for single backups);
* ``pred[pred_ptr[s]:pred_ptr[s+1]]`` the states with an edge to s;

so that eq. 3 becomes  Q(s,a) = rbar(s,a) + gamma * sum_{s' non-terminal} P(s'|s,a) V(s'),
with V(s) = max_a Q(s,a), and an unknown (s, a) worth ``unknown`` when s has one.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def build(n_states, n_actions, row_state, indptr, next_state, prob, reward, terminal):
    """The compact arrays (rows grouped by their number of non-terminal edges) and the reverse
    index (predecessor states of each state). ``row_state`` must be sorted."""
    K = row_state.shape[0]
    state_ptr = np.zeros(n_states + 1, np.int64)
    for k in range(K):
        state_ptr[row_state[k] + 1] += 1
    n_active = 0
    for s in range(n_states):
        if state_ptr[s + 1] > 0:
            n_active += 1
        state_ptr[s + 1] += state_ptr[s]
    active = np.empty(n_active, np.int32)
    has_unknown = np.zeros(n_states, np.bool_)
    j = 0
    for s in range(n_states):
        n_rows = state_ptr[s + 1] - state_ptr[s]
        if n_rows > 0:
            active[j] = s
            j += 1
        has_unknown[s] = n_rows < n_actions
    # degree of each row (non-terminal edges) and its expected reward
    deg = np.zeros(K, np.int64)
    rbar_k = np.zeros(K, np.float64)
    max_deg = 0
    for k in range(K):
        acc = 0.0
        d = 0
        for e in range(indptr[k], indptr[k + 1]):
            acc += prob[e] * reward[e]
            if not terminal[e]:
                d += 1
        rbar_k[k] = acc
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
    slot = n_of_deg[:-1].copy()
    state_rows = np.empty(K, np.int32)  # grouped index of the k-th row in state order
    for k in range(K):
        state_rows[k] = slot[deg[k]]
        slot[deg[k]] += 1
    g_rbar = np.empty(K, np.float64)
    g_state = np.empty(K, np.int32)
    g_eptr = np.empty(K + 1, np.int64)
    for k in range(K):
        r = state_rows[k]
        g_rbar[r] = rbar_k[k]
        g_state[r] = row_state[k]
        g_eptr[r + 1] = deg[k]
    g_eptr[0] = 0
    for r in range(K):
        g_eptr[r + 1] += g_eptr[r]
    n_live = g_eptr[K]
    g_succ = np.empty(n_live, np.int32)
    g_sp = np.empty(n_live, np.float64)
    pred_ptr = np.zeros(n_states + 1, np.int64)
    for k in range(K):
        j = g_eptr[state_rows[k]]
        for e in range(indptr[k], indptr[k + 1]):
            if not terminal[e]:
                g_succ[j] = next_state[e]
                g_sp[j] = prob[e]
                pred_ptr[next_state[e] + 1] += 1
                j += 1
    for s in range(n_states):
        pred_ptr[s + 1] += pred_ptr[s]
    fill = pred_ptr[:-1].copy()
    pred = np.empty(n_live, np.int32)
    for k in range(K):
        s = row_state[k]
        r = state_rows[k]
        for e in range(g_eptr[r], g_eptr[r + 1]):
            t = g_succ[e]
            pred[fill[t]] = s
            fill[t] += 1
    return (state_ptr, active, has_unknown, state_rows, bounds, gdeg, g_rbar, g_state, g_eptr, g_succ, g_sp,
            pred_ptr, pred)


@njit(cache=True, inline="always")
def _backup(s, state_ptr, state_rows, has_unknown, g_rbar, g_eptr, g_succ, g_sp, gamma, unknown, V):
    """max_a Q(s, a) with Q from eq. 3; unknown actions are worth ``unknown``."""
    best = unknown if has_unknown[s] else -np.inf
    for j in range(state_ptr[s], state_ptr[s + 1]):
        r = state_rows[j]
        acc = 0.0
        for e in range(g_eptr[r], g_eptr[r + 1]):
            acc += g_sp[e] * V[g_succ[e]]
        best = max(best, g_rbar[r] + gamma * acc)  # eq. 3
    return best


@njit(cache=True, inline="always")
def _values(active, has_unknown, bounds, gdeg, g_rbar, g_state, g_succ, g_sp, gamma, unknown, V, Vn):
    """Vn(s) = max_a Q(s, a), Q from V by eq. 3, for every state with rows.

    Rows are visited group by group, each group's rows having the same number of successors, so
    the inner loop has a fixed trip count (no branch misses) and the max is taken by scatter."""
    for i in range(active.shape[0]):
        s = active[i]
        Vn[s] = unknown if has_unknown[s] else -np.inf
    e = 0
    for g in range(gdeg.shape[0]):
        d = gdeg[g]
        for r in range(bounds[g], bounds[g + 1]):
            acc = 0.0
            for j in range(d):
                acc += g_sp[e + j] * V[g_succ[e + j]]
            e += d
            s = g_state[r]
            Vn[s] = max(Vn[s], g_rbar[r] + gamma * acc)  # eq. 3


@njit(cache=True)
def sweep(active, has_unknown, bounds, gdeg, g_rbar, g_state, g_succ, g_sp, gamma, unknown, V, Vn):
    """One synchronous value-iteration sweep of eq. 3 (V <- max_a Q); the largest change of V."""
    _values(active, has_unknown, bounds, gdeg, g_rbar, g_state, g_succ, g_sp, gamma, unknown, V, Vn)
    delta = 0.0
    for i in range(active.shape[0]):
        s = active[i]
        delta = max(delta, abs(Vn[s] - V[s]))
        V[s] = Vn[s]
    return delta


@njit(cache=True)
def incremental(active, has_unknown, bounds, gdeg, g_rbar, g_state, g_succ, g_sp, gamma, unknown, V, Vn,
                state_ptr, state_rows, g_eptr, pred_ptr, pred, theta, budget):  # fmt: skip
    """Warm re-planning: one sweep finds the states whose value moved by more than ``theta``;
    then only their predecessors are backed up again, from a FIFO work list, until no state has
    moved by more than ``theta`` since its predecessors were last backed up.

    Every state then has a Bellman residual <= gamma * theta, the same stopping guarantee as a
    sweep with largest change <= theta. Returns (backups, finished); not finished when more than
    ``budget`` backups were needed (the caller then goes on with full sweeps from V).
    """
    S = V.shape[0]
    _values(active, has_unknown, bounds, gdeg, g_rbar, g_state, g_succ, g_sp, gamma, unknown, V, Vn)
    moved = np.zeros(S, np.float64)  # change of V(s) not yet propagated to its predecessors
    queued = np.zeros(S, np.bool_)
    queue = np.empty(S, np.int32)
    head = 0
    tail = 0
    size = 0
    for i in range(active.shape[0]):
        s = active[i]
        d = abs(Vn[s] - V[s])
        V[s] = Vn[s]
        if d > theta:
            for j in range(pred_ptr[s], pred_ptr[s + 1]):
                p = pred[j]
                if not queued[p]:
                    queued[p] = True
                    queue[tail] = p
                    tail = tail + 1 if tail + 1 < S else 0
                    size += 1
        else:
            moved[s] = d
    backups = active.shape[0]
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
def row_q(state_rows, g_rbar, g_eptr, g_succ, g_sp, gamma, V):
    """Q of every row, in state order, from V (eq. 3)."""
    K = state_rows.shape[0]
    q = np.empty(K, np.float64)
    for k in range(K):
        r = state_rows[k]
        acc = 0.0
        for e in range(g_eptr[r], g_eptr[r + 1]):
            acc += g_sp[e] * V[g_succ[e]]
        q[k] = g_rbar[r] + gamma * acc  # eq. 3
    return q


@njit(cache=True)
def read_once(active, has_unknown, bounds, gdeg, g_rbar, g_state, g_succ, g_sp):
    """Read every model array a sweep reads, once, in the sweep's order, without the V gather
    and the max scatter: the memory floor of a sweep."""
    acc = 0.0
    for i in range(active.shape[0]):
        acc += active[i] + has_unknown[active[i]]
    for g in range(gdeg.shape[0]):
        acc += bounds[g] + gdeg[g]
    for r in range(g_rbar.shape[0]):
        acc += g_rbar[r] + g_state[r]
    for e in range(g_sp.shape[0]):
        acc += g_sp[e] + g_succ[e]
    return acc
