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
def build(n_states, n_actions, row_state, indptr, next_state, prob, reward, terminal, index):
    """The compact arrays, rows grouped by their number of non-terminal edges. ``row_state``
    must be sorted; state indices are stored with the dtype of ``index`` (uint16 when the states
    fit, which cuts the bytes a sweep reads)."""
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
    # degree of each row (non-terminal edges) and its expected reward; terminal and rewarded
    # edges are rare, so they are found by a flat scan and placed by binary search
    deg = np.empty(K, np.int64)
    for k in range(K):
        deg[k] = indptr[k + 1] - indptr[k]
    rbar_k = np.zeros(K, np.float64)
    for e in range(next_state.shape[0]):
        if terminal[e] or reward[e] != 0.0:
            k = np.searchsorted(indptr, e, side="right") - 1
            rbar_k[k] += prob[e] * reward[e]
            if terminal[e]:
                deg[k] -= 1
    max_deg = 0
    for k in range(K):
        if deg[k] > max_deg:
            max_deg = deg[k]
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
    g_rbar = np.empty(K, np.float64)
    g_state = np.empty(K, index.dtype)
    g_eptr = np.empty(K + 1, np.int64)
    g_succ = np.empty(n_live, index.dtype)
    g_sp = np.empty(n_live, np.float64)
    for k in range(K):
        d = deg[k]
        r = slot[d]
        slot[d] += 1
        state_rows[k] = r
        g_rbar[r] = rbar_k[k]
        g_state[r] = row_state[k]
        j = edge_slot[d]
        edge_slot[d] += d
        g_eptr[r] = j
        for e in range(indptr[k], indptr[k + 1]):
            if not terminal[e]:
                g_succ[j] = next_state[e]
                g_sp[j] = prob[e]
                j += 1
    g_eptr[K] = n_live
    return state_ptr, active, has_unknown, state_rows, bounds, gdeg, g_rbar, g_state, g_eptr, g_succ, g_sp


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
def worklist(active, has_unknown, g_rbar, g_succ, g_sp, gamma, unknown, V, change,
             state_ptr, state_rows, g_eptr, pred_ptr, pred, theta, budget):  # fmt: skip
    """Finish a solve after a sweep whose per-state changes are ``change``: back up only the
    predecessors of states that moved by more than ``theta``, from a FIFO work list, until no
    state has moved by more than ``theta`` since its predecessors were last backed up.

    Every state then has a Bellman residual <= gamma * theta, the same stopping guarantee as a
    sweep with largest change <= theta. Returns (backups, finished); not finished when more than
    ``budget`` backups were needed (the caller then goes on with full sweeps from V).
    """
    S = V.shape[0]
    moved = np.zeros(S, np.float64)  # change of V(s) not yet propagated to its predecessors
    queued = np.zeros(S, np.bool_)
    queue = np.empty(S, np.int32)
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
def row_q(state_rows, bounds, gdeg, g_rbar, g_succ, g_sp, gamma, V):
    """Q of every row from V (eq. 3), computed in group order, returned in state order."""
    K = state_rows.shape[0]
    qg = np.empty(K, np.float64)
    e = 0
    for g in range(gdeg.shape[0]):
        d = gdeg[g]
        for r in range(bounds[g], bounds[g + 1]):
            acc = 0.0
            for j in range(d):
                acc += g_sp[e + j] * V[g_succ[e + j]]
            e += d
            qg[r] = g_rbar[r] + gamma * acc  # eq. 3
    q = np.empty(K, np.float64)
    for k in range(K):
        q[k] = qg[state_rows[k]]
    return q


@njit(cache=True)
def rows_sorted(row_state, row_action, n_actions):
    """Whether the rows are strictly increasing in (state, action)."""
    for k in range(1, row_state.shape[0]):
        if row_state[k] * n_actions + row_action[k] <= row_state[k - 1] * n_actions + row_action[k - 1]:
            return False
    return True


@njit(cache=True)
def per_state(n_states, row_state, row_visits, state_ptr, V, unknown):
    """The model's transitions from each state (the sum of its rows' visits), and V = ``unknown``
    for the states with no known action."""
    out = np.zeros(n_states, np.float64)
    for k in range(row_state.shape[0]):
        out[row_state[k]] += row_visits[k]
    for s in range(n_states):
        if state_ptr[s + 1] == state_ptr[s]:
            V[s] = unknown
    return out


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
