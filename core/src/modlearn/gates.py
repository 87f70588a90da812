"""The core's built-in gates, registered through the same entry point as any plugin.

* ``paper``  -- section 3.3: g_i = prod_t exp(lambda p_i^t) over the last T transitions.
* ``oracle`` -- the module is chosen by the true opponent policy (an upper-bound baseline).

"""

from __future__ import annotations

from collections import deque
from typing import Any, ClassVar

import numpy as np
from pydantic import Field

from modlearn.hookspecs import hookimpl
from modlearn.interfaces import ComponentConfig, Gate, GateDecision, GateInput


class PaperGateConfig(ComponentConfig):
    window: int = Field(10, ge=1, description="T: how many recent transitions the gate signal covers")
    lam: float = Field(1.0, gt=0, description="lambda: the scale of each transition's probability")
    bad_threshold: float = Field(
        0.05,
        gt=0,
        lt=1,
        description="every module predicts badly when each one's mean p over its evidence in the window "
        "is below this (so every g_i < exp(lambda * T * bad_threshold))",
    )
    min_visits: int = Field(
        2, ge=1, description="a step is evidence about a module only if the module saw its (s, a) this often"
    )
    min_evidence: int = Field(5, ge=1, description="steps of evidence each module needs before all_bad")
    keep_selection: bool = Field(True, description="a new trial starts with the last trial's module")


class PaperGate(Gate):
    """Section 3.3's gate. With ``lam`` and ``window`` it computes, for each module i,

    log g_i = lambda * sum_{t=-T+1..0} p_i^t

    and selects argmax_i g_i (ties to the current module). Section 3.4's "all gating signals are
    small" is measured on that unnormalised signal, restricted to steps where the module has
    experience of (s, a) (``min_visits``), so that an unseen state does not count as a new
    opponent.
    """

    kind: ClassVar[str] = "paper"
    Config = PaperGateConfig

    def __init__(self, config: PaperGateConfig | None = None, *, seed: int = 0, **_: Any) -> None:
        super().__init__(config)
        self.n_modules = 0
        self._selected = 0
        self._window: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.config.window)

    def begin_trial(self) -> None:
        self._window.clear()
        if not self.config.keep_selection:
            self._selected = 0

    def add_module(self) -> None:
        self.n_modules += 1
        self._window.clear()  # the new module has no history in the window

    def current(self) -> int:
        return self._selected

    def step(self, observation: GateInput) -> GateDecision:
        c = self.config
        p = np.asarray(observation.prob, dtype=float)
        seen = np.asarray(observation.visits) >= c.min_visits
        self._window.append((p, seen))
        probs = np.stack([w[0] for w in self._window])
        evidence = np.stack([w[1] for w in self._window])
        log_g = c.lam * probs.sum(axis=0)  # g_i = prod_t exp(lambda p_i^t)
        best = float(log_g.max())
        if log_g[self._selected] < best - 1e-12:
            self._selected = int(np.argmax(log_g))
        n_ev = evidence.sum(axis=0)
        mean_seen = np.where(n_ev > 0, (probs * evidence).sum(axis=0) / np.maximum(n_ev, 1), 1.0)
        all_bad = bool(np.all(n_ev >= c.min_evidence) and np.all(mean_seen < c.bad_threshold))
        return GateDecision(self._selected, all_bad, log_g)

    def state_dict(self) -> dict[str, Any]:
        return {"selected": self._selected, "n_modules": self.n_modules}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._selected = int(state["selected"])
        self.n_modules = int(state.get("n_modules", self.n_modules))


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
    registry.add(OracleGate)
