"""Gate ``fit``: section 3.3's selection (one change, below), and a module is added when the trial's evidence shows
every module wrong for the current situation (:class:`~modlearn.gates.evidence.TrialFit`).

The selection is the ``paper`` gate's, log g_i = lambda sum_t p_i^t over the last T transitions,
optionally over changes of state only (``state_changes``). In the passing task the held opening
gives self-loops s -> s, and a self-loop says mostly how sharp a model's counts are, not which
opponent acts: three self-loops of the opening's stop give the module with the most visits a
lead that outweighs the one transition that shows the blocker's side. With ``state_changes`` a
step that leaves the state unchanged adds nothing to the window, and a change s -> s' scores the
probability that, when the state changes, it changes to s':
p_i^t = P_i(s' | s, a) / (1 - P_i(s | s, a)) (:attr:`GateInput.stay_prob`).

One change to the selection: a module that the trial's own evidence has shown wrong (its LLR
past ``alarm_llr`` and its known pairs agreeing, :meth:`TrialFit.condemned`) is not
selected again in that trial while some module is not shown wrong. Otherwise, where a module
meets states new to every module (the old module relearning its start after the opening), the
window can hand the steps back to a module already shown wrong, which then acts, and learns,
in the other situation.

Section 3.4's "all gating signals are small" is decided per module by :class:`TrialFit`'s
log-likelihood ratio (wrong : right) summed over the trial (the opponent keeps its policy within
a trial): a module is added when every mature module is :meth:`TrialFit.wrong` at ``alarm_llr``.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from pydantic import Field

from modlearn.gates.evidence import FitConfig, TrialFit
from modlearn.gates.paper import SignalWindow, WindowConfig
from modlearn.gates.state import field, flag, index, n_modules
from modlearn.interfaces import Gate, GateDecision, GateInput


class FitGateConfig(FitConfig, WindowConfig):
    state_changes: bool = Field(
        False,
        description="p_i^t is the probability of a change of state: a step whose state stays the same (a held "
        "action that changed nothing) is not a transition of its own, and a change from s to s' scores "
        "P_i(s' | s, a) / (1 - P_i(s | s, a)); False scores every step, self-loops too",
    )
    alarm_llr: float = Field(
        20.0, gt=0, description="log-likelihood ratio (wrong : right) over a trial at which a module is wrong"
    )


class FitGate(Gate):
    """Section 3.3's selection (but for modules shown wrong in the trial) with the trial-fit test of
    section 3.4 (see the module's doc)."""

    kind: ClassVar[str] = "fit"
    Config = FitGateConfig

    def __init__(self, config: FitGateConfig | None = None, *, seed: int = 0, **_: Any) -> None:
        super().__init__(config)
        self._window = SignalWindow(self.config.window)
        self._fit = TrialFit(self.config)
        self._alarmed = False

    def begin_trial(self) -> None:
        self._fit.end_trial(learn=not self._alarmed)
        self._window.clear()
        self._alarmed = False

    def add_module(self) -> None:
        super().add_module()
        self._window.clear()  # the new module has no history in the window
        self._fit.add_module()

    def remove_module(self, index: int, into: int) -> None:
        super().remove_module(index, into)
        self._window.clear()  # the window's columns are the old modules'
        self._fit.remove_module(index, into)

    def in_doubt(self) -> np.ndarray | None:
        return None if self._alarmed else self._fit.in_doubt()

    def step(self, observation: GateInput) -> GateDecision:
        c = self.config
        t, prob, visit_counts, unseen, stay_prob = observation  # float64 arrays, one entry per module
        p = prob.tolist()
        visits = visit_counts.tolist()
        window = self._window
        if not c.state_changes or t.next_state != t.state or t.terminal:
            if c.state_changes:  # p_i^t = P_i(s' | s, a) / (1 - P_i(s | s, a)), the probability of this change
                changed = []
                for pi, si in zip(p, stay_prob.tolist(), strict=True):
                    x = pi / max(1.0 - si, 1e-12)
                    changed.append(0.0 if x < 0.0 else 1.0 if x > 1.0 else x)  # min(max(x, 0.0), 1.0), NaN kept
            else:
                changed = p
            mv = c.min_visits
            window.push(changed, [v >= mv for v in visits])
        log_g = window.log_g(c.lam, len(p))  # log g_i = lambda sum_t p_i^t (section 3.3)
        # a module the trial's own evidence has shown wrong (its LLR past alarm_llr, its known pairs
        # agreeing) is not selected again in the trial while another module is not
        fit, alarm = self._fit, c.alarm_llr
        shown = fit.shown_wrong(alarm)
        if True in shown and False in shown:
            self.selected = window.select([-math.inf if x else g for x, g in zip(shown, log_g, strict=True)],
                                          self.selected)  # fmt: skip
        else:
            self.selected = window.select(log_g, self.selected)
        fit.note_selected(self.selected)
        fit.step_llr(t, p, visits, unseen.tolist())
        all_bad = fit.all_wrong(alarm)  # every module mature and wrong (section 3.4)
        self._alarmed |= all_bad
        return GateDecision(self.selected, all_bad, np.array(log_g))

    def state_dict(self) -> dict[str, Any]:
        return {"selected": self.selected, "n_modules": self.n_modules, "fit": self._fit.state_dict(),
                "alarmed": self._alarmed, "window": self._window.state()}  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = n_modules(state, "")
        selected = index(state, "selected", "", n)
        alarmed = flag(state, "alarmed", "")
        window = self._window.read(state, n)
        fit = TrialFit(self.config)
        for _ in range(n):
            fit.add_module()
        fit.load_state_dict(field(state, "fit", ""), n)
        self.n_modules, self.selected, self._fit, self._alarmed = n, selected, fit, alarmed
        self._window.restore(window)
