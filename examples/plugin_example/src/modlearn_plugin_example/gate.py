"""Gate ``mosaic``: soft responsibilities over modules, after MOSAIC (Haruno, Wolpert and
Kawato, *MOSAIC model for sensorimotor learning and control*, Neural Computation 2001).

Each module i carries a responsibility lambda_i (a posterior that module i generates the current
transitions). At every step

    prior_i    ~ (lambda_i)^persistence, mixed with ``floor`` of the uniform distribution
    lambda_i   ~ prior_i * p_i^sharpness

where ``p_i`` is module i's P(s'|s,a) of the transition just observed. ``persistence`` < 1 is
MOSAIC's temporal continuity of the responsibility predictor: old evidence fades, so the gate can
follow an opponent that changes its policy within a trial. A module that has not seen (s, a)
(``visits`` < ``min_visits``) gets exponent 0: novelty of the state is no evidence about it.

The selected module is the most responsible one. Every module predicts badly when the
responsibility-weighted likelihood sum_i lambda_i p_i, averaged in log over the last ``window``
evidence steps, falls below ``bad_log_prob``.
"""

from __future__ import annotations

from collections import deque
from typing import Any, ClassVar

import numpy as np
from modlearn import ComponentConfig, Gate, GateDecision, GateInput
from pydantic import Field


class MosaicGateConfig(ComponentConfig):
    sharpness: float = Field(1.0, gt=0, description="exponent of the likelihood (MOSAIC's 1 / (2 sigma^2))")
    persistence: float = Field(0.9, ge=0, le=1, description="how much of the last responsibility carries over")
    floor: float = Field(0.01, ge=0, lt=1, description="share of the uniform distribution mixed into the prior")
    trial_reset: float = Field(0.5, ge=0, le=1, description="at a trial start, mix this much of the uniform in")
    min_visits: int = Field(1, ge=1, description="a step is evidence about a module if it saw (s, a) this often")
    window: int = Field(10, ge=1, description="evidence steps the 'all bad' test averages over")
    bad_log_prob: float = Field(-5.0, lt=0, description="all modules are bad when the mean log mixture likelihood is below")
    prob_floor: float = Field(1e-12, gt=0, lt=1, description="lower bound of a transition probability")


class MosaicGate(Gate):
    kind: ClassVar[str] = "mosaic"
    Config = MosaicGateConfig

    def __init__(self, config: MosaicGateConfig | None = None, *, seed: int = 0, **context: Any) -> None:
        super().__init__(config)
        self.n_modules = 0
        self.responsibility = np.zeros(0)
        self._selected = 0
        self._fit: deque[float] = deque(maxlen=self.config.window)

    def _uniform(self) -> np.ndarray:
        return np.full(self.n_modules, 1.0 / self.n_modules) if self.n_modules else np.zeros(0)

    def begin_trial(self) -> None:
        c = self.config
        if self.n_modules:
            self.responsibility = (1 - c.trial_reset) * self.responsibility + c.trial_reset * self._uniform()
        self._fit.clear()

    def add_module(self) -> None:
        self.n_modules += 1
        r = np.append(self.responsibility, 1.0 / self.n_modules)
        self.responsibility = r / r.sum()
        self._fit.clear()

    def current(self) -> int:
        return self._selected

    def step(self, observation: GateInput) -> GateDecision:
        c = self.config
        p = np.maximum(np.asarray(observation.prob, dtype=float), c.prob_floor)
        seen = np.asarray(observation.visits) >= c.min_visits
        prior = np.power(np.maximum(self.responsibility, 1e-300), c.persistence)
        prior = (1 - c.floor) * prior / prior.sum() + c.floor * self._uniform()
        log_post = np.log(prior) + np.where(seen, c.sharpness * np.log(p), 0.0)
        post = np.exp(log_post - log_post.max())
        self.responsibility = post / post.sum()
        best = int(np.argmax(self.responsibility))
        if self.responsibility[best] > self.responsibility[self._selected] + 1e-12:
            self._selected = best
        if seen.all():
            self._fit.append(float(np.log(np.dot(prior, p))))  # predictive likelihood of the mixture
        all_bad = bool(len(self._fit) == self._fit.maxlen and np.mean(self._fit) < c.bad_log_prob)
        return GateDecision(self._selected, all_bad, self.responsibility.copy())

    def state_dict(self) -> dict[str, Any]:
        return {"selected": self._selected, "n_modules": self.n_modules,
                "responsibility": self.responsibility.tolist()}  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._selected = int(state["selected"])
        self.n_modules = int(state.get("n_modules", self.n_modules))
        self.responsibility = np.array(state.get("responsibility", self._uniform()), dtype=float)
