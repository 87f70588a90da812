"""numba kernels of the DP planner. Imported on first use, so that registering the plugin stays fast.

The sweep works on a compact copy of the model (see :func:`build`):

* rows sorted by (state, action); ``state_ptr[s]:state_ptr[s+1]`` are the rows of state s;
* ``rbar[k] = sum_e P_e R_e`` over all edges of row k (terminal ones included);
* ``succ``/``sp`` the non-terminal edges only, ``sptr[k]:sptr[k+1]`` those of row k;

so that eq. 3 becomes  Q(s,a) = rbar(s,a) + gamma * sum_{s' non-terminal} P(s'|s,a) V(s'),
with V(s) = max_a Q(s,a), and an unknown (s, a) worth ``unknown`` when s has one.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def build(n_states, n_actions, row_state, indptr, next_state, prob, reward, terminal):
    """The compact arrays and the reverse index (predecessor states of each state)."""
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
    n_live = 0
    for e in range(next_state.shape[0]):
        if not terminal[e]:
            n_live += 1
    rbar = np.zeros(K, np.float64)
    sptr = np.empty(K + 1, np.int64)
    succ = np.empty(n_live, np.int32)
    sp = np.empty(n_live, np.float64)
    pred_ptr = np.zeros(n_states + 1, np.int64)
    j = 0
    sptr[0] = 0
    for k in range(K):
        acc = 0.0
        for e in range(indptr[k], indptr[k + 1]):
            acc += prob[e] * reward[e]
            if not terminal[e]:
                succ[j] = next_state[e]
                sp[j] = prob[e]
                pred_ptr[next_state[e] + 1] += 1
                j += 1
        rbar[k] = acc
        sptr[k + 1] = j
    for s in range(n_states):
        pred_ptr[s + 1] += pred_ptr[s]
    fill = pred_ptr[:-1].copy()
    pred = np.empty(n_live, np.int32)
    for k in range(K):
        s = row_state[k]
        for e in range(sptr[k], sptr[k + 1]):
            t = succ[e]
            pred[fill[t]] = s
            fill[t] += 1
    return state_ptr, active, has_unknown, rbar, sptr, succ, sp, pred_ptr, pred


@njit(cache=True, inline="always")
def _backup(s, state_ptr, has_unknown, rbar, sptr, succ, sp, gamma, unknown, V):
    """max_a Q(s, a) with Q from eq. 3; unknown actions are worth ``unknown``."""
    best = unknown if has_unknown[s] else -np.inf
    for k in range(state_ptr[s], state_ptr[s + 1]):
        acc = 0.0
        for e in range(sptr[k], sptr[k + 1]):
            acc += sp[e] * V[succ[e]]
        q = rbar[k] + gamma * acc  # eq. 3
        if q > best:
            best = q
    return best


@njit(cache=True)
def gs_sweep(active, state_ptr, has_unknown, rbar, sptr, succ, sp, gamma, unknown, V):
    """One Gauss-Seidel sweep of eq. 3 over the states that have rows; the largest change."""
    delta = 0.0
    for i in range(active.shape[0]):
        s = active[i]
        v = _backup(s, state_ptr, has_unknown, rbar, sptr, succ, sp, gamma, unknown, V)
        d = abs(v - V[s])
        if d > delta:
            delta = d
        V[s] = v
    return delta


@njit(cache=True)
def jacobi_sweep(active, state_ptr, has_unknown, rbar, sptr, succ, sp, gamma, unknown, V, out):
    """One synchronous sweep (textbook value iteration): ``out`` from ``V``; the largest change."""
    delta = 0.0
    for i in range(active.shape[0]):
        s = active[i]
        v = _backup(s, state_ptr, has_unknown, rbar, sptr, succ, sp, gamma, unknown, V)
        d = abs(v - V[s])
        if d > delta:
            delta = d
        out[s] = v
    return delta


@njit(cache=True)
def incremental(active, state_ptr, has_unknown, rbar, sptr, succ, sp, pred_ptr, pred, gamma, unknown, V, theta, budget):
    """Warm re-planning: one Gauss-Seidel sweep finds the states whose value moved by more than
    ``theta``; then only their predecessors are backed up again, from a FIFO work list, until no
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
    size = 0
    backups = 0
    for i in range(active.shape[0]):
        s = active[i]
        v = _backup(s, state_ptr, has_unknown, rbar, sptr, succ, sp, gamma, unknown, V)
        moved[s] += abs(v - V[s])
        V[s] = v
        backups += 1
        if moved[s] > theta:
            moved[s] = 0.0
            for j in range(pred_ptr[s], pred_ptr[s + 1]):
                p = pred[j]
                if not queued[p]:
                    queued[p] = True
                    queue[(head + size) % S] = p
                    size += 1
    while size > 0:
        if backups > budget:
            return backups, False
        s = queue[head]
        head = (head + 1) % S
        size -= 1
        queued[s] = False
        v = _backup(s, state_ptr, has_unknown, rbar, sptr, succ, sp, gamma, unknown, V)
        moved[s] += abs(v - V[s])
        V[s] = v
        backups += 1
        if moved[s] > theta:
            moved[s] = 0.0
            for j in range(pred_ptr[s], pred_ptr[s + 1]):
                p = pred[j]
                if not queued[p]:
                    queued[p] = True
                    queue[(head + size) % S] = p
                    size += 1
    return backups, True


@njit(cache=True)
def row_q(rbar, sptr, succ, sp, gamma, V):
    """Q of every row from V (eq. 3)."""
    K = rbar.shape[0]
    q = np.empty(K, np.float64)
    for k in range(K):
        acc = 0.0
        for e in range(sptr[k], sptr[k + 1]):
            acc += sp[e] * V[succ[e]]
        q[k] = rbar[k] + gamma * acc  # eq. 3
    return q


@njit(cache=True)
def read_once(active, state_ptr, has_unknown, rbar, sptr, succ, sp):
    """Read every array a sweep reads, once, in the sweep's order, without the V gather: the
    memory floor of a sweep."""
    acc = 0.0
    n = 0
    for i in range(active.shape[0]):
        s = active[i]
        n += state_ptr[s + 1] + has_unknown[s]
    for k in range(rbar.shape[0]):
        acc += rbar[k] + sptr[k]
    for e in range(sp.shape[0]):
        acc += sp[e] + succ[e]
    return acc + n
