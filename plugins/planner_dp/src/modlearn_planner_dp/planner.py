"""Planner ``dp``: the action values of paper section 3.2 by value iteration over a sparse model.

    Q(s,a) = sum_s' P(s'|s,a) [ R(s,a,s') + gamma max_a' Q(s',a') ]        (eq. 3)

The sum runs over the model's edges only; a terminal edge contributes its reward and no future
value. A pair that is not a row of the model is *unknown* and worth a constant: ``unknown_value``
(default 0) or, with ``unknown="optimistic"``, R-max style ``r_max / (1 - gamma)``.

Solving: synchronous value-iteration sweeps until the largest change of V in a sweep is at most
``theta = tol (1 - gamma) / gamma``, which bounds the error of V by ``tol`` (sup norm). After the
first solve, ``plan`` warm-starts from the previous V (``replan="sweep"``, the default); with
``replan="incremental"`` it backs up, after one full sweep, only the predecessors of states that
moved by more than theta (work-list value iteration, the cheap-per-backup form of prioritized
sweeping), falling back to full sweeps beyond ``incremental_budget`` sweeps' worth of backups.
No model diff is needed: the first warm sweep finds every state the new experience changed.
The work list is 3-4x faster on models recorded from the simulator (local dynamics) and 1.5x
slower on uniformly random successors, where a change reaches every state (see README).

The compact model a sweep reads (:class:`CompactModel`) is kept between plans: when the new
model's structure arrays (rows and edges) are the very arrays of the last one (predictor
``counts`` keeps them until a trial brings a new pair or successor, and never modifies a model's
arrays in place), only its values (eq. 1's P, eq. 2's R) are refilled; the reverse index of the
work list and the per-state scratch arrays are kept too. So a re-plan costs O(rows + edges +
backups), not O(states). A caller that changes a model's arrays in place must pass new arrays.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Literal

import numpy as np
from modlearn import ComponentConfig, Planner, PlanningModel
from pydantic import Field

_WORD = (1 << 64) - 1


def _generator_words(rng: np.random.Generator) -> np.ndarray:
    """A PCG64 generator's state as six uint64 words (state and increment, 128 bits each, high
    word first; has_uint32; uinteger), for a :meth:`Planner.state_dict`."""
    st = rng.bit_generator.state
    if st["bit_generator"] != "PCG64":
        raise TypeError(f"_generator_words: a {st['bit_generator']} generator, not PCG64")
    s, inc = int(st["state"]["state"]), int(st["state"]["inc"])
    return np.array([s >> 64, s & _WORD, inc >> 64, inc & _WORD, st["has_uint32"], st["uinteger"]], np.uint64)


def _generator_from_words(words: np.ndarray) -> np.random.Generator:
    """The generator :func:`_generator_words` described; ``ValueError`` if ``words`` are not such."""
    if words.dtype != np.uint64 or words.shape != (6,):
        raise ValueError(f"rng: {words.dtype} array of shape {words.shape}, not six uint64 words")
    w = [int(x) for x in words]
    if w[4] > 1 or w[5] > 0xFFFFFFFF:
        raise ValueError("rng: has_uint32 or uinteger out of range")
    rng = np.random.Generator(np.random.PCG64())
    state = {"state": w[0] << 64 | w[1], "inc": w[2] << 64 | w[3]}
    rng.bit_generator.state = {"bit_generator": "PCG64", "state": state, "has_uint32": w[4], "uinteger": w[5]}
    return rng


_KERNELS = []  # the kernels module once imported (numba is imported with it, on first use)


def _kernels():
    if not _KERNELS:
        from modlearn_planner_dp import kernels

        _KERNELS.append(kernels)
    return _KERNELS[0]


def _structure(model: PlanningModel) -> tuple[np.ndarray, ...]:
    """The arrays that make a model's structure (its rows and edges), without the edges' values."""
    return model.row_state, model.row_action, model.indptr, model.next_state, model.terminal


def row_order(model: PlanningModel) -> tuple[np.ndarray, np.ndarray] | None:
    """``None`` if the model's rows are sorted by (state, action); else the sorting permutation of
    the rows and the one of the edges (each row's edges kept in their order)."""
    A = model.n_actions
    if _kernels().rows_sorted(model.row_state, model.row_action, A):
        return None
    key = model.row_state.astype(np.int64) * A + model.row_action
    order = np.argsort(key, kind="stable")
    if np.any(np.diff(key[order]) == 0):
        raise ValueError("DPPlanner: the model has two rows for one (state, action)")
    lengths = np.diff(model.indptr)[order]
    indptr = np.zeros(len(order) + 1, np.int64)
    np.cumsum(lengths, out=indptr[1:])
    starts = model.indptr[:-1][order]
    edges = np.repeat(starts - indptr[:-1], lengths) + np.arange(indptr[-1])
    return order, edges


class CompactModel:
    """The arrays a sweep reads (see :mod:`modlearn_planner_dp.kernels`), built from a model's
    structure; :meth:`set_values` refills the edges' values from any model of that structure
    (:meth:`describes`), so a re-plan on a model that only changed its numbers builds nothing."""

    def __init__(self, model: PlanningModel, out_w: np.ndarray | None = None, out_v: np.ndarray | None = None) -> None:
        self.structure = _structure(model)
        perm = row_order(model)
        self._order, self._edges = perm if perm is not None else (None, None)
        rs, ra, indptr, nxt, term = self.structure
        if perm is not None:
            order, edges = perm
            rs, ra, nxt, term = rs[order], ra[order], nxt[edges], term[edges]
            indptr = np.zeros(len(order) + 1, np.int64)
            np.cumsum(np.diff(model.indptr)[order], out=indptr[1:])
        k = _kernels()
        self.indptr = np.ascontiguousarray(indptr, np.int64)
        self.terminal = np.ascontiguousarray(term, np.bool_)
        (self.state_ptr, self.active, self.has_unknown, self.state_rows, self.bounds, self.gdeg, self.g_state,
         self.g_eptr, self.g_succ) = k.build(
            model.n_states, model.n_actions, np.ascontiguousarray(rs, np.int64), self.indptr,
            np.ascontiguousarray(nxt, np.int64), self.terminal,
            np.zeros(0, np.uint16 if model.n_states <= 2**16 else np.int32),
        )  # fmt: skip
        self.g_rbar = np.empty(len(self.state_rows), np.float64)
        self.g_sp = np.empty(len(self.g_succ), np.float64)
        self.row_action = np.ascontiguousarray(ra, np.int64)
        self.n_states = model.n_states
        self._pred = None
        self._sweep_args = (self.active, self.has_unknown, self.bounds, self.gdeg, self.g_rbar, self.g_state,
                            self.g_succ, self.g_sp)  # fmt: skip
        self.set_values(model, out_w, out_v)

    def describes(self, model: PlanningModel) -> bool:
        """Whether ``model``'s structure is the very arrays this was built from. A producer of
        models that keeps its structure arrays (predictor ``counts``) never modifies them in
        place, so the same arrays mean the same rows and edges."""
        rs, ra, indptr, nxt, term = self.structure
        return (model.row_state is rs and model.row_action is ra and model.indptr is indptr
                and model.next_state is nxt and model.terminal is term)  # fmt: skip

    def set_values(self, model: PlanningModel, out_w: np.ndarray | None = None, out_v: np.ndarray | None = None):
        """``g_rbar`` and ``g_sp`` from ``model``'s probabilities and rewards (``model`` of this
        structure), with the extra terminal outcomes ``out_w``/``out_v`` (n_out x n_rows, in the
        model's row order) of :func:`kernels.set_values` when given."""
        prob, reward = model.prob, model.reward
        if out_w is None:
            out_w = out_v = np.zeros((0, model.n_rows))
        if self._order is not None:
            prob, reward = prob[self._edges], reward[self._edges]
            out_w, out_v = out_w[:, self._order], out_v[:, self._order]
        f = np.ascontiguousarray
        _kernels().set_values(self.indptr, f(prob, np.float64), f(reward, np.float64), self.terminal,
                              f(out_w, np.float64), f(out_v, np.float64), self.state_rows, self.g_eptr,
                              self.g_rbar, self.g_sp)  # fmt: skip

    def sweep_args(self):
        """The arrays of one sweep, in the order of ``kernels.sweep`` (one tuple per structure:
        :meth:`set_values` refills ``g_rbar`` and ``g_sp`` in place)."""
        return self._sweep_args

    def backup_args(self):
        """The extra arrays of single-state backups and the reverse index (``kernels.incremental``)."""
        if self._pred is None:  # built only when a work list needs it, once per structure
            self._pred = _kernels().build_predecessors(self.n_states, self.g_state, self.g_eptr, self.g_succ)
        return (self.state_ptr, self.state_rows, self.g_eptr, *self._pred)

    @property
    def sweep_nbytes(self) -> int:
        return sum(x.nbytes for x in self.sweep_args())


class DPPlanner(Planner):
    """Planner ``dp``: eq. 3 over a :class:`modlearn.PlanningModel`, epsilon-greedy acting."""

    kind = "dp"

    class Config(ComponentConfig):
        gamma: float = Field(0.9, ge=0.0, lt=1.0, description="discount rate of eq. 3")
        tol: float = Field(1e-3, gt=0, description="bound on the error of V (sup norm) at convergence")
        max_sweeps: int = Field(10_000, ge=1, description="cap on value-iteration sweeps per plan()")
        replan: Literal["auto", "sweep", "incremental"] = Field(
            "auto",
            description="warm re-plan: full sweeps from the previous V; a work list of changed states after one "
            "sweep; or sweeps until the changing set is small and shrinking, then the work list",
        )
        auto_frontier: float = Field(
            0.02, ge=0, le=1, description="auto: switch to the work list when at most this share of states still moves"
        )
        incremental_budget: float = Field(
            0.5, gt=0, description="work-list backups allowed, in full sweeps' worth, before sweeps take over again"
        )
        unknown: Literal["value", "optimistic"] = Field(
            "value", description="worth of a (s, a) the model does not know: unknown_value, or r_max/(1-gamma)"
        )
        unknown_value: float = Field(0.0, description="with unknown='value': Q of an unknown (s, a)")
        r_max: float = Field(1.0, description="with unknown='optimistic': the largest one-step reward")
        epsilon: float = Field(0.1, ge=0.0, le=1.0, description="probability of a uniformly random action in act()")
        epsilon_visits: float | None = Field(
            None,
            gt=0,
            description="if set (c), exploration fades with how well the state is known: "
            "epsilon(s) = epsilon * c / (c + n(s)), n(s) = the model's transitions from s (row_visits)",
        )

    def __init__(self, config: Config | None = None, *, n_states: int, n_actions: int, seed: int = 0) -> None:
        super().__init__(config)
        self.n_states = int(n_states)
        self.n_actions = int(n_actions)
        self.seed = int(seed)
        self.reseed(self.seed)
        cfg = self.config
        self.gamma = float(cfg.gamma)
        self.unknown = float(cfg.r_max / (1.0 - cfg.gamma) if cfg.unknown == "optimistic" else cfg.unknown_value)
        # stopping rule: a sweep's largest change <= theta bounds ||V - V*|| by tol
        self.theta = cfg.tol * (1.0 - self.gamma) / self.gamma if self.gamma > 0 else np.inf
        self.V = np.full(self.n_states, self.unknown)
        self._solved = False
        self._state_ptr = np.zeros(self.n_states + 1, np.int64)
        self._row_action = np.zeros(0, np.int64)
        self._qrow = np.zeros(0, np.float64)
        self._state_visits: np.ndarray | None = np.zeros(self.n_states, np.float64)
        self._visit_rows: tuple[np.ndarray, np.ndarray] | None = None  # what _state_visits sums, when due
        self._compact: CompactModel | None = None  # the last model's, kept while its structure lasts
        self._scratch = {}  # per-state arrays a solve overwrites: allocated once
        self._q, self._ties = np.empty(self.n_actions), np.empty(self.n_actions, np.int64)
        self.stats: dict[str, float | int | bool | str] = {}

    # --- planning -------------------------------------------------------------------------------

    def plan(self, model: PlanningModel) -> None:
        self._solve(model)

    def _solve(self, model: PlanningModel, out_w: np.ndarray | None = None, out_v: np.ndarray | None = None):
        """Eq. 3 on ``model``, its rows given the extra terminal outcomes ``out_w``/``out_v``
        (n_out x n_rows; see :meth:`CompactModel.set_values`) when not ``None``."""
        if model.n_states != self.n_states or model.n_actions != self.n_actions:
            raise ValueError(
                f"DPPlanner: model is {model.n_states} x {model.n_actions}, planner is {self.n_states} x {self.n_actions}"
            )
        t0 = time.perf_counter()
        k = _kernels()
        g, unk, V, theta = self.gamma, self.unknown, self.V, self.theta
        cm = self._compact
        if cm is not None and cm.describes(model):
            cm.set_values(model, out_w, out_v)  # the states without rows are those of the last solve
        else:
            cm = self._compact = CompactModel(model, out_w, out_v)
            V[cm.state_ptr[1:] == cm.state_ptr[:-1]] = unk  # states with no known action: every action is unknown
        t1 = time.perf_counter()
        args = cm.sweep_args()
        if not self._scratch:
            S = self.n_states
            self._scratch = {"Vn": np.empty(S), "change": np.empty(S), "moved": np.empty(S),
                             "queued": np.empty(S, np.bool_), "queue": np.empty(S, np.int32)}  # fmt: skip
        Vn, change = self._scratch["Vn"], self._scratch["change"]
        cfg = self.config
        mode = cfg.replan if self._solved else "sweep"  # a cold solve always sweeps
        n_rows_active = len(cm.active)
        n_active = max(1, n_rows_active)
        # the work list pays when few states still move: at once ("incremental"), or once the
        # moving set is small and no longer growing ("auto"; a growing set means a change that
        # spreads to most states, where sweeps are cheaper per backup); "sweep": never
        if mode == "incremental":
            frontier, prev_moved = np.inf, np.inf
        elif mode == "auto":
            frontier, prev_moved = cfg.auto_frontier * n_active, 0.0
        else:
            frontier, prev_moved = -1.0, 0.0
        sweeps, delta, used_worklist = k.sweeps(*args, g, unk, V, Vn, change, theta, cfg.max_sweeps, frontier,
                                                prev_moved)  # fmt: skip
        backups, finished = 0, False
        if used_worklist:
            sc = self._scratch
            backups, finished = k.worklist(cm.active, cm.has_unknown, cm.g_rbar, cm.g_succ, cm.g_sp, g, unk, V,
                                           change, *cm.backup_args(), theta, int(cfg.incremental_budget * n_active),
                                           sc["moved"], sc["queued"], sc["queue"])  # fmt: skip
            if finished:
                delta = 0.0
            elif sweeps < cfg.max_sweeps:  # beyond the budget: sweeps take over again
                more, delta, _ = k.sweeps(*args, g, unk, V, Vn, change, theta, cfg.max_sweeps - sweeps, -1.0, 0.0)
                sweeps += more
        backups += sweeps * n_rows_active
        mode = f"{mode}+worklist" if used_worklist else mode
        self._qrow = np.empty(len(cm.row_action))
        k.row_q(cm.state_rows, cm.g_eptr, cm.g_rbar, cm.g_succ, cm.g_sp, g, V, self._qrow)
        self._state_ptr = cm.state_ptr
        self._row_action = cm.row_action
        if model.row_visits is not None:  # summed per state when first asked for
            self._visit_rows, self._state_visits = (model.row_state, model.row_visits), None
        self._solved = True
        t2 = time.perf_counter()
        self.stats = {
            "mode": mode,
            "sweeps": sweeps,
            "backups": backups,
            "converged": delta <= theta,
            "last_delta": delta,
            "build_ms": (t1 - t0) * 1e3,
            "solve_ms": (t2 - t1) * 1e3,
            "rows": len(cm.row_action),
            "worklist_finished": used_worklist and finished,
        }

    # --- values and acting ----------------------------------------------------------------------

    def q_values(self, state: int) -> np.ndarray:
        q = np.full(self.n_actions, self.unknown)
        lo, hi = self._state_ptr[state], self._state_ptr[state + 1]
        if hi > lo:
            q[self._row_action[lo:hi]] = self._qrow[lo:hi]
        return q

    def _greedy(self, state: int) -> int:
        """The greedy actions of ``state`` (ties within 1e-9) into ``self._ties``; returns how many."""
        return _kernels().greedy(self._state_ptr, self._row_action, self._qrow, state, self.unknown, self._q,
                                 self._ties)  # fmt: skip

    def state_visits(self) -> np.ndarray:
        """The model's transitions from each state (the sum of its rows' visits, ``row_visits``),
        of the last model that had them."""
        if self._state_visits is None:
            row_state, row_visits = self._visit_rows
            self._state_visits = _kernels().state_visits(self.n_states, np.ascontiguousarray(row_state, np.int64),
                                                         np.ascontiguousarray(row_visits, np.float64))  # fmt: skip
        return self._state_visits

    def epsilon(self, state: int) -> float:
        """The exploration probability in ``state``."""
        c = self.config.epsilon_visits
        if c is None:
            return self.config.epsilon
        return self.config.epsilon * c / (c + float(self.state_visits()[state]))

    def reseed(self, seed: int) -> None:
        """The generator restarts from ``seed``; it is built when first used (:attr:`rng`): the
        learner reseeds every module each trial, and a module that does not act, or acts with
        neither exploration nor ties, never draws from it."""
        self._rng, self._rng_seed = None, int(seed)

    @property
    def rng(self) -> np.random.Generator:
        """The planner's generator, ``numpy.random.default_rng`` of the last :meth:`reseed`."""
        if self._rng is None:
            self._rng = np.random.default_rng(self._rng_seed)
        return self._rng

    @rng.setter
    def rng(self, generator: np.random.Generator) -> None:
        self._rng = generator

    def act(self, state: int, *, explore: bool = True) -> int:
        state = int(state)
        if explore and self.config.epsilon > 0 and self.rng.random() < self.epsilon(state):
            return int(self.rng.integers(self.n_actions))
        n = self._greedy(state)
        return int(self._ties[0] if n == 1 else self._ties[self.rng.integers(n)])

    # --- state ----------------------------------------------------------------------------------

    def _extra_state(self) -> dict[str, np.ndarray]:
        """Arrays a subclass keeps besides ``dp``'s (default: none)."""
        return {}

    def _check_extra(self, state: dict[str, np.ndarray]) -> Callable[[], None]:
        """Check a subclass' arrays of a state to load (raise ``ValueError`` naming the problem)
        and return what sets them, called once the whole state passed (default: none to check)."""
        return lambda: None

    def state_dict(self) -> dict[str, np.ndarray]:
        """Copies of V, the rows' Q, the per-state visits, whether a model was solved, the
        generator's state and the gamma and unknown value they were computed with."""
        return {"V": self.V.copy(), "state_ptr": self._state_ptr.copy(), "row_action": self._row_action.copy(),
                "qrow": self._qrow.copy(), "state_visits": self.state_visits().copy(), "solved": np.array(self._solved),
                "gamma": np.array(self.gamma), "unknown": np.array(self.unknown),
                "rng": _generator_words(self.rng), **self._extra_state()}  # fmt: skip

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        names = {"V", "state_ptr", "row_action", "qrow", "state_visits", "solved", "gamma", "unknown", "rng",
                 *self._extra_state()}  # fmt: skip
        if set(state) != names:
            raise ValueError(f"{self.kind} planner state: arrays {sorted(state)} are not {sorted(names)}")
        scalars = {k: state[k] for k in ("solved", "gamma", "unknown")}
        if any(v.shape != () for v in scalars.values()) or scalars["solved"].dtype != np.bool_ or any(
            scalars[k].dtype != np.float64 for k in ("gamma", "unknown")
        ):
            raise ValueError("solved, gamma, unknown: not a bool and two float64 scalars")
        gamma, unknown = float(state["gamma"]), float(state["unknown"])
        if (gamma, unknown) != (self.gamma, self.unknown):
            raise ValueError(f"gamma, unknown: the state was computed with {gamma}, {unknown}; this planner has "
                             f"{self.gamma}, {self.unknown}")  # fmt: skip
        V, sp, ra, q, visits = (state[k] for k in ("V", "state_ptr", "row_action", "qrow", "state_visits"))
        if (V.shape != (self.n_states,) or sp.shape != (self.n_states + 1,) or ra.ndim != 1 or ra.shape != q.shape
                or visits.shape != (self.n_states,) or int(sp[-1]) != len(q) or int(sp[0]) != 0
                or np.any(np.diff(sp) < 0)):  # fmt: skip
            raise ValueError(f"arrays of inconsistent shapes for a {self.n_states} x {self.n_actions} planner")
        if any(state[k].dtype != np.float64 for k in ("V", "qrow", "state_visits")) or any(
            state[k].dtype != np.int64 for k in ("state_ptr", "row_action")
        ):
            raise ValueError("V, qrow, state_visits not float64 or state_ptr, row_action not int64")
        if len(ra) and (ra.min() < 0 or ra.max() >= self.n_actions):
            raise ValueError("row_action: an action is out of range")
        generator = _generator_from_words(state["rng"])
        set_extra = self._check_extra(state)
        set_extra()
        self.V, self._state_ptr, self._row_action, self._qrow, self._state_visits = V, sp, ra, q, visits
        self._solved, self.rng, self._compact = bool(state["solved"]), generator, None
