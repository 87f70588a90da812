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

Beyond the paper, off by default: with ``surprise_ends`` = k a module is also added when k trials
within the last ``surprise_window`` ended unforeseen: the trial's last transition new to every
module that knows its pair (it expects fewer than half an occurrence: p (N + 1) < 1/2), at a pair
every mature module knows. A trial that ends after a few steps cannot sum to ``alarm_llr``, but
its end at a pair seen in hundreds of trials, as no module has seen it end, is rare under any of
them. The module that ran the first such trial learns its end; the same end counts again when it
recurs (docs/results-beyond.md: the novel opponent that intercepts in the opening).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from pydantic import Field

from modlearn.gates.evidence import FitConfig, TrialFit
from modlearn.gates.paper import SignalWindow, WindowConfig
from modlearn.gates.state import field, flag, index, n_modules
from modlearn.interfaces import Gate, GateDecision, GateInput, Transition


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
    surprise_ends: int | None = Field(
        None,
        ge=1,
        description="None: off. Else a module is also added when this many trials within surprise_window ended "
        "unforeseen: the last transition new to every module that knows its pair (p (N + 1) < 1/2), at a pair every "
        "mature module knows; such an end counts again when it recurs (the module that ran the first one learned "
        "it). A short trial's end is evidence its few steps cannot sum to alarm_llr",
    )
    surprise_window: int = Field(50, ge=1, description="the trials over which surprise_ends are counted")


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
        self._trial = 0  # trials begun (surprise_ends)
        self._surprise_trials: list[int] = []  # the trials (of the last surprise_window) that ended unforeseen
        self._surprise_ends: set[tuple[int, int, int]] = set()  # their last transitions (s, a, s')

    def begin_trial(self) -> None:
        self._fit.end_trial(learn=not self._alarmed)
        self._window.clear()
        self._alarmed = False
        self._trial += 1

    def add_module(self) -> None:
        super().add_module()
        self._window.clear()  # the new module has no history in the window
        self._fit.add_module()
        self._surprise_trials, self._surprise_ends = [], set()  # the new module is fed the surprise

    def _surprise_alarm(self, t: Transition, p: list[float], visits: list[float]) -> bool:
        """This trial ended unforeseen (``surprise_ends``, see its description) and is the
        ``surprise_ends``-th such trial of the last ``surprise_window``."""
        c = self.config
        mature = self._fit.mature()
        if not any(mature) or any(m and v < c.min_visits for m, v in zip(mature, visits, strict=True)):
            return False  # no mature module, or one that does not know the pair
        end = (t.state, t.action, t.next_state)
        foreseen = any(v >= c.min_visits and pi * (v + 1) >= 0.5 for pi, v in zip(p, visits, strict=True))
        if foreseen and end not in self._surprise_ends:
            return False
        self._surprise_ends.add(end)
        self._surprise_trials = [k for k in self._surprise_trials if k > self._trial - c.surprise_window]
        self._surprise_trials.append(self._trial)
        return len(self._surprise_trials) >= c.surprise_ends  # type: ignore[operator]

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
        if c.surprise_ends is not None and t.terminal and self._surprise_alarm(t, p, visits):
            all_bad = True
        self._alarmed |= all_bad
        return GateDecision(self.selected, all_bad, np.array(log_g))

    def state_dict(self) -> dict[str, Any]:
        state = {"selected": self.selected, "n_modules": self.n_modules, "fit": self._fit.state_dict(),
                 "alarmed": self._alarmed, "window": self._window.state()}  # fmt: skip
        if self.config.surprise_ends is not None:
            state["surprise"] = {"trial": self._trial, "trials": list(self._surprise_trials),
                                 "ends": [list(e) for e in sorted(self._surprise_ends)]}  # fmt: skip
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = n_modules(state, "")
        selected = index(state, "selected", "", n)
        alarmed = flag(state, "alarmed", "")
        window = self._window.read(state, n)
        fit = TrialFit(self.config)
        for _ in range(n):
            fit.add_module()
        fit.load_state_dict(field(state, "fit", ""), n)
        surprise = self._read_surprise(state) if self.config.surprise_ends is not None else (0, [], set())
        self.n_modules, self.selected, self._fit, self._alarmed = n, selected, fit, alarmed
        self._window.restore(window)
        self._trial, self._surprise_trials, self._surprise_ends = surprise

    @staticmethod
    def _read_surprise(state: dict[str, Any]) -> tuple[int, list[int], set[tuple[int, int, int]]]:
        surprise = field(state, "surprise", "")
        trial = field(surprise, "trial", "surprise.")
        if not isinstance(trial, int) or isinstance(trial, bool) or trial < 0:
            raise ValueError(f"surprise.trial: {trial!r} is not a trial count")
        trials = field(surprise, "trials", "surprise.")
        if not isinstance(trials, list) or any(not isinstance(k, int) or isinstance(k, bool) or not 0 <= k <= trial
                                                for k in trials):  # fmt: skip
            raise ValueError(f"surprise.trials: expected trial numbers up to {trial}, got {str(trials)[:80]}")
        ends = field(surprise, "ends", "surprise.")
        if not isinstance(ends, list) or any(not isinstance(e, list) or len(e) != 3 or
                                             any(not isinstance(x, int) or isinstance(x, bool) or x < 0 for x in e)
                                             for e in ends):  # fmt: skip
            raise ValueError(f"surprise.ends: expected [state, action, next_state] triples, got {str(ends)[:80]}")
        return trial, list(trials), {(e[0], e[1], e[2]) for e in ends}
