"""Gate ``paper``: the paper's own gate, section 3.3's selection and section 3.4's test as written.

For each module i, over the last T transitions (eq. in section 3.3):

    g_i = prod_{t=-T+1..0} exp(lambda p_i^t),     log g_i = lambda sum_t p_i^t,

where p_i^t is module i's probability of transition t; the module with the largest g_i is
selected (ties to the current module). Section 3.4 adds a module when "all gating signals g_i
become small": here, when every module's mean p over the window's steps at (s, a) it knows is
below ``signal_threshold`` (each module having seen ``min_evidence`` such steps in the trial and
been selected in ``min_trials`` trials, section 4.2: a young model cannot be judged).
"""

from __future__ import annotations

from collections import deque
from functools import reduce
from operator import add
from typing import Any, ClassVar

import numpy as np
from pydantic import Field

from modlearn.gates.state import field, index, n_modules, numbers
from modlearn.interfaces import ComponentConfig, Gate, GateDecision, GateInput


class WindowConfig(ComponentConfig):
    """Section 3.3's window, shared by the ``paper`` and ``fit`` gates."""

    window: int = Field(10, ge=1, description="T: how many recent transitions the gate signal covers")
    lam: float = Field(1.0, gt=0, description="lambda: the scale of each transition's probability")


class SignalWindow:
    """The last T steps' p_i^t and, per module, whether it knew the step's (s, a), as lists (a
    step is a few modules' numbers: Python floats cost less than numpy calls); the selection
    argmax_i log g_i (section 3.3). Changed only through :meth:`push`, :meth:`clear` and
    :meth:`restore`, which is what lets :meth:`log_g` keep its last sums while nothing entered
    the window (a step of the ``fit`` gate that leaves the state unchanged)."""

    def __init__(self, size: int) -> None:
        self.steps: deque[tuple[list[float], list[bool]]] = deque(maxlen=size)
        self._p: deque[list[float]] = deque(maxlen=size)  # the steps' p_i^t alone, what log_g adds
        self._log_g: tuple[float, int, list[float]] | None = None  # (lam, n, log g) of the window as it is

    def push(self, p: list[float], seen: list[bool]) -> None:
        self.steps.append((p, seen))
        self._p.append(p)
        self._log_g = None

    def clear(self) -> None:
        self.steps.clear()
        self._p.clear()
        self._log_g = None

    def restore(self, steps: list[tuple[list[float], list[bool]]]) -> None:
        """The window becomes ``steps`` (checked by :meth:`read`)."""
        self.steps.clear()
        self.steps.extend(steps)
        self._p.clear()
        self._p.extend(p for p, _seen in self.steps)
        self._log_g = None

    def log_g(self, lam: float, n: int) -> list[float]:
        """log g_i = lambda sum_t p_i^t, the window's steps added in order (section 3.3); a new
        list each call."""
        memo = self._log_g
        if memo is not None and memo[0] == lam and memo[1] == n:
            return list(memo[2])
        if not self._p:
            out = [0.0] * n
        else:  # each module's p_i^t of the window, oldest first, added in that order
            out = [lam * reduce(add, column) for column in zip(*self._p, strict=True)]  # g_i = prod_t exp(lambda p_i^t)
        self._log_g = (lam, n, out)
        return list(out)

    @staticmethod
    def select(log_g: list[float], current: int) -> int:
        """argmax_i g_i (the first of equals), ties to the current module."""
        best = max(log_g)
        return log_g.index(best) if log_g[current] < best - 1e-12 else current

    def state(self) -> list[list[list[Any]]]:
        return [[list(p), list(seen)] for p, seen in self.steps]

    def read(self, state: Any, n: int) -> list[tuple[list[float], list[bool]]]:
        """The checked steps of :meth:`state` for ``n`` modules (``ValueError`` naming the field)."""
        window = field(state, "window", "")
        if not isinstance(window, list) or len(window) > (self.steps.maxlen or 0):
            raise ValueError(f"window: expected a list of at most {self.steps.maxlen} steps")
        steps = []
        for j, w in enumerate(window):
            cols = {"p": w[0], "seen": w[1]} if isinstance(w, list) and len(w) == 2 else {}
            steps.append((numbers(cols, "p", f"window.{j}.", (n,)).tolist(),
                          numbers(cols, "seen", f"window.{j}.", (n,), "bool").tolist()))  # fmt: skip
        return steps


class PaperGateConfig(WindowConfig):
    min_visits: int = Field(2, ge=1, description="a module knows (s, a) once it has seen it this often")
    signal_threshold: float = Field(0.05, gt=0, lt=1, description="mean p below which g_i is small")
    min_evidence: int = Field(5, ge=1, description="steps at known (s, a) each module needs in the trial before all_bad")
    min_trials: int = Field(
        50,
        ge=0,
        description="a module is judged only after it was the selected one in this many trials: a young "
        "model has too few experiences to evaluate its fitness (paper, section 4.2)",
    )


class PaperGate(Gate):
    """Section 3.3's selection and section 3.4's literal "all gating signals are small" test (see
    the module's doc). In an aliased state space a right model often gives its observed
    transitions only p ~ 0.3 and a wrong one not much less, so this test tells them apart poorly;
    the ``fit`` gate keeps the selection and decides on the trial's evidence instead."""

    kind: ClassVar[str] = "paper"
    Config = PaperGateConfig

    def __init__(self, config: PaperGateConfig | None = None, *, seed: int = 0, **_: Any) -> None:
        super().__init__(config)
        self._window = SignalWindow(self.config.window)
        self._n_ev = np.zeros(0)  # per module: steps at known (s, a) in this trial
        self._steps = np.zeros(0)  # per module: steps selected in this trial
        self.trials_selected: list[int] = []  # per module: trials in which it was selected most

    def begin_trial(self) -> None:
        if self._steps.any():
            self.trials_selected[int(np.argmax(self._steps))] += 1
        self._window.clear()
        self._n_ev = np.zeros(self.n_modules)
        self._steps = np.zeros(self.n_modules)

    def add_module(self) -> None:
        super().add_module()
        self._window.clear()  # the new module has no history in the window
        self._n_ev = np.append(self._n_ev, 0.0)
        self._steps = np.append(self._steps, 0.0)
        self.trials_selected.append(0)

    def remove_module(self, index: int, into: int) -> None:
        super().remove_module(index, into)
        self._window.clear()  # the window's columns are the old modules'
        self.trials_selected[into] += self.trials_selected.pop(index)
        for per_module in ("_n_ev", "_steps"):
            v = getattr(self, per_module)
            v[into] += v[index]
            setattr(self, per_module, np.delete(v, index))

    def step(self, observation: GateInput) -> GateDecision:
        c = self.config
        p = np.asarray(observation.prob, dtype=float).tolist()
        seen = [v >= c.min_visits for v in np.asarray(observation.visits).tolist()]
        self._window.push(p, seen)
        log_g = self._window.log_g(c.lam, len(p))
        self.selected = self._window.select(log_g, self.selected)
        self._steps[self.selected] += 1
        probs = np.stack([w[0] for w in self._window.steps])
        evidence = np.stack([w[1] for w in self._window.steps])
        n_ev = evidence.sum(axis=0)
        self._n_ev += seen
        mean_seen = np.where(n_ev > 0, (probs * evidence).sum(axis=0) / np.maximum(n_ev, 1), 1.0)
        all_bad = bool(
            np.all(np.array(self.trials_selected) >= c.min_trials)
            and np.all(self._n_ev >= c.min_evidence)
            and np.all(mean_seen < c.signal_threshold)
        )
        return GateDecision(self.selected, all_bad, np.array(log_g))

    def state_dict(self) -> dict[str, Any]:
        return {"selected": self.selected, "n_modules": self.n_modules, "n_ev": self._n_ev.tolist(),
                "steps": self._steps.tolist(), "trials_selected": list(self.trials_selected),
                "window": self._window.state()}  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = n_modules(state, "")
        selected = index(state, "selected", "", n)
        n_ev, steps = numbers(state, "n_ev", "", (n,)), numbers(state, "steps", "", (n,))
        trials = numbers(state, "trials_selected", "", (n,), "int").tolist()
        window = self._window.read(state, n)
        self.n_modules, self.selected, self._n_ev, self._steps, self.trials_selected = n, selected, n_ev, steps, trials
        self._window.restore(window)

