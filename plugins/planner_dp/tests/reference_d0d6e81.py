"""The planners ``dp`` and ``dp_robust`` as they were at d0d6e81, before the fast path (the
compact model rebuilt on every plan, the returns' outcome mixed in as a new model, the returns in
dicts, acting through a dense Q vector): the reference the tests hold the fast path to, bit for
bit. Kernels that did not change (sweep, build_predecessors, rows_sorted) are the package's; row_q
(since computed in state order) is kept here as it was.
"""

import numpy as np
from modlearn import PlanningModel
from modlearn_planner_dp import kernels as k
from modlearn_planner_dp.kernels import _backup
from numba import njit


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


def sorted_rows(model):
    A = model.n_actions
    if k.rows_sorted(model.row_state, model.row_action, A):
        return (model.row_state, model.row_action, model.indptr, model.next_state, model.prob, model.reward,
                model.terminal)
    key = model.row_state.astype(np.int64) * A + model.row_action
    order = np.argsort(key, kind="stable")
    lengths = np.diff(model.indptr)[order]
    indptr = np.zeros(len(order) + 1, np.int64)
    np.cumsum(lengths, out=indptr[1:])
    starts = model.indptr[:-1][order]
    edges = np.repeat(starts - indptr[:-1], lengths) + np.arange(indptr[-1])
    return (model.row_state[order], model.row_action[order], indptr, model.next_state[edges],
            model.prob[edges], model.reward[edges], model.terminal[edges])


def with_outcome(model, weight, value):
    K = model.n_rows
    deg = np.diff(model.indptr)
    indptr = np.zeros(K + 1, np.int64)
    np.cumsum(deg + 1, out=indptr[1:])
    E = int(indptr[-1])
    extra = indptr[1:] - 1
    old = np.ones(E, bool)
    old[extra] = False
    keep = np.repeat(1.0 - weight, deg)
    next_state = np.empty(E, np.int64)
    prob = np.empty(E, np.float64)
    reward = np.empty(E, np.float64)
    terminal = np.empty(E, np.bool_)
    next_state[old], next_state[extra] = model.next_state, model.row_state
    prob[old], prob[extra] = model.prob * keep, weight
    reward[old], reward[extra] = model.reward, value
    terminal[old], terminal[extra] = model.terminal, True
    return PlanningModel(model.n_states, model.n_actions, model.row_state, model.row_action, indptr, next_state,
                         prob, reward, terminal, row_visits=model.row_visits)


def sample_posterior(model, prior_mass, unknown, rng):
    counts = np.rint(model.prob * np.repeat(np.asarray(model.row_visits, np.float64), np.diff(model.indptr)))
    g = rng.gamma(np.maximum(counts, 1e-12))
    g_new = rng.gamma(prior_mass, size=model.n_rows)
    row = np.repeat(np.arange(model.n_rows), np.diff(model.indptr))
    total = np.bincount(row, weights=g, minlength=model.n_rows) + g_new
    w_new = g_new / total
    sampled = PlanningModel(model.n_states, model.n_actions, model.row_state, model.row_action, model.indptr,
                            model.next_state, g / total[row] / np.maximum(1.0 - w_new[row], 1e-300), model.reward,
                            model.terminal, row_visits=model.row_visits)
    return with_outcome(sampled, w_new, np.full(model.n_rows, unknown))


class OldRobust:
    """``dp_robust`` of d0d6e81 (all options off: ``dp``), its config the new planner's."""

    def __init__(self, cfg, n_states, n_actions, seed=0):
        self.config, self.n_states, self.n_actions = cfg, n_states, n_actions
        self.rng = np.random.default_rng(seed)
        self.gamma = float(cfg.gamma)
        self.unknown = float(cfg.r_max / (1.0 - cfg.gamma) if cfg.unknown == "optimistic" else cfg.unknown_value)
        self.theta = cfg.tol * (1.0 - self.gamma) / self.gamma if self.gamma > 0 else np.inf
        self.V = np.full(n_states, self.unknown)
        self._solved = False
        self._state_ptr = np.zeros(n_states + 1, np.int64)
        self._row_action = np.zeros(0, np.int64)
        self._qrow = np.zeros(0, np.float64)
        self._state_visits = np.zeros(n_states, np.float64)
        self._trial, self._folded, self._ret_n, self._ret_sum = [], True, {}, {}
        self.stats = {}

    def begin_trial(self):
        self._fold_returns()
        self._trial = []

    def observe(self, t):
        s, a, s2, r, term = t
        self._trial.append((int(s), int(a), int(s2), float(r), bool(term)))
        self._folded = False

    def _fold_returns(self):
        if self._folded or getattr(self.config, "return_weight", 0.0) <= 0 or not self._trial:
            self._folded = True
            return
        g, A = 0.0, self.n_actions
        first = {}
        for s, a, _s2, r, _t in reversed(self._trial):
            g = r + self.gamma * g
            first[s * A + a] = g
        for key, ret in first.items():
            self._ret_n[key] = self._ret_n.get(key, 0) + 1
            self._ret_sum[key] = self._ret_sum.get(key, 0.0) + ret
        self._folded = True

    def plan(self, model):
        cfg = self.config
        self._fold_returns()
        if getattr(cfg, "bonus", 0.0) > 0:
            bonus = np.repeat(cfg.bonus / np.sqrt(np.maximum(np.asarray(model.row_visits, np.float64), 1.0)),
                              np.diff(model.indptr))
            model = PlanningModel(model.n_states, model.n_actions, model.row_state, model.row_action, model.indptr,
                                  model.next_state, model.prob, model.reward + bonus, model.terminal,
                                  row_visits=model.row_visits)
        if getattr(cfg, "posterior", False):
            model = sample_posterior(model, cfg.prior_mass, self.unknown, self.rng)
        if getattr(cfg, "return_weight", 0.0) > 0 and self._ret_n:
            keys = model.row_state.astype(np.int64) * self.n_actions + model.row_action
            m = np.array([self._ret_n.get(x, 0) for x in keys.tolist()], np.float64)
            mean = np.array([self._ret_sum.get(x, 0.0) for x in keys.tolist()], np.float64) / np.maximum(m, 1.0)
            model = with_outcome(model, m / (m + cfg.return_weight), mean)
        self._plan_dp(model)

    def _plan_dp(self, model):
        rs, ra, indptr, nxt, prob, rew, term = sorted_rows(model)
        (state_ptr, active, has_unknown, state_rows, bounds, gdeg, g_rbar, g_state, g_eptr, g_succ, g_sp) = build(
            model.n_states, model.n_actions, np.ascontiguousarray(rs, np.int64), np.ascontiguousarray(indptr, np.int64),
            np.ascontiguousarray(nxt, np.int64), np.ascontiguousarray(prob, np.float64),
            np.ascontiguousarray(rew, np.float64), np.ascontiguousarray(term, np.bool_),
            np.zeros(0, np.uint16 if model.n_states <= 2**16 else np.int32))
        pred = None
        args = (active, has_unknown, bounds, gdeg, g_rbar, g_state, g_succ, g_sp)
        g, unk, V = self.gamma, self.unknown, self.V
        visits = model.row_visits if model.row_visits is not None else np.zeros(model.n_rows)
        state_visits = per_state(self.n_states, np.ascontiguousarray(model.row_state, np.int64),
                                 np.ascontiguousarray(visits, np.float64), state_ptr, V, unk)
        Vn = np.empty_like(V)
        change = np.zeros_like(V)
        cfg = self.config
        mode = cfg.replan if self._solved else "sweep"
        n_active = max(1, len(active))
        budget = int(cfg.incremental_budget * n_active)
        sweeps, delta, used_worklist, prev_moved = 0, np.inf, False, 0
        while sweeps < cfg.max_sweeps:
            delta, n_moved = k.sweep(*args, g, unk, V, Vn, change, self.theta)
            sweeps += 1
            if delta <= self.theta:
                break
            if not used_worklist and (
                mode == "incremental"
                or (mode == "auto" and n_moved <= cfg.auto_frontier * n_active and n_moved <= prev_moved)
            ):
                used_worklist = True
                if pred is None:
                    pred = k.build_predecessors(self.n_states, g_state, g_eptr, g_succ)
                _extra, finished = worklist(active, has_unknown, g_rbar, g_succ, g_sp, g, unk, V, change,
                                            state_ptr, state_rows, g_eptr, *pred, self.theta, budget)
                if finished:
                    break
            prev_moved = n_moved
        self._qrow = row_q(state_rows, bounds, gdeg, g_rbar, g_succ, g_sp, g, V)
        self._state_ptr = state_ptr
        self._row_action = np.ascontiguousarray(ra, np.int64)
        if model.row_visits is not None:
            self._state_visits = state_visits
        self._solved = True
        self.stats = {"mode": f"{mode}+worklist" if used_worklist else mode, "sweeps": sweeps}

    def q_values(self, state):
        q = np.full(self.n_actions, self.unknown)
        lo, hi = self._state_ptr[state], self._state_ptr[state + 1]
        if hi > lo:
            q[self._row_action[lo:hi]] = self._qrow[lo:hi]
        return q

    def act(self, state, *, explore=True):
        rng = self.rng
        cfg = self.config
        if explore and cfg.epsilon > 0:
            c = cfg.epsilon_visits
            eps = cfg.epsilon if c is None else cfg.epsilon * c / (c + float(self._state_visits[int(state)]))
            if rng.random() < eps:
                return int(rng.integers(self.n_actions))
        q = self.q_values(int(state))
        m = q.max()
        ties = np.flatnonzero(q >= m - 1e-9 * max(1.0, abs(m)))
        if len(ties) == 1:
            return int(ties[0])
        return int(ties[rng.integers(len(ties))])
