"""Gates ``oracle`` and ``oracle_step``: the module is chosen by the true opponent policy (the
i-th policy seen gets module i), and a module is asked for the first time a policy is seen. Upper
bounds, not learners: they read the ground truth that :meth:`Gate.observe_truth` gives at each
trial's start.

* ``oracle``: the right module acts from the trial's first action on (the upper bound of any learner).
* ``oracle_step``: the right module is chosen at the trial's first observed transition, as a gate
  that reads transitions could at best, so the first action comes from the previous trial's module.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from modlearn.gates.state import field, index, n_modules
from modlearn.interfaces import ComponentConfig, Gate, GateDecision, GateInput


class OracleStepGateConfig(ComponentConfig):
    """No settings."""


class OracleGateConfig(ComponentConfig):
    """No settings."""


class OracleStepGate(Gate):
    """The true opponent policy's module from the trial's first observed transition on."""

    kind: ClassVar[str] = "oracle_step"
    Config = OracleStepGateConfig

    def __init__(self, config: ComponentConfig | None = None, *, seed: int = 0, **_: Any) -> None:
        super().__init__(config)
        self._assigned: dict[str, int] = {}
        self._truth: str | None = None

    def observe_truth(self, opponent_policy: str | None) -> None:
        self._truth = opponent_policy

    def select_for(self, policy: str | None) -> bool:
        """Point at ``policy``'s module; return True if it needs a module that does not exist."""
        if policy is None:
            return False
        if policy not in self._assigned:
            self._assigned[policy] = len(self._assigned)
        idx = self._assigned[policy]
        if idx < self.n_modules:
            self.selected = idx
            return False
        return True

    def step(self, observation: GateInput) -> GateDecision:
        if self._truth is None:
            raise ValueError(f"the {self.kind} gate needs the true opponent policy (Gate.observe_truth gave none)")
        need = self.select_for(self._truth)
        signal = np.zeros(self.n_modules)
        if self.n_modules:
            signal[self.selected] = 1.0
        return GateDecision(self.selected, need, signal)

    def state_dict(self) -> dict[str, Any]:
        return {"selected": self.selected, "assigned": self._assigned, "n_modules": self.n_modules}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = n_modules(state, "")
        selected = index(state, "selected", "", n)
        assigned = field(state, "assigned", "")
        if not isinstance(assigned, dict) or any(
            not isinstance(v, int) or isinstance(v, bool) or v < 0 for v in assigned.values()
        ) or sorted(assigned.values()) != list(range(len(assigned))):  # fmt: skip
            raise ValueError(f"assigned: {str(assigned)[:80]} does not number the policies seen 0, 1, ...")
        self.n_modules, self.selected = n, selected
        self._assigned = {str(k): int(v) for k, v in assigned.items()}


class OracleGate(OracleStepGate):
    """The true opponent policy's module from the trial's first action on."""

    kind: ClassVar[str] = "oracle"
    Config = OracleGateConfig

    def observe_truth(self, opponent_policy: str | None) -> None:
        super().observe_truth(opponent_policy)
        self.select_for(opponent_policy)  # the right module from the trial's first action on
