"""The core's built-in gates, registered through the same entry point as any plugin.

* ``paper``  -- section 3.3: g_i = prod_t exp(lambda p_i^t) over the last T transitions.
* ``bayes``  -- a Bayesian mode filter with a sticky prior and an explicit "new module" hypothesis.
* ``rlcd``   -- RL-CD's model-quality trace with a creation threshold (Silva et al., ICML 2006).
* ``oracle`` -- the module is chosen by the true opponent policy (an upper-bound baseline).

"""

from __future__ import annotations

from collections import deque
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from modlearn.hookspecs import hookimpl
from modlearn.interfaces import ComponentConfig, Gate, GateDecision, GateInput


class PaperGateConfig(ComponentConfig):
    window: int = Field(10, ge=1, description="T: how many recent transitions the gate signal covers")
    lam: float = Field(1.0, gt=0, description="lambda: the scale of each transition's probability")
    min_visits: int = Field(
        2, ge=1, description="a step is evidence about a module only if the module saw its (s, a) this often"
    )
    min_evidence: int = Field(5, ge=1, description="evidence steps in the trial each module needs before all_bad")
    keep_selection: bool = Field(True, description="a new trial starts with the last trial's module")
    new_module_test: Literal["novelty", "signal"] = Field(
        "novelty",
        description="how 'all gating signals are small' is decided: 'signal' thresholds each module's "
        "windowed signal (every g_i < exp(lambda T signal_threshold)); 'novelty' tests, per module, whether "
        "successors it never saw from well-known (s, a) come more often than its own experience predicts",
    )
    signal_threshold: float = Field(0.05, gt=0, lt=1, description="'signal': mean p below which g_i is small")
    novel_rate: float = Field(
        0.5, gt=0, lt=1, description="'novelty': rate of never-seen successors under a changed opponent"
    )
    alarm_odds: float = Field(100.0, gt=1, description="'novelty': likelihood ratio at which a module is wrong")
    concentration: float = Field(1.0, gt=0, description="'novelty': initial alpha of a module's successor novelty")
    memory: int = Field(4000, ge=10, description="'novelty': evidence steps each module learns alpha from")
    min_trials: int = Field(
        50,
        ge=0,
        description="a module is judged only after it was the selected one in this many trials: a young "
        "model has too few experiences to evaluate its fitness (paper, section 4.2)",
    )
    carry: float = Field(
        0.5, ge=0, le=1, description="'novelty': share of a module's CUSUM carried into the next trial"
    )


class PaperGate(Gate):
    """Section 3.3's gate. With ``lam`` and ``window`` it computes, for each module i,

    log g_i = lambda * sum_{t=-T+1..0} p_i^t

    and selects argmax_i g_i (ties to the current module).

    Section 3.4 adds a module when "all gating signals g_i become small". Both tests count only
    steps where the module has experience of (s, a) (``min_visits``), so that an unseen state --
    novelty of the state, not of the opponent -- does not count against a module:

    * ``signal``: every module's mean p over its evidence in the window is below
      ``signal_threshold``. In an aliased state space a right model often gives its observed
      transitions only p ~ 0.3 (the successor distribution is wide), so the level of g_i tells a
      right model from a wrong one poorly.
    * ``novelty`` (default): a transition is novel to module i when the module expects fewer than
      half an occurrence of it in its N = visits(s, a) tries (p_i (N + 1) < 1/2). If the module is
      right, novel successors come as new tables in a Chinese restaurant process,
      P(novel | N) = alpha_i / (N + alpha_i), with alpha_i learned from the trials the module
      explained best; under a changed opponent they come at ``novel_rate``. A CUSUM of the
      log-likelihood ratio says a module is wrong when it passes log(``alarm_odds``); all gates
      are small when every module is wrong. Between trials the CUSUM keeps the share ``carry``
      (the opponent keeps its policy within a trial and may change after it), so evidence from
      consecutive trials adds up while isolated surprises fade. A novel successor after many
      visits is strong evidence; after few, weak.
    """

    kind: ClassVar[str] = "paper"
    Config = PaperGateConfig

    def __init__(self, config: PaperGateConfig | None = None, *, seed: int = 0, **_: Any) -> None:
        super().__init__(config)
        self.n_modules = 0
        self._selected = 0
        self._window: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.config.window)
        self._alpha: list[float] = []
        self._memory: list[deque[tuple[float, bool]]] = []  # (N, novel) of evidence steps, per module
        self._trial: list[list[tuple[float, bool]]] = []
        self._cusum = np.zeros(0)
        self._n_ev = np.zeros(0)
        self._novel_seen: set[tuple[int, int, int]] = set()
        self._trials_selected = np.zeros(0, dtype=int)  # trials in which each module was selected most
        self._steps_selected = np.zeros(0, dtype=int)
        self._alarmed = False

    @staticmethod
    def _fit_alpha(steps: deque[tuple[float, bool]], alpha: float) -> float:
        """alpha with sum_t alpha / (N_t + alpha) = number of novel steps (moment matching)."""
        if len(steps) < 500:  # too little experience: keep the prior
            return alpha
        n = np.array([x[0] for x in steps])
        k = float(sum(x[1] for x in steps)) + 1.0  # one pseudo-novelty: alpha never collapses to 0
        lo, hi = 1e-2, 1e3
        for _ in range(40):  # bisection in log space; the expectation grows with alpha
            mid = float(np.sqrt(lo * hi))
            if np.sum(mid / (n + mid)) < k:
                lo = mid
            else:
                hi = mid
        return float(np.sqrt(lo * hi))

    def _learn(self) -> None:
        """After a trial without alarm, the module whose evidence was least novel learns from it."""
        if self._alarmed or not self.n_modules:
            return
        rates = [
            (sum(nv for _, nv in t) / len(t)) if len(t) >= self.config.min_evidence else np.inf for t in self._trial
        ]
        i = int(np.argmin(rates))
        if not np.isfinite(rates[i]):
            return
        self._memory[i].extend(self._trial[i])
        self._alpha[i] = self._fit_alpha(self._memory[i], self._alpha[i])

    def begin_trial(self) -> None:
        self._learn()
        if self._steps_selected.any():
            self._trials_selected[int(np.argmax(self._steps_selected))] += 1
        self._steps_selected[:] = 0
        self._window.clear()
        self._trial = [[] for _ in range(self.n_modules)]
        self._novel_seen.clear()
        self._cusum = self._cusum * self.config.carry
        self._n_ev = np.zeros(self.n_modules)
        self._alarmed = False
        if not self.config.keep_selection:
            self._selected = 0

    def add_module(self) -> None:
        self.n_modules += 1
        self._window.clear()  # the new module has no history in the window
        self._alpha.append(self.config.concentration)
        self._memory.append(deque(maxlen=self.config.memory))
        self._trial.append([])
        self._cusum = np.append(self._cusum, 0.0)
        self._n_ev = np.append(self._n_ev, 0.0)
        self._trials_selected = np.append(self._trials_selected, 0)
        self._steps_selected = np.append(self._steps_selected, 0)

    def current(self) -> int:
        return self._selected

    def _novelty_alarm(
        self, p: np.ndarray, visits: np.ndarray, seen: np.ndarray, transition: tuple[int, int, int] | None
    ) -> bool:
        c = self.config
        alpha = np.array(self._alpha)
        novel = p * (visits + 1) < 0.5
        if transition is not None and novel.any():
            # the models change only between trials: the same novel transition again in this trial
            # is the same evidence, not more
            if transition in self._novel_seen:
                seen = seen & ~novel
            self._novel_seen.add(transition)
        p_same = alpha / (visits + alpha)  # P(novel successor | the module is right), CRP
        llr = np.where(novel, np.log(c.novel_rate / p_same), np.log((1 - c.novel_rate) / (1 - p_same)))
        self._cusum = np.where(seen, np.maximum(0.0, self._cusum + llr), self._cusum)
        self._n_ev += seen
        for i in np.flatnonzero(seen):
            self._trial[i].append((float(visits[i]), bool(novel[i])))
        mature = self._trials_selected >= c.min_trials
        return bool(
            np.all(mature) and np.all(self._n_ev >= c.min_evidence) and np.all(self._cusum > np.log(c.alarm_odds))
        )

    def step(self, observation: GateInput) -> GateDecision:
        c = self.config
        p = np.asarray(observation.prob, dtype=float)
        visits = np.asarray(observation.visits, dtype=float)
        seen = visits >= c.min_visits
        self._window.append((p, seen))
        probs = np.stack([w[0] for w in self._window])
        log_g = c.lam * probs.sum(axis=0)  # g_i = prod_t exp(lambda p_i^t)
        if log_g[self._selected] < float(log_g.max()) - 1e-12:
            self._selected = int(np.argmax(log_g))
        self._steps_selected[self._selected] += 1
        if c.new_module_test == "novelty":
            all_bad = self._novelty_alarm(p, visits, seen, observation.transition)
        else:
            evidence = np.stack([w[1] for w in self._window])
            n_ev = evidence.sum(axis=0)
            self._n_ev += seen
            mean_seen = np.where(n_ev > 0, (probs * evidence).sum(axis=0) / np.maximum(n_ev, 1), 1.0)
            all_bad = bool(np.all(self._n_ev >= c.min_evidence) and np.all(mean_seen < c.signal_threshold))
        self._alarmed |= all_bad
        return GateDecision(self._selected, all_bad, log_g)

    def state_dict(self) -> dict[str, Any]:
        return {"selected": self._selected, "n_modules": self.n_modules, "alpha": list(self._alpha),
                "trials_selected": self._trials_selected.tolist(), "cusum": self._cusum.tolist(),
                "memory": [[list(x) for x in m] for m in self._memory]}  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._selected = int(state["selected"])
        n = int(state.get("n_modules", self.n_modules))
        self.n_modules = 0
        self._alpha, self._memory = [], []
        self._cusum, self._n_ev = np.zeros(0), np.zeros(0)
        for _ in range(n):
            self.add_module()
        self._alpha = [float(a) for a in state.get("alpha", self._alpha)]
        self._trials_selected = np.array(state.get("trials_selected", self._trials_selected), dtype=int)
        self._cusum = np.array(state.get("cusum", self._cusum), dtype=float)
        for m, saved in zip(self._memory, state.get("memory", []), strict=False):
            m.extend((float(v), bool(nv)) for v, nv in saved)


class BayesGateConfig(ComponentConfig):
    stay: float = Field(
        0.999, gt=0, lt=1, description="within a trial, P(the active module stays the same) per step"
    )
    new_prior: float = Field(
        0.01, gt=0, lt=1, description="prior probability, at a trial's start, that no module fits this trial"
    )
    new_fit: float = Field(
        0.5,
        gt=0,
        le=1,
        description="how well a module fitted to the new situation is expected to predict, as a fraction "
        "of the typical probability the selected module gives (learned online)",
    )
    decide: float = Field(0.95, gt=0.5, lt=1, description="posterior of 'new' above which a module is added")
    min_visits: int = Field(2, ge=1, description="a step is evidence about a module if it saw (s, a) this often")
    min_evidence: int = Field(5, ge=1, description="evidence steps in the trial before a module may be added")
    floor: float = Field(1e-6, gt=0, lt=1, description="lower bound of a transition's probability")


class BayesGate(Gate):
    """A Bayesian filter over which module generated the transitions, plus a "new" hypothesis.

    Hypotheses: h = 1..M (module i is the right model of this trial) and h = new (none is).
    At a trial's start the prior is the modules' share of past trials (Dirichlet counts), with
    ``new_prior`` for "new"; the opponent keeps its policy within a trial, so the hypothesis
    sticks (``stay``). Each transition multiplies in its likelihood:

    * module i: its posterior predictive p_i(s'|s,a) when it has seen (s, a) (``min_visits``),
      otherwise the reference likelihood below (an unseen state is no evidence either way);
    * new: the reference likelihood q = new_fit * exp(mean log p of the selected module on its
      confident steps), i.e. how well a module predicts when it is the right one.

    The selected module is the most probable module; a new module is asked for when the
    posterior of "new" exceeds ``decide`` -- a likelihood-ratio test, not a threshold on p.
    """

    kind: ClassVar[str] = "bayes"
    Config = BayesGateConfig

    def __init__(self, config: BayesGateConfig | None = None, *, seed: int = 0, **_: Any) -> None:
        super().__init__(config)
        self.n_modules = 0
        self._trials: list[float] = []  # per-module count of trials it ended as the selected one
        self._log_post = np.zeros(1)  # modules..., new
        self._typical_log_p = float(np.log(0.3))
        self._evidence = 0
        self._selected = 0

    def _prior(self) -> np.ndarray:
        c = self.config
        if self.n_modules == 0:
            return np.array([1.0])
        share = (np.array(self._trials) + 1.0) / (np.sum(self._trials) + self.n_modules)
        return np.append(share * (1 - c.new_prior), c.new_prior)

    def begin_trial(self) -> None:
        if self.n_modules and self._evidence:
            self._trials[self._selected] += 1
        self._log_post = np.log(self._prior())
        self._evidence = 0

    def add_module(self) -> None:
        self.n_modules += 1
        self._trials.append(0.0)
        # the new module takes over the "new" hypothesis' belief
        old = np.exp(self._log_post - self._log_post.max())
        old = old / old.sum()
        post = np.append(old, 0.0) if self.n_modules > 1 else np.array([1.0, 0.0])
        if self.n_modules > 1:
            post[-2], post[-1] = old[-1], self.config.new_prior
            post = post / post.sum()
        self._log_post = np.log(np.maximum(post, 1e-300))
        self._selected = self.n_modules - 1 if self.n_modules > 1 else 0

    def current(self) -> int:
        return self._selected

    def step(self, observation: GateInput) -> GateDecision:
        c = self.config
        p = np.maximum(np.asarray(observation.prob, dtype=float), c.floor)
        seen = np.asarray(observation.visits) >= c.min_visits
        log_q = self._typical_log_p + np.log(c.new_fit)
        log_lik = np.append(np.where(seen, np.log(p), log_q), log_q)
        # sticky transition between hypotheses, then the likelihood (a forward-algorithm step)
        post = np.exp(self._log_post - self._log_post.max())
        post /= post.sum()
        k = len(post)
        moved = post * c.stay + (1 - c.stay) * (1 - post) / max(k - 1, 1)
        self._log_post = np.log(np.maximum(moved, 1e-300)) + log_lik
        self._log_post -= self._log_post.max()
        if seen.any():
            self._evidence += 1
        mods = self._log_post[:-1]
        self._selected = int(np.argmax(mods))
        post = np.exp(self._log_post)
        post /= post.sum()
        if seen[self._selected] and post[self._selected] > c.decide:
            self._typical_log_p += 0.01 * (float(np.log(p[self._selected])) - self._typical_log_p)
        all_bad = bool(post[-1] > c.decide and self._evidence >= c.min_evidence)
        return GateDecision(self._selected, all_bad, post[:-1])

    def state_dict(self) -> dict[str, Any]:
        return {"selected": self._selected, "trials": list(self._trials), "typical_log_p": self._typical_log_p,
                "n_modules": self.n_modules}  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._selected = int(state["selected"])
        self._trials = [float(x) for x in state["trials"]]
        self._typical_log_p = float(state["typical_log_p"])
        self.n_modules = int(state["n_modules"])
        self._log_post = np.log(self._prior())


class RLCDGateConfig(ComponentConfig):
    rho: float = Field(0.1, gt=0, le=1, description="learning rate of the quality trace E_m")
    e_min: float = Field(-0.2, ge=-1, le=1, description="create a module when every E_m is below this")
    n_confident: int = Field(5, ge=1, description="visits of (s, a) at which a model is fully confident")
    min_visits: int = Field(2, ge=1, description="a step is evidence about a module if it saw (s, a) this often")


class RLCDGate(Gate):
    """RL-CD's context detection (Silva, Basso, Bazzan, Engel, ICML 2006), for discrete models.

    Each model's instantaneous quality is e_m = c_m (2 p_m(s'|s,a) - 1), with confidence
    c_m = min(1, N_m(s, a) / n_confident) (0 for unseen pairs); the trace is
    E_m <- E_m + rho (e_m - E_m). The module with the highest E_m is selected; when every E_m is
    below ``e_min``, a new model is created.
    """

    kind: ClassVar[str] = "rlcd"
    Config = RLCDGateConfig

    def __init__(self, config: RLCDGateConfig | None = None, *, seed: int = 0, **_: Any) -> None:
        super().__init__(config)
        self.n_modules = 0
        self._quality = np.zeros(0)
        self._selected = 0

    def begin_trial(self) -> None:
        pass

    def add_module(self) -> None:
        self.n_modules += 1
        self._quality = np.append(self._quality, 0.0)
        self._selected = self.n_modules - 1

    def current(self) -> int:
        return self._selected

    def step(self, observation: GateInput) -> GateDecision:
        c = self.config
        visits = np.asarray(observation.visits, dtype=float)
        conf = np.where(visits >= c.min_visits, np.minimum(1.0, visits / c.n_confident), 0.0)
        e = conf * (2 * np.asarray(observation.prob, dtype=float) - 1)
        self._quality += c.rho * (e - self._quality) * (conf > 0)  # only evidence moves the trace
        best = int(np.argmax(self._quality))
        if self._quality[best] > self._quality[self._selected] + 1e-12:
            self._selected = best
        all_bad = bool(np.all(self._quality < c.e_min))
        return GateDecision(self._selected, all_bad, self._quality.copy())

    def state_dict(self) -> dict[str, Any]:
        return {"selected": self._selected, "quality": self._quality.tolist(), "n_modules": self.n_modules}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._selected = int(state["selected"])
        self._quality = np.array(state["quality"], dtype=float)
        self.n_modules = int(state["n_modules"])


class OracleGateConfig(ComponentConfig):
    pass


class OracleGate(Gate):
    """Selects the module by the true opponent policy (the i-th policy seen gets module i); asks
    for a new module the first time a policy is seen. An upper bound, not a learner."""

    kind: ClassVar[str] = "oracle"
    Config = OracleGateConfig

    def __init__(self, config: OracleGateConfig | None = None, *, seed: int = 0, **_: Any) -> None:
        super().__init__(config)
        self.n_modules = 0
        self._assigned: dict[str, int] = {}
        self._selected = 0

    def begin_trial(self) -> None:
        pass

    def add_module(self) -> None:
        self.n_modules += 1

    def current(self) -> int:
        return self._selected

    def select_for(self, policy: str | None) -> bool:
        """Point at ``policy``'s module; return True if it needs a module that does not exist."""
        if policy is None:
            return False
        if policy not in self._assigned:
            self._assigned[policy] = len(self._assigned)
        idx = self._assigned[policy]
        if idx < self.n_modules:
            self._selected = idx
            return False
        return True

    def step(self, observation: GateInput) -> GateDecision:
        if observation.opponent_policy is None:
            raise ValueError("the oracle gate needs GateInput.opponent_policy (the true opponent policy)")
        need = self.select_for(observation.opponent_policy)
        signal = np.zeros(self.n_modules)
        if self.n_modules:
            signal[self._selected] = 1.0
        return GateDecision(self._selected, need, signal)

    def state_dict(self) -> dict[str, Any]:
        return {"selected": self._selected, "assigned": self._assigned, "n_modules": self.n_modules}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._selected = int(state["selected"])
        self._assigned = {str(k): int(v) for k, v in state.get("assigned", {}).items()}
        self.n_modules = int(state.get("n_modules", self.n_modules))


@hookimpl
def modlearn_register_components(registry: Any) -> None:
    registry.add(PaperGate)
    registry.add(BayesGate)
    registry.add(RLCDGate)
    registry.add(OracleGate)
