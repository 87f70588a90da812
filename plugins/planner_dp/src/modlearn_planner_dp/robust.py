"""Planner ``dp_robust``: eq. 3 like ``dp``, with five optional mechanisms against what makes a
count model's greedy policy unreliable in an aliased state space (all off by default, which is
exactly ``dp``):

* ``posterior: true``, posterior sampling (PSRL; Osband, Russo and Van Roy 2013, "(More) efficient
  reinforcement learning via posterior sampling"): each ``plan`` solves eq. 3 on a model drawn
  from the Dirichlet posterior of every known pair's successors, P(.|s,a) ~ Dir(n(s,a,.) +
  prior), the prior's ``prior_mass`` going to an outcome never seen (worth ``unknown_value``).
  One draw per plan, i.e. per trial: the policy is greedy on the draw for the whole trial.
* ``bonus: beta``, count-based optimism that decays with evidence (MBIE-EB; Strehl and Littman
  2008, "An analysis of model-based interval estimation for Markov decision processes"): the
  reward of a known pair is R(s,a) + beta / sqrt(n(s,a)).
* ``trial_memory: true``, the trial's own transitions as evidence against the model's "fresh
  draw": the count model treats each return to a state as an independent draw, while in the
  world the hidden state (velocities, the ball's place within a cell) repeats. Within a trial, a
  pair already tried in it is taken to do again what it did (its last outcome in the trial), and
  the values of the trial's states are re-solved on that (a small value iteration over the states
  of the trial, the model's V elsewhere). A loop the trial has gone round is then worth its step
  costs, not the pass the model believes is near.
* ``stuck_after: k``, the same for a standstill only: a pair that left the state unchanged k times
  in a row in this trial is taken to leave it unchanged for the rest of the trial (its memory is
  that self-loop; trial_memory's values). The count model believes that a held action gets out
  as often as it did where it was learned (a stop at the trial's start, where the opponent is
  still moving), while within a trial the hidden state repeats (the opponent has settled): k stays
  in a row make it worth its step costs, and another action is tried. Pairs that change the state
  keep the model's values (a move of a few steps within one cell is k - 1 stays at most).
* ``return_weight: k``, model values corrected with observed returns: each pair's returns G
  (the discounted rewards that followed its first visit in a trial, to the trial's end) enter eq.
  3 as one more, terminal, outcome of weight m / (m + k) (m the pair's trials) and reward the mean
  return, the model's outcomes keeping the rest:
  Q(s,a) = (1 - w) sum_s' P [R + gamma V(s')] + w mean(G). A path that only the model believes
  in (aliased states joined by single observations) loses its value to what actually followed it.
  The returns are the agent's way of acting's: when it changes (:meth:`behaviour_changed`, the
  learner's opening starting) they go, and the new way's returns take over from the next trial.

The learner tells a planner what happens in a trial through :meth:`begin_trial` and
:meth:`observe` (optional :class:`modlearn.Planner` methods; ``dp`` ignores them).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from modlearn import PlanningModel, Transition
from pydantic import Field

from modlearn_planner_dp.planner import DPPlanner, _kernels


def edge_counts(model: PlanningModel) -> np.ndarray:
    """n(s,a,s') of each edge: eq. 1's probability times the row's visits (``row_visits``)."""
    if model.row_visits is None:
        raise ValueError("dp_robust: posterior and bonus need the model's row_visits (the counts)")
    return np.rint(model.prob * np.repeat(np.asarray(model.row_visits, np.float64), np.diff(model.indptr)))


def sample_posterior(model: PlanningModel, prior_mass: float, rng: np.random.Generator):
    """One model drawn from the Dirichlet posterior of each row: Dir(n(s,a,s'_1), ..., n(s,a,s'_d),
    prior_mass), the last component an outcome never seen. Drawn as normalised Gamma variates (a
    Dirichlet's definition). Returns the model of the seen outcomes (their probabilities given
    that the row's outcome is a seen one) and each row's weight of the unseen outcome: the draw is
    that model with one more terminal outcome of that weight per row (``_solve``'s ``out_w``)."""
    counts = edge_counts(model)
    g = rng.gamma(np.maximum(counts, 1e-12))
    g_new = rng.gamma(prior_mass, size=model.n_rows)
    row = np.repeat(np.arange(model.n_rows), np.diff(model.indptr))
    total = np.bincount(row, weights=g, minlength=model.n_rows) + g_new
    w_new = g_new / total
    sampled = PlanningModel(model.n_states, model.n_actions, model.row_state, model.row_action, model.indptr,
                            model.next_state, g / total[row] / np.maximum(1.0 - w_new[row], 1e-300), model.reward,
                            model.terminal, row_visits=model.row_visits)  # fmt: skip
    return sampled, w_new


def exploration_bonus(visits: np.ndarray, beta: float) -> np.ndarray:
    """MBIE-EB's bonus beta / sqrt(n(s,a)) (Strehl and Littman 2008, eq. 8's form)."""
    return beta / np.sqrt(np.maximum(np.asarray(visits, np.float64), 1.0))


class RobustDPPlanner(DPPlanner):
    """Planner ``dp_robust``: ``dp`` plus posterior sampling, an exploration bonus, the trial's
    memory and return-corrected values (see the module docstring)."""

    kind = "dp_robust"

    class Config(DPPlanner.Config):
        posterior: bool = Field(False, description="plan on a model drawn from the Dirichlet posterior (PSRL)")
        prior_mass: float = Field(1.0, gt=0, description="posterior: the prior's pseudo-count of an outcome never seen")
        bonus: float = Field(0.0, ge=0, description="MBIE-EB: beta of the reward bonus beta / sqrt(n(s, a))")
        trial_memory: bool = Field(False, description="a pair tried in this trial does again what it did")
        return_weight: float = Field(
            0.0, ge=0, description="k > 0: observed returns weigh m / (m + k) in Q (m the pair's trials); 0: off"
        )
        memory_sweeps: int = Field(200, ge=1, description="trial_memory: cap on the small value iteration's sweeps")
        stuck_after: int | None = Field(
            None, ge=1, description="a pair that left the state unchanged this many times in a row in this trial is "
            "taken to leave it unchanged for the rest of the trial (None: off; trial_memory includes it)"
        )

    def __init__(self, config=None, *, n_states: int, n_actions: int, seed: int = 0) -> None:
        super().__init__(config, n_states=n_states, n_actions=n_actions, seed=seed)
        self.behaviour_changed()  # no returns yet, no trial
        self._memory: dict[tuple[int, int], tuple[int, float, bool]] = {}
        self._cache: dict[int, np.ndarray] | None = None
        self._stay: tuple[int, int, int] = (-1, -1, 0)  # the pair that left the state unchanged last, how often in a row

    # --- what happens in a trial ----------------------------------------------------------------

    def begin_trial(self) -> None:
        self._fold_returns()
        self._trial = []
        self._memory = {}
        self._cache = None
        self._stay = (-1, -1, 0)

    def observe(self, transition: Transition) -> None:
        # kept as it is: a Transition's fields are already int, int, int, float and bool
        self._trial.append(transition)
        self._folded = False
        if self.config.trial_memory:
            s, a, s2, r, t = transition
            self._memory[s, a] = (s2, r, t)
            self._cache = None
        elif self.config.stuck_after is not None:
            s, a, s2, r, t = transition
            if s2 == s and not t:
                ps, pa, k = self._stay
                k = k + 1 if (ps, pa) == (s, a) else 1
                self._stay = (s, a, k)
                if k >= self.config.stuck_after and (s, a) not in self._memory:
                    self._memory[s, a] = (s2, r, t)
                    self._cache = None
            else:
                self._stay = (-1, -1, 0)

    def behaviour_changed(self) -> None:
        """The returns observed so far, this trial's included, go: they are what followed each
        pair under the old way of acting (a return is the behaviour's, not the world's). The
        model's values stay until the next :meth:`plan`."""
        self._trial: list[Transition] = []
        self._folded = True
        # the returns folded so far, by pair key s*A+a (sorted): trials with a return, their sum
        self._ret_key = np.zeros(0, np.int64)
        self._ret_n = np.zeros(0, np.int64)
        self._ret_sum = np.zeros(0, np.float64)

    def _fold_returns(self) -> None:
        """The trial's returns (first visit of each pair, to the trial's end) into the means."""
        if self._folded:
            return
        self._folded = True
        if self.config.return_weight <= 0 or not self._trial:
            return
        g, A, gamma = 0.0, self.n_actions, self.gamma
        first: dict[int, float] = {}
        for s, a, _s2, r, _t in reversed(self._trial):
            g = r + gamma * g
            first[s * A + a] = g  # the earliest visit is written last
        keys = sorted(first)
        room = len(self._ret_key) + len(keys)
        out_key, out_n, out_sum = np.empty(room, np.int64), np.empty(room, np.int64), np.empty(room, np.float64)
        size = _kernels().fold_returns(self._ret_key, self._ret_n, self._ret_sum, np.array(keys, np.int64),
                                       np.array([first[key] for key in keys], np.float64), out_key, out_n,
                                       out_sum)  # fmt: skip
        self._ret_key, self._ret_n, self._ret_sum = out_key[:size], out_n[:size], out_sum[:size]

    # --- planning -------------------------------------------------------------------------------

    def plan(self, model: PlanningModel) -> None:
        cfg = self.config
        self._fold_returns()
        if cfg.bonus > 0:
            if model.row_visits is None:
                raise ValueError("dp_robust: bonus needs the model's row_visits (the counts)")
            bonus = np.repeat(exploration_bonus(model.row_visits, cfg.bonus), np.diff(model.indptr))
            model = PlanningModel(model.n_states, model.n_actions, model.row_state, model.row_action, model.indptr,
                                  model.next_state, model.prob, model.reward + bonus, model.terminal,
                                  row_visits=model.row_visits)  # fmt: skip
        # extra terminal outcomes of every row (weight, value), in the order they are mixed in
        weights: list[np.ndarray] = []
        values: list[np.ndarray] = []
        if cfg.posterior:
            model, w_new = sample_posterior(model, cfg.prior_mass, self.rng)
            weights.append(w_new)
            values.append(np.full(model.n_rows, self.unknown))
        if cfg.return_weight > 0 and len(self._ret_key):
            # each pair's returns G: a terminal outcome of weight m / (m + k), reward mean(G)
            returns = np.empty((2, model.n_rows))
            _kernels().row_returns(self._ret_key, self._ret_n, self._ret_sum,
                                   np.ascontiguousarray(model.row_state, np.int64),
                                   np.ascontiguousarray(model.row_action, np.int64), self.n_actions,
                                   float(cfg.return_weight), returns)  # fmt: skip
            weights.append(returns[0])
            values.append(returns[1])
        if len(weights) == 1:  # one extra outcome (the usual case): a view, not np.stack's copy
            self._solve(model, weights[0][None], values[0][None])
        elif weights:
            self._solve(model, np.stack(weights), np.stack(values))
        else:
            self._solve(model)
        self._cache = None

    # --- values and acting ----------------------------------------------------------------------

    def q_values(self, state: int) -> np.ndarray:
        if not self._memory:
            return super().q_values(state)
        local = self._memory_values()
        q = local.get(int(state))
        return q.copy() if q is not None else super().q_values(state)

    def _greedy(self, state: int) -> int:
        if self._memory:
            q = self._memory_values().get(state)
            if q is not None:
                return _kernels().ties(q, self._ties)
        return DPPlanner._greedy(self, state)

    def _memory_values(self) -> dict[int, np.ndarray]:
        """Q of the trial's states with each pair tried in the trial doing what it did there:
        value iteration over those states, the model's V outside them."""
        if self._cache is not None:
            return self._cache
        states = sorted({s for s, _a in self._memory} | {s2 for s2, _r, t in self._memory.values() if not t})
        index = {s: i for i, s in enumerate(states)}
        base = np.stack([DPPlanner.q_values(self, s) for s in states])  # the model's Q
        rows = np.array([index[s] for s, _a in self._memory], np.int64)
        acts = np.array([a for _s, a in self._memory], np.int64)
        rew = np.array([r for _s2, r, _t in self._memory.values()], np.float64)
        nxt = np.array([index.get(s2, 0) for s2, _r, _t in self._memory.values()], np.int64)
        live = np.array([not t for _s2, _r, t in self._memory.values()], np.float64)
        q = base.copy()
        v = q.max(axis=1)
        for _ in range(self.config.memory_sweeps):
            q[rows, acts] = rew + self.gamma * live * v[nxt]
            v_new = q.max(axis=1)
            if np.max(np.abs(v_new - v)) <= self.theta:
                v = v_new
                break
            v = v_new
        q[rows, acts] = rew + self.gamma * live * v[nxt]
        out = {s: q[i] for i, s in enumerate(states)}
        self._cache = out
        return out

    # --- state ----------------------------------------------------------------------------------

    def _extra_state(self) -> dict[str, np.ndarray]:
        """The returns folded so far (the last trial's too), the values' correction: ``ret_key``
        (s*A+a, sorted), ``ret_n`` (trials), ``ret_sum``."""
        self._fold_returns()
        return {"ret_key": self._ret_key.copy(), "ret_n": self._ret_n.copy(), "ret_sum": self._ret_sum.copy()}

    def _check_extra(self, state: dict[str, np.ndarray]) -> Callable[[], None]:
        key, n, total = state["ret_key"], state["ret_n"], state["ret_sum"]
        if key.ndim != 1 or key.shape != n.shape or key.shape != total.shape:
            raise ValueError("ret_key, ret_n, ret_sum: the returns' arrays are of inconsistent shapes")
        if key.dtype != np.int64 or n.dtype != np.int64 or total.dtype != np.float64:
            raise ValueError("ret_key, ret_n, ret_sum: the returns' arrays are of the wrong dtype")
        if len(key) and (key.min() < 0 or key.max() >= self.n_states * self.n_actions or np.any(np.diff(key) <= 0)):
            raise ValueError("ret_key: a return's pair is out of range or repeated")
        if np.any(n < 1) or not np.all(np.isfinite(total)):
            raise ValueError("ret_n, ret_sum: a return's count is below 1 or its sum not finite")

        def restore() -> None:
            self._ret_key, self._ret_n, self._ret_sum = key.copy(), n.copy(), total.copy()
            self._trial, self._folded, self._memory, self._cache, self._stay = [], True, {}, None, (-1, -1, 0)

        return restore
