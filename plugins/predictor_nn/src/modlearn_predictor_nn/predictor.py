"""Predictor ``nn``: a factored neural forward model with exact counts as evidence.

The state index is the ravel of components (``state_shape``: the environment's, given at
construction, e.g. the pymunk task's (col 11, row 11, opp 8, left 8, right 8)). The network embeds each component of s and the action
a, and predicts the successor as a product of categorical factors over groups of components
(default for the simulator: the ball image cell (col, row) jointly, then opp, left, right), a
terminal probability and the expected reward of continuing and of ending::

    q(s'|s,a) = prod_g q_g(s'_g | s, a)

Because q depends on s only through shared embeddings, a transition never seen exactly still gets
a sensible probability (the ball cell moves like it moved from neighbouring states).

The gate and the planner see the Dirichlet posterior whose base measure is the network::

    P(s'|s,a) = (n(s,a,s') + m q(s'|s,a)) / (n(s,a) + m)        m = prior_mass

so the exact counts win where there is evidence and the network fills in where there is none.
``visits(s, a)`` is the exact n(s, a). The network only changes in :meth:`update`; the inference
path is numpy on a copy of the weights, cached per (s, a) until the next training round, so a
size-1 ``prob()`` is a dict lookup and a product of a few table entries. torch is imported only
when a predictor is built.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import numpy as np
from modlearn import ComponentConfig, PlanningModel, Predictor, Score, Transition, transition_batch
from modlearn.io import FileFormatError, read_arrays, write_arrays
from pydantic import Field, field_validator

#: The format name of a saved model (a :func:`modlearn.io.write_arrays` container).
FORMAT_NAME = "modlearn-predictor_nn"
#: Version of its contents written by :meth:`NeuralPredictor.save` (1: a zip of meta.json,
#: net.pt and log.npz, before the container).
FORMAT_VERSION = 2

SIM_STATE_SHAPE = (11, 11, 8, 8, 8)
SIM_FACTOR_GROUPS = ((0, 1), (2,), (3,), (4,))
_LOG_COLS = ("s", "a", "s2", "r", "term")
_TINY = 1e-300


class NeuralPredictorConfig(ComponentConfig):
    state_shape: tuple[int, ...] | None = Field(
        None,
        description="sizes of the state components, their product n_states; None: the environment's "
        "(Environment.state_shape)",
    )
    factor_groups: tuple[tuple[int, ...], ...] | None = Field(
        None,
        description="successor factors as groups of component indices (a partition of the components); "
        "None: ((0, 1), (2,), (3,), (4,)) for the simulator's (11, 11, 8, 8, 8), one factor per component otherwise",
    )
    embed_dim: int = Field(8, ge=1, description="embedding size of each state component and of the action")
    hidden: int = Field(64, ge=1, description="width of the hidden layers")
    layers: int = Field(2, ge=1, description="number of hidden layers")
    lr: float = Field(1e-2, gt=0, description="Adam learning rate")
    weight_decay: float = Field(0.0, ge=0, description="Adam weight decay")
    reward_weight: float = Field(1.0, ge=0, description="weight of the reward regression in the loss")
    batch_size: int = Field(128, ge=1, description="mini-batch size")
    epochs_per_update: float = Field(
        4.0, ge=0, description="gradient steps per training round = epochs * new transitions / batch_size, clipped"
    )
    min_steps: int = Field(10, ge=0, description="least gradient steps per training round")
    max_steps: int = Field(100, ge=0, description="most gradient steps per training round")
    new_fraction: float = Field(
        0.25, ge=0, le=1, description="share of each mini-batch drawn from the transitions since the last round"
    )
    train_every: int = Field(1, ge=1, description="train at every k-th update() call (trial end)")
    device: str = Field(
        "cpu",
        description="torch device of training: cpu (the step assembles its gradient with numpy; inference is numpy)",
    )
    torch_threads: int | None = Field(
        1, ge=1, description="torch.set_num_threads at build (process-wide); None leaves torch's default"
    )
    combine: Literal["posterior", "network"] = Field(
        "posterior", description="prob(): Dirichlet posterior with the network as base measure, or the network alone"
    )
    prior_mass: float = Field(1.0, gt=0, description="m in (n(s,a,s') + m q) / (n(s,a) + m)")
    plan_prior_mass: float = Field(
        1.0, ge=0, description="m of the planning model's rows (0: the count estimate of eq. 1, 2 on visited pairs)"
    )
    plan_rows: Literal["visited_pairs", "visited_states"] = Field(
        "visited_pairs",
        description="rows of the planning model: the visited (s, a), or every action of every visited state",
    )
    plan_mass: float = Field(0.95, gt=0, le=1, description="network successors kept per row: the top mass")
    plan_max_successors: int = Field(8, ge=1, description="network successors kept per row: at most this many")
    plan_topk_per_factor: int = Field(3, ge=1, description="candidates per factor when enumerating successors")

    @field_validator("device")
    @classmethod
    def _cpu(cls, v):
        if v != "cpu":
            raise ValueError(f"training runs on the CPU (the step assembles its gradient with numpy), not on {v!r}")
        return v

    @field_validator("state_shape")
    @classmethod
    def _positive(cls, v):
        if v is not None and (not v or any(int(n) < 1 for n in v)):
            raise ValueError("state_shape must be a non-empty tuple of positive sizes")
        return v


def resolve_groups(cfg: NeuralPredictorConfig, shape: tuple[int, ...]) -> tuple[tuple[int, ...], ...]:
    """The successor factors of ``cfg`` for states of ``shape``."""
    if cfg.factor_groups is None:
        return SIM_FACTOR_GROUPS if shape == SIM_STATE_SHAPE else tuple((i,) for i in range(len(shape)))
    groups = tuple(tuple(int(i) for i in g) for g in cfg.factor_groups)
    flat = sorted(i for g in groups for i in g)
    if flat != list(range(len(shape))) or any(not g for g in groups):
        raise ValueError(f"factor_groups {groups} must partition the components 0..{len(shape) - 1}")
    return groups


class NeuralPredictor(Predictor):
    """Predictor ``nn``: factored neural forward model, exact counts as evidence (see module doc).

    The state's components are ``config.state_shape`` if set, else the context's ``state_shape``
    (the environment's, which the learner passes), else ``(n_states,)``."""

    kind = "nn"
    Config = NeuralPredictorConfig

    def __init__(self, config: NeuralPredictorConfig | None = None, *, n_states: int, n_actions: int,
                 seed: int = 0, state_shape: tuple[int, ...] | None = None, **context: Any) -> None:  # fmt: skip
        super().__init__(config)
        cfg = self.config
        given = cfg.state_shape if cfg.state_shape is not None else state_shape
        shape = (int(n_states),) if given is None else tuple(int(n) for n in given)
        if not shape or min(shape) < 1:
            raise ValueError(f"NeuralPredictor: state_shape {shape} must be positive sizes")
        if math.prod(shape) != int(n_states):
            raise ValueError(
                f"NeuralPredictor: state_shape {shape} has {math.prod(shape)} states, the task has {n_states}"
            )
        if n_actions < 1:
            raise ValueError(f"NeuralPredictor: n_actions must be >= 1, got {n_actions}")
        self.n_states, self.n_actions, self.seed = int(n_states), int(n_actions), int(seed)
        self.shape = shape
        self.groups = resolve_groups(cfg, shape)
        self.group_sizes = [math.prod(shape[i] for i in g) for g in self.groups]
        comps = np.stack(np.unravel_index(np.arange(self.n_states), shape), axis=1).astype(np.int64)
        self._comps = comps  # (S, D) state -> components
        # (G, S) state -> index within each factor group
        strides = np.array([math.prod(shape[i + 1 :]) for i in range(len(shape))], np.int64)
        self._gidx = np.stack(
            [np.ravel_multi_index(tuple(comps[:, i] for i in g), tuple(shape[i] for i in g)) for g in self.groups]
        ).astype(np.int64)
        # (G, largest group) group value -> the state index it contributes (zero-padded)
        self._contrib = np.zeros((len(self.groups), max(self.group_sizes)), np.int64)
        for k, (g, size) in enumerate(zip(self.groups, self.group_sizes, strict=True)):
            sub = np.stack(np.unravel_index(np.arange(size), tuple(shape[i] for i in g)), axis=1)
            self._contrib[k, :size] = (sub * strides[list(g)]).sum(axis=1)
        self._gidx_cols = [col.tolist() for col in self._gidx]  # the same as lists, for the size-1 path
        self._gstart = np.concatenate([[0], np.cumsum(self.group_sizes)]).astype(np.int64)
        self._rng = np.random.default_rng(self.seed)
        self._log = {k: np.zeros(0, dt) for k, dt in zip(_LOG_COLS, (np.int64, np.int64, np.int64, np.float64, bool),
                                                            strict=True)}  # fmt: skip
        self._n = 0
        self._n_pair: dict[int, int] = {}
        self._n_succ: dict[int, int] = {}
        self._n_edge: dict[int, int] = {}  # ((s*A+a)*S+s')*2+terminal -> count
        self._updates = 0
        self._last_trained = 0  # log length at the last training round
        self._train_steps = 0
        self.last_loss: float | None = None
        if cfg.torch_threads is not None:
            import torch

            torch.set_num_threads(int(cfg.torch_threads))
        from modlearn_predictor_nn._net import Trainer

        self._trainer = Trainer(cfg, shape, self.n_actions, self.group_sizes, self.seed)
        self._offsets = self._trainer.net.table_offsets()
        G = len(self.groups)
        self._train_log = [np.zeros((0, len(shape) + 1), np.int64), np.zeros((0, G), np.int64),
                           np.zeros(0, np.float32), np.zeros(0, np.float32)]  # fmt: skip
        self._refresh()

    # --- experience and training --------------------------------------------------------------

    def update(self, state, action, next_state, reward, terminal) -> None:
        s, a, s2, r, t = transition_batch("NeuralPredictor.update", self.n_states, self.n_actions, state, action, next_state,
                                          reward, terminal)  # fmt: skip
        if len(s) == 0:
            return
        self._append(s, a, s2, r, t)
        self._updates += 1
        if self._updates % self.config.train_every == 0:
            self.train()

    def _append(self, s, a, s2, r, t) -> None:
        for k, v in zip(_LOG_COLS, (s, a, s2, r, t), strict=True):
            self._log[k] = np.concatenate([self._log[k], v.astype(self._log[k].dtype)])
        # the same transitions as the network's inputs and targets (a mini-batch is rows of these)
        x = np.concatenate([self._comps[s], np.asarray(a, np.int64)[:, None]], axis=1) + self._offsets
        batch = (x, self._gidx[:, s2].T, np.asarray(t, np.float32), np.asarray(r, np.float32))
        self._train_log = [np.concatenate([old, new]) for old, new in zip(self._train_log, batch, strict=True)]
        self._n += len(s)
        self._count(s, a, s2, t)
        self._model = None

    def _count(self, s, a, s2, t) -> None:
        pair = s * self.n_actions + a
        n_pair, n_succ, n_edge, S = self._n_pair, self._n_succ, self._n_edge, self.n_states
        for k, c in zip(*np.unique(pair, return_counts=True), strict=True):
            n_pair[int(k)] = n_pair.get(int(k), 0) + int(c)
        for k, c in zip(*np.unique(pair * S + s2, return_counts=True), strict=True):
            n_succ[int(k)] = n_succ.get(int(k), 0) + int(c)
        for k, c in zip(*np.unique((pair * S + s2) * 2 + np.asarray(t, np.int64), return_counts=True), strict=True):
            n_edge[int(k)] = n_edge.get(int(k), 0) + int(c)

    def train(self, steps: int | None = None) -> int:
        """One training round on the stored experience; returns the gradient steps taken."""
        cfg, n = self.config, self._n
        if n == 0:
            return 0
        new = n - self._last_trained
        if steps is None:
            steps = int(math.ceil(cfg.epochs_per_update * new / cfg.batch_size))
            steps = min(max(steps, cfg.min_steps), cfg.max_steps)
        B = cfg.batch_size
        for i in range(steps):
            if n <= B:
                idx = self._rng.permutation(n)
            else:
                k_new = min(int(round(cfg.new_fraction * B)), new)
                idx = self._rng.integers(0, n, size=B)
                if k_new > 0:
                    idx[:k_new] = self._rng.integers(n - new, n, size=k_new)
            last = i == steps - 1  # the loss is computed for the round's last step only
            loss = self._trainer.step(*(col[idx] for col in self._train_log), loss=last)
            if last:
                self.last_loss = loss
        self._train_steps += steps
        self._last_trained = n
        self._refresh()
        return steps

    def _refresh(self) -> None:
        """Copy the weights for the numpy inference path; drop the per-(s, a) caches."""
        w = self._trainer.numpy_weights()
        D = len(self.shape)
        self._w_embed = [w[f"embeds.{i}.weight"] for i in range(D)]
        self._w_action = w["action.weight"]
        self._w_body = [(w[f"body.{j}.weight"].T.copy(), w[f"body.{j}.bias"]) for j in range(self.config.layers)]
        self._w_head = (w["head.weight"].T.copy(), w["head.bias"])
        self._cache: dict[int, tuple] = {}
        self._term_cache: dict[int, float] = {}  # (s*A+a) -> the network's P(terminal | s, a)
        self._model: PlanningModel | None = None

    @property
    def n_transitions(self) -> int:
        return self._n

    @property
    def train_steps(self) -> int:
        return self._train_steps

    def experience(self) -> dict[str, np.ndarray]:
        """The stored transitions, in arrival order (copies)."""
        return {k: v.copy() for k, v in self._log.items()}

    # --- the network in numpy -------------------------------------------------------------------

    def _forward(self, s: np.ndarray, a: np.ndarray):
        """(group log-probs list of (K, size_g), log P(term) (K,), log P(not term) (K,), reward (K, 2))."""
        c = self._comps[s]
        h = np.concatenate([e[c[:, i]] for i, e in enumerate(self._w_embed)] + [self._w_action[a]], axis=1)
        for wt, b in self._w_body:
            h = h @ wt
            h += b
            np.maximum(h, 0.0, out=h)
        out = h @ self._w_head[0]
        out += self._w_head[1]
        st = self._gstart
        logp = []
        for g in range(len(self.groups)):  # log softmax: z - max - log sum exp(z - max)
            z = out[:, st[g] : st[g + 1]]
            z = z - z.max(axis=1, keepdims=True)
            lse = np.exp(z).sum(axis=1, keepdims=True)
            z -= np.log(lse, out=lse)
            logp.append(z)
        lt = out[:, st[-1]]
        log_term = -np.logaddexp(0.0, -lt)
        log_cont = -np.logaddexp(0.0, lt)
        return logp, log_term, log_cont, out[:, st[-1] + 1 : st[-1] + 3]

    def network_prob(self, state, action, next_state) -> np.ndarray:
        """q(s'|s,a) of the network alone (batched)."""
        s = np.asarray(state, np.int64).ravel()
        a = np.asarray(action, np.int64).ravel()
        s2 = np.asarray(next_state, np.int64).ravel()
        logp, _, _, _ = self._forward(s, a)
        rows = np.arange(len(s))
        tot = sum(lp[rows, self._gidx[g, s2]] for g, lp in enumerate(logp))
        return np.maximum(np.exp(tot), _TINY)

    def _tables(self, key: int) -> list[np.ndarray]:
        tab = self._cache.get(key)
        if tab is None:
            A = self.n_actions
            logp, log_term, _, _ = self._forward(np.array([key // A]), np.array([key % A]))
            tab = [np.exp(lp[0]).tolist() for lp in logp]
            self._cache[key] = tab
            self._term_cache[key] = math.exp(float(log_term[0]))
        return tab

    # --- the gate's view ------------------------------------------------------------------------

    def _prob_one(self, s: int, a: int, s2: int) -> float:
        """The size-1 hot path: a cached table lookup per factor, no numpy machinery."""
        k = s * self.n_actions + a
        q = 1.0
        for tab, col in zip(self._tables(k), self._gidx_cols, strict=True):
            q *= tab[col[s2]]
        if self.config.combine == "network":
            return max(q, _TINY)
        n = self._n_pair.get(k, 0)
        c = self._n_succ.get(k * self.n_states + s2, 0) if n else 0
        m = self.config.prior_mass
        return max((c + m * q) / (n + m), _TINY)

    def prob(self, state, action, next_state) -> np.ndarray:
        if len(state) == 1:
            s, a, s2 = int(state[0]), int(action[0]), int(next_state[0])
            if 0 <= s < self.n_states and 0 <= a < self.n_actions and 0 <= s2 < self.n_states:
                return np.array([self._prob_one(s, a, s2)])
        s = np.asarray(state, np.int64).ravel()
        a = np.asarray(action, np.int64).ravel()
        s2 = np.asarray(next_state, np.int64).ravel()
        if len(s) > 16:
            q = self.network_prob(s, a, s2)
            keys = (s * self.n_actions + a).tolist()
        else:
            keys = (s * self.n_actions + a).tolist()
            gidx = self._gidx[:, s2].T.tolist()
            q = np.empty(len(s))
            for i, k in enumerate(keys):
                p = 1.0
                for tab, j in zip(self._tables(k), gidx[i], strict=True):
                    p *= tab[j]
                q[i] = p
        if self.config.combine == "network":
            return np.maximum(q, _TINY)
        m, S = self.config.prior_mass, self.n_states
        n_pair, n_succ = self._n_pair, self._n_succ
        n = np.array([n_pair.get(k, 0) for k in keys], np.float64)
        c = np.array([n_succ.get(k * S + j, 0) for k, j in zip(keys, s2.tolist(), strict=True)], np.float64)
        return np.maximum((c + m * q) / (n + m), _TINY)

    def _transition_one(self, k: int, s2: int, terminal: bool) -> float:
        """P(s', terminal | s, a) of one transition, k = s*A + a (see :meth:`transition_prob`)."""
        q = 1.0
        for tab, col in zip(self._tables(k), self._gidx_cols, strict=True):
            q *= tab[col[s2]]
        p_term = self._term_cache[k]
        q *= p_term if terminal else 1.0 - p_term
        if self.config.combine == "network":
            return max(q, _TINY)
        n = self._n_pair.get(k, 0)
        c = self._n_edge.get((k * self.n_states + s2) * 2 + int(terminal), 0) if n else 0
        m = self.config.prior_mass
        return max((c + m * q) / (n + m), _TINY)

    def transition_prob(self, state, action, next_state, terminal, reward=None) -> np.ndarray:
        """P(s', terminal | s, a) with the network as base measure of the counts' posterior:
        (n(s,a,s',t) + m q(s'|s,a) q(t|s,a)) / (n(s,a) + m). The reward is not scored (the
        network predicts expected rewards, not their spread)."""
        A = self.n_actions
        cols = (np.asarray(x).ravel().tolist() for x in (state, action, next_state, terminal))
        one = self._transition_one
        return np.array([one(si * A + ai, s2i, bool(ti)) for si, ai, s2i, ti in zip(*cols, strict=True)], dtype=float)

    def score(self, t: Transition) -> Score:
        """The gate's view of one transition (the learner calls it once per module per step):
        :meth:`transition_prob`, :meth:`visits`, :meth:`novelty` (1 / (n(s, a) + 1)) and
        P(s, not terminal | s, a), with scalar look-ups in the cached tables."""
        s, k = int(t.state), int(t.state) * self.n_actions + int(t.action)
        n = float(self._n_pair.get(k, 0))
        prob = self._transition_one(k, int(t.next_state), bool(t.terminal))
        return Score(prob, n, 1.0 / (n + 1.0), self._transition_one(k, s, False))

    def visits(self, state, action) -> np.ndarray:
        if len(state) == 1:
            return np.array([self._n_pair.get(int(state[0]) * self.n_actions + int(action[0]), 0)], np.int64)
        keys = (np.asarray(state, np.int64).ravel() * self.n_actions + np.asarray(action, np.int64).ravel()).tolist()
        n_pair = self._n_pair
        return np.array([n_pair.get(k, 0) for k in keys], np.int64)

    # --- the planner's view ---------------------------------------------------------------------

    def network_successors(self, s: np.ndarray, a: np.ndarray):
        """Per row, the network's top successors (s', terminal): (row, next_state, terminal, q, reward),
        truncated to ``plan_mass`` (at most ``plan_max_successors``) and renormalised."""
        from modlearn_predictor_nn._kernels import top_successors

        cfg = self.config
        K = len(s)
        logp, log_term, log_cont, rew = self._forward(s, a)
        # the top plan_topk_per_factor of each factor, their joint (s', terminal) successors and of
        # those the top plan_max_successors, most likely first (a numba kernel)
        lj, ns, tm = top_successors(np.concatenate(logp, axis=1), self._gstart, self._contrib,
                                    cfg.plan_topk_per_factor, log_cont, log_term, cfg.plan_max_successors)  # fmt: skip
        M = lj.shape[1]
        q = np.exp(lj)
        cum = np.cumsum(q, axis=1)
        keep = np.concatenate([np.ones((K, 1), bool), cum[:, :-1] < cfg.plan_mass], axis=1)
        q = np.where(keep, q, 0.0)
        q = q / q.sum(axis=1, keepdims=True)
        rw = np.where(tm, rew[:, 1:2], rew[:, 0:1])
        rows = np.repeat(np.arange(K), M).reshape(K, M)
        return rows[keep], ns[keep], tm[keep], q[keep], rw[keep]

    def planning_model(self) -> PlanningModel:
        """Rows: the visited (s, a) (or every action of each visited state, ``plan_rows``), sorted
        by s*A+a. Row weights: the observed (s', terminal) edges with their counts plus the
        network's truncated successors with total weight ``plan_prior_mass``; rewards: the observed
        mean on observed edges (eq. 2), the network's expected reward on the others. Cached until
        the next update."""
        if self._model is not None:
            return self._model
        S, A, cfg, log = self.n_states, self.n_actions, self.config, self._log
        pair = log["s"] * A + log["a"]
        okey = (pair * S + log["s2"]) * 2 + log["term"]
        rows = np.unique(pair)
        if cfg.plan_rows == "visited_states":
            vs = np.unique(log["s"])
            rows = (vs[:, None] * A + np.arange(A)[None, :]).ravel()
        ekeys, ecount, ersum, enn, enr = (
            [okey],
            [np.ones(len(okey))],
            [log["r"]],
            [np.zeros(len(okey))],
            [np.zeros(len(okey))],
        )
        m = cfg.plan_prior_mass
        if m > 0 and len(rows):
            r_i, ns, tm, q, rw = self.network_successors(rows // A, rows % A)
            ekeys.append((rows[r_i] * S + ns) * 2 + tm)
            ecount.append(np.zeros(len(q)))
            ersum.append(np.zeros(len(q)))
            enn.append(m * q)
            enr.append(m * q * rw)
        key = np.concatenate(ekeys)
        uk, inv = np.unique(key, return_inverse=True)
        cnt = np.bincount(inv, np.concatenate(ecount), len(uk))
        rsum = np.bincount(inv, np.concatenate(ersum), len(uk))
        wnn = np.bincount(inv, np.concatenate(enn), len(uk))
        rnn = np.bincount(inv, np.concatenate(enr), len(uk))
        weight = cnt + wnn
        observed = cnt > 0
        reward = np.where(observed, rsum / np.maximum(cnt, 1), rnn / np.maximum(wnn, _TINY))
        erow = uk // (2 * S)
        urow, start = np.unique(erow, return_index=True)
        indptr = np.append(start, len(uk)).astype(np.int64)
        total = np.add.reduceat(weight, start)
        prob = weight / np.repeat(total, np.diff(indptr))
        self._model = PlanningModel(S, A, (urow // A).astype(np.int64), (urow % A).astype(np.int64), indptr,
                                    ((uk >> 1) % S).astype(np.int64), prob, reward, (uk & 1).astype(bool))  # fmt: skip
        return self._model

    # --- files ----------------------------------------------------------------------------------

    def save(self, path: Path) -> None:
        """One file in modlearn's array container (:func:`modlearn.io.write_arrays`, written
        atomically): metadata (hyper-parameters, sizes, counters, sampler state), the stored
        transitions, and ``net_pt``: the bytes of the torch ``state_dict`` of network and
        optimiser (read back with ``torch.load(..., weights_only=True)``)."""
        meta = {
            "n_states": self.n_states,
            "n_actions": self.n_actions,
            "seed": self.seed,
            "state_shape": list(self.shape),
            "config": self.config.model_dump(mode="json", exclude={"kind"}),
            "n_transitions": self._n,
            "updates": self._updates,
            "last_trained": self._last_trained,
            "train_steps": self._train_steps,
            "last_loss": self.last_loss,
            "rng": self._rng.bit_generator.state,
        }
        arrays = {f"log_{k}": v for k, v in self._log.items()}
        arrays["net_pt"] = np.frombuffer(self._trainer.to_bytes(), np.uint8)
        write_arrays(path, FORMAT_NAME, FORMAT_VERSION, meta, arrays)

    @classmethod
    def load(cls, path: Path) -> NeuralPredictor:
        path = Path(path)

        def bad(problem: str) -> FileFormatError:
            return FileFormatError(f"{path}: not a readable nn predictor file: {problem}")

        meta, arrays = read_arrays(path, FORMAT_NAME, FORMAT_VERSION, older={b"PK\x03\x04": "version 1 (a zip)"})
        names = {f"log_{k}" for k in _LOG_COLS} | {"net_pt"}
        if set(arrays) != names:
            raise bad(f"arrays {sorted(arrays)} are not {sorted(names)}")
        try:
            config = cls.Config.model_validate(meta["config"])
            shape = meta.get("state_shape")  # absent before the environment gave it: then in the config
            pred = cls(config, n_states=int(meta["n_states"]), n_actions=int(meta["n_actions"]), seed=int(meta["seed"]),
                       state_shape=None if shape is None else tuple(int(n) for n in shape))  # fmt: skip
        except Exception as exc:  # noqa: BLE001 -- hyper-parameters that do not build a predictor
            raise bad(f"hyper-parameters do not build a predictor ({exc})") from None
        try:
            pred._trainer.from_bytes(arrays["net_pt"].tobytes())
        except Exception as exc:  # noqa: BLE001 -- torch raises several types for a bad or mismatched state_dict
            raise bad(f"net_pt does not match the hyper-parameters or is corrupt ({exc})") from None
        log = {k: arrays[f"log_{k}"] for k in _LOG_COLS}
        n = int(meta.get("n_transitions", -1))
        if any(v.ndim != 1 or len(v) != n for v in log.values()):
            raise bad(f"the log's columns do not all hold n_transitions = {n}")
        for k, v in log.items():
            if v.dtype != pred._log[k].dtype:
                raise bad(f"log column '{k}' is {v.dtype}, not {pred._log[k].dtype}")
        if n and (log["s"].min() < 0 or log["s"].max() >= pred.n_states or log["s2"].min() < 0
                  or log["s2"].max() >= pred.n_states or log["a"].min() < 0 or log["a"].max() >= pred.n_actions):  # fmt: skip
            raise bad("a logged state or action is out of range")
        if n:
            pred._append(log["s"], log["a"], log["s2"], log["r"], log["term"])
        try:
            pred._updates = int(meta["updates"])
            pred._last_trained = int(meta["last_trained"])
            pred._train_steps = int(meta["train_steps"])
            pred.last_loss = None if meta.get("last_loss") is None else float(meta["last_loss"])
            pred._rng.bit_generator.state = meta["rng"]
        except (KeyError, TypeError, ValueError) as exc:
            raise bad(f"the metadata lacks a counter or the sampler state ({exc})") from None
        pred._refresh()
        return pred
