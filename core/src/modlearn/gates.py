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



# --- checkpoints: a gate's state_dict is checked field by field before anything is restored ------


def _field(state: Any, key: str, where: str) -> Any:
    if not isinstance(state, dict):
        raise ValueError(f"{where.rstrip('.')}: expected a mapping, got {type(state).__name__}")
    if key not in state:
        raise ValueError(f"{where}{key}: missing")
    return state[key]


def _numbers(state: Any, key: str, where: str, shape: tuple[int, ...], kind: str = "float") -> np.ndarray:
    """``state[key]`` as an array of ``shape`` of floats, non-negative ints or bools."""
    value = _field(state, key, where)
    ok = {"float": (int, float), "int": (int,), "bool": (bool,)}[kind]
    try:
        arr = np.array(value, dtype=object)
        flat = arr.ravel().tolist() if arr.shape == shape or (isinstance(value, list) and not value and 0 in shape) else None
    except (ValueError, TypeError):
        flat = None
    if flat is None or any(not isinstance(x, ok) or (kind != "bool" and isinstance(x, bool)) for x in flat):
        raise ValueError(f"{where}{key}: expected {kind}s of shape {shape}, got {str(value)[:80]}")
    if kind == "int" and any(x < 0 for x in flat):
        raise ValueError(f"{where}{key}: a count is negative")
    return np.array(flat, dtype={"float": float, "int": np.int64, "bool": bool}[kind]).reshape(shape)


def _index(state: Any, key: str, where: str, n: int, *, none: bool = False) -> int | None:
    value = _field(state, key, where)
    if value is None and none:
        return None
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < max(n, 1):
        raise ValueError(f"{where}{key}: {value!r} is not a module index (the gate has {n} modules)")
    return value


def _n_modules(state: Any, where: str) -> int:
    n = _field(state, "n_modules", where)
    if not isinstance(n, int) or isinstance(n, bool) or n < 0:
        raise ValueError(f"{where}n_modules: {n!r} is not a module count")
    return n


def _flag(state: Any, key: str, where: str) -> bool:
    value = _field(state, key, where)
    if not isinstance(value, bool):
        raise ValueError(f"{where}{key}: {value!r} is not true or false")
    return value


class FitConfig(ComponentConfig):
    """How a module that is right for the current situation differs from one that is wrong."""

    min_visits: int = Field(
        2, ge=1, description="a module knows (s, a) once it has seen it this often; unknown pairs are state novelty"
    )
    coverage_drop: float = Field(
        0.5,
        gt=0,
        lt=1,
        description="a wrong module knows this share fewer of the (s, a) the trial visits than it usually does",
    )
    novelty_rise: float = Field(
        0.3, gt=0, lt=1, description="a wrong module sees this much more often successors it never saw there"
    )
    baseline_rate: float = Field(0.05, gt=0, le=1, description="learning rate of each module's baseline")
    min_known: int = Field(5, ge=1, description="known (s, a) in the trial a module needs before it can be wrong")
    learn_below: float = Field(
        20.0, description="a mature module learns its baseline only from trials whose LLR stays below this"
    )
    outcome_drop: float = Field(
        0.5,
        ge=0,
        lt=1,
        description="a wrong module's trials end with this share less of the reward its trials usually end with",
    )
    run_trials: int = Field(
        1,
        ge=1,
        description="the evidence of up to this many consecutive trials that each lean wrong adds up (1: each "
        "trial alone; the opponent keeps a policy for many trials, so short trials' evidence can add up)",
    )
    min_trials: int = Field(
        50,
        ge=0,
        description="a module is judged only after it was the selected one in this many trials: a young "
        "model has too few experiences to evaluate its fitness (paper, section 4.2)",
    )


class TrialFit:
    """Per step, the log-likelihood ratio "module i is wrong" : "module i is right" (LLR_i).

    Each step gives two observations per module: whether it knows (s, a) (visits >= min_visits)
    and, if so, whether the outcome (s', terminal, reward) is new to it there (it expects fewer
    than half an occurrence in its N tries: p (N + 1) < 1/2). A right module knows a share c of
    the pairs (learned from the trials it explained, a running mean) and is surprised at a pair
    with probability r: the larger of its measured rate of surprises and the pair's own unseen
    mass (:meth:`Predictor.novelty`; a surprise where the outcomes are well known weighs more
    than one at a noisy pair). A wrong module knows c (1 - coverage_drop) and is surprised at
    r + novelty_rise. One unknown pair is weak evidence (a new state is no proof of a new
    opponent); a sustained excess of unknown pairs and new outcomes is strong evidence. A
    transition already found new in the trial is not counted again (the models change only
    between trials). When the trial ends, its final reward is evidence about the module that
    acted most: its trials usually end with a mean reward rho, a wrong module's with
    rho (1 - outcome_drop).

    Unknown pairs alone never condemn a module: :meth:`condemned` also asks that the module knew
    at least ``min_known`` pairs and that, on those, the new-outcome evidence alone already points
    to "wrong". With ``run_trials`` > 1 the evidence of consecutive trials that each lean wrong
    adds up (:meth:`evidence`).
    """

    def __init__(self, config: FitConfig) -> None:
        self.c = config
        self.coverage: list[float] = []
        self.outcome: list[float] = []  # per module: mean final reward (clipped to [0, 1]) of its trials
        self._final: float | None = None  # this trial's final reward, once it ended
        self.novelty: list[float] = []
        self.n_learned: list[int] = []
        self.trials_selected: list[int] = []
        self._counts = np.zeros((0, 3))  # per module in this trial: steps, known, novel
        self._known_llr = np.zeros(0)  # per module in this trial: the new-successor part of the LLR
        self.total = np.zeros(0)  # per module: the LLR summed over this trial so far
        # per module, over the unbroken run of trials before this one that each leaned wrong:
        self.cusum = np.zeros(0)  # their LLR
        self._run_known = np.zeros(0)  # their known pairs
        self._run_known_llr = np.zeros(0)  # the new-outcome part of their LLR
        # the last run_trials - 1 trials: (LLR, known pairs, known-pair LLR, leaned wrong) per module
        self._history: deque[tuple[np.ndarray, ...]] = deque(maxlen=max(0, config.run_trials - 1))
        self._prev_leaned = np.zeros(0, bool)  # per module: the previous trial leaned wrong
        self._steps_selected = np.zeros(0)
        self._novel_seen: set[tuple[int, int, int]] = set()

    @property
    def n_modules(self) -> int:
        return len(self.coverage)

    def add_module(self) -> None:
        self.outcome.append(0.5)
        self.coverage.append(0.8)
        self.novelty.append(0.1)
        self.n_learned.append(0)
        self.trials_selected.append(0)
        self._counts = np.vstack([self._counts, np.zeros(3)])
        self._known_llr = np.append(self._known_llr, 0.0)
        self.total = np.append(self.total, 0.0)
        self.cusum = np.append(self.cusum, 0.0)
        self._run_known = np.append(self._run_known, 0.0)
        self._run_known_llr = np.append(self._run_known_llr, 0.0)
        self._prev_leaned = np.append(self._prev_leaned, False)
        for i, past in enumerate(self._history):
            self._history[i] = tuple(np.append(x, np.zeros(1, x.dtype)) for x in past)
        self._steps_selected = np.append(self._steps_selected, 0)

    def evidence(self) -> np.ndarray:
        """Per module, the LLR (wrong : right) of this trial plus that of the unbroken run of trials
        before it that each leaned wrong. The opponent keeps a policy for many trials, so the
        evidence of short trials adds up."""
        return self.cusum + self.total

    def wrong(self, threshold: float) -> np.ndarray:
        """Modules shown to be wrong: the accumulated LLR (:meth:`evidence`) passes ``threshold``,
        the trials before this one already leaned that way (a single odd trial is not a new
        situation), and this trial's known pairs alone agree (:meth:`condemned`)."""
        return (self.evidence() > threshold) & self._prev_leaned & self.condemned()

    def condemned(self) -> np.ndarray:
        """Modules for which the known pairs themselves say "wrong" (see class doc), over this
        trial and the run of wrong-leaning trials before it."""
        known = self._run_known + self._counts[:, 1]
        return (known >= self.c.min_known) & (self._run_known_llr + self._known_llr > 0)

    def mature(self) -> np.ndarray:
        return np.array(self.trials_selected) >= self.c.min_trials

    def in_doubt(self) -> np.ndarray:
        """Per module, before :meth:`end_trial`: this trial leaned wrong (what the alarm asks of
        the trial before it)."""
        return (self.total > 0) & self.mature()

    def end_trial(self, learn: bool) -> None:
        """Close the trial: the module selected most in it learns its baseline from it (if
        ``learn``, i.e. nobody found that every module was wrong, and the trial looked right)."""
        if self.n_modules and self._steps_selected.any():
            i = int(np.argmax(self._steps_selected))
            self.trials_selected[i] += 1
            steps, known, novel = self._counts[i]
            # a young module learns from every trial; a mature one only from trials that looked
            # right to it, so that a new situation does not become its norm
            looked_right = self.trials_selected[i] <= self.c.min_trials or self.total[i] <= self.c.learn_below
            if learn and looked_right and steps >= 5:
                self.n_learned[i] += 1
                rate = max(self.c.baseline_rate, 1.0 / self.n_learned[i])  # running mean, then EMA
                self.coverage[i] += rate * (known / steps - self.coverage[i])
                if self._final is not None:
                    self.outcome[i] += rate * (self._final - self.outcome[i])
                if known >= 5:
                    self.novelty[i] += rate * (novel / known - self.novelty[i])
        # consecutive trials that each lean wrong, on their known pairs too, add up; any other ends the run
        leaned = (self.total > 0) & (self._known_llr > 0) & self.mature()  # a young module's runs do not count
        self._prev_leaned = self.in_doubt()
        if self._history.maxlen:
            self._history.append((self.total.copy(), self._counts[:, 1].copy(), self._known_llr.copy(), leaned))
        self._sum_trailing_run()
        self._counts[:] = 0
        self._known_llr[:] = 0
        self.total[:] = 0
        self._steps_selected[:] = 0
        self._novel_seen.clear()
        self._final = None

    def _sum_trailing_run(self) -> None:
        """cusum, _run_known, _run_known_llr: the sums over the trailing run of trials in the history
        that each leaned wrong, per module."""
        sums = [np.zeros(self.n_modules) for _ in range(3)]
        unbroken = np.ones(self.n_modules, bool)
        for past in reversed(self._history):
            unbroken &= past[3]
            for acc, x in zip(sums, past[:3], strict=False):
                acc += np.where(unbroken, x, 0.0)
        self.cusum, self._run_known, self._run_known_llr = sums

    def note_selected(self, i: int) -> None:
        self._steps_selected[i] += 1

    def llr(self, observation: GateInput) -> np.ndarray:
        c = self.c
        p = np.asarray(observation.prob, dtype=float)
        visits = np.asarray(observation.visits, dtype=float)
        known = visits >= c.min_visits
        novel = known & (p * (visits + 1) < 0.5)
        counted = np.ones(len(p), bool)
        t = observation.transition
        if t is not None and novel.any():
            if t in self._novel_seen:
                counted = ~novel  # the same new transition again: no new evidence
            self._novel_seen.add(t)
        cov = np.clip(np.array(self.coverage), 0.05, 0.98)
        nov = np.clip(np.array(self.novelty), 0.02, 0.6)  # the module's measured rate of surprises where it is right
        if observation.novelty is not None:  # ... or the pair's own unseen mass (Predictor.novelty), if higher
            nov = np.clip(np.maximum(nov, np.asarray(observation.novelty, dtype=float)), 0.02, 0.6)
        cov_w = cov * (1 - c.coverage_drop)
        nov_w = np.minimum(nov + c.novelty_rise, 0.95)
        out = np.where(
            ~known,
            np.log((1 - cov_w) / (1 - cov)),
            np.where(novel, np.log(cov_w * nov_w / (cov * nov)), np.log(cov_w * (1 - nov_w) / (cov * (1 - nov)))),
        )
        out = np.where(counted, out, 0.0)
        part = np.where(novel, np.log(nov_w / nov), np.log((1 - nov_w) / (1 - nov)))
        self._known_llr += np.where(counted & known, part, 0.0)
        if observation.terminal and observation.reward is not None and self._steps_selected.any():
            # how the trial ended, for the module that acted most in it: a module whose trials
            # usually end well and now end badly is evidence that the situation changed
            self._final = float(np.clip(observation.reward, 0.0, 1.0))
            i = int(np.argmax(self._steps_selected))
            rho = float(np.clip(self.outcome[i], 0.02, 0.98))
            rho_w = rho * (1 - c.outcome_drop)
            r = self._final
            out[i] += r * np.log(rho_w / rho) + (1 - r) * np.log((1 - rho_w) / (1 - rho))
        self.total += out
        self._counts += np.stack([counted, counted & known, counted & novel], axis=1)
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"coverage": self.coverage, "novelty": self.novelty, "outcome": self.outcome, "n_learned": self.n_learned,
                "trials_selected": self.trials_selected,
                "history": [[x.tolist() for x in past] for past in self._history],
                "prev_leaned": self._prev_leaned.tolist(),
                # the trial that ended last: it is closed (end_trial) when the next one begins
                "open_trial": {"counts": self._counts.tolist(), "known_llr": self._known_llr.tolist(),
                               "total": self.total.tolist(), "steps_selected": self._steps_selected.tolist(),
                               "final": self._final, "novel_seen": sorted(list(t) for t in self._novel_seen)}}  # fmt: skip

    def load_state_dict(self, state: dict[str, Any], n_modules: int, where: str = "fit.") -> None:
        """Restore :meth:`state_dict` for ``n_modules`` modules; a missing or ill-shaped field
        raises ``ValueError`` naming it (``where`` + key), before anything is changed."""
        n = n_modules
        vecs = {k: _numbers(state, k, where, (n,)).tolist() for k in ("coverage", "novelty", "outcome")}
        ints = {k: _numbers(state, k, where, (n,), "int").tolist() for k in ("n_learned", "trials_selected")}
        prev = _numbers(state, "prev_leaned", where, (n,), "bool")
        history = _field(state, "history", where)
        if not isinstance(history, list) or len(history) > (self._history.maxlen or 0):
            raise ValueError(f"{where}history: expected a list of at most {self._history.maxlen or 0} trials")
        past = []
        for j, h in enumerate(history):
            if not isinstance(h, list) or len(h) != 4:
                raise ValueError(f"{where}history.{j}: expected [LLR, known, known LLR, leaned]")
            cols = {str(i): x for i, x in enumerate(h)}
            past.append((*(_numbers(cols, str(i), f"{where}history.{j}.", (n,)) for i in range(3)),
                         _numbers(cols, "3", f"{where}history.{j}.", (n,), "bool")))  # fmt: skip
        o = _field(state, "open_trial", where)
        ow = f"{where}open_trial."
        counts = _numbers(o, "counts", ow, (n, 3))
        known_llr, total, steps = (_numbers(o, k, ow, (n,)) for k in ("known_llr", "total", "steps_selected"))
        final = _field(o, "final", ow)
        if final is not None and (not isinstance(final, int | float) or isinstance(final, bool)):
            raise ValueError(f"{ow}final: {final!r} is not a number")
        seen = _field(o, "novel_seen", ow)
        if not isinstance(seen, list) or any(
            not isinstance(t, list) or len(t) != 3 or not all(isinstance(x, int) and not isinstance(x, bool) for x in t)
            for t in seen
        ):
            raise ValueError(f"{ow}novel_seen: expected a list of [state, action, next state]")
        for key, value in {**vecs, **ints}.items():
            setattr(self, key, value)
        self._prev_leaned = prev
        self._history.clear()
        self._history.extend(past)
        self._sum_trailing_run()
        self._counts, self._known_llr, self.total, self._steps_selected = counts, known_llr, total, steps
        self._final = None if final is None else float(final)
        self._novel_seen = {(int(a), int(b), int(c)) for a, b, c in seen}


class PaperGateConfig(FitConfig):
    window: int = Field(10, ge=1, description="T: how many recent transitions the gate signal covers")
    lam: float = Field(1.0, gt=0, description="lambda: the scale of each transition's probability")
    keep_selection: bool = Field(True, description="a new trial starts with the last trial's module")
    state_changes: bool = Field(
        False,
        description="p_i^t is the probability of a change of state: a step whose state stays the same (a held "
        "action that changed nothing) is not a transition of its own, and a change from s to s' scores "
        "P_i(s' | s, a) / (1 - P_i(s | s, a)); False scores every step, self-loops too",
    )
    new_module_test: Literal["fit", "signal"] = Field(
        "fit",
        description="how 'all gating signals are small' is decided: 'signal' thresholds each module's windowed "
        "signal (every g_i < exp(lambda T signal_threshold)); 'fit' runs a CUSUM per module on the "
        "evidence that it is wrong for this trial (see TrialFit)",
    )
    signal_threshold: float = Field(0.05, gt=0, lt=1, description="'signal': mean p below which g_i is small")
    min_evidence: int = Field(5, ge=1, description="'signal': steps each module needs in the trial before all_bad")
    alarm_llr: float = Field(
        20.0, gt=0, description="'fit': log-likelihood ratio (wrong : right) over a trial at which a module is wrong"
    )


class PaperGate(Gate):
    """Section 3.3's gate. With ``lam`` and ``window`` it computes, for each module i,

    log g_i = lambda * sum_{t=-T+1..0} p_i^t

    and selects argmax_i g_i (ties to the current module).

    With ``state_changes``, the transitions of the window are changes of state: a held action
    repeats until the state changes (or a cap on the hold is reached, which gives a self-loop
    s -> s), and a self-loop says mostly how sharp a model's counts are, not which opponent acts:
    in the passing task three self-loops of the opening's stop give the module with the most
    visits a lead that outweighs the one transition that shows the blocker's side. So a step that
    leaves the state unchanged adds nothing to the window, and a change s -> s' scores the
    probability that, when the state changes, it changes to s':
    p_i^t = P_i(s' | s, a) / (1 - P_i(s | s, a)) (``GateInput.stay_prob``).

    Section 3.4 adds a module when "all gating signals g_i become small". Two tests:

    * ``signal``: every module's mean p over the steps in the window where it knows (s, a) is
      below ``signal_threshold`` (the literal reading). In an aliased state space a right model
      often gives its observed transitions only p ~ 0.3 and a wrong one not much less, so this
      tells them apart poorly.
    * ``fit`` (default): per module, :class:`TrialFit`'s log-likelihood ratio summed over the
      trial (the opponent keeps its policy within a trial); all gates are small when every mature
      module is :meth:`TrialFit.wrong` at ``alarm_llr``.
    """

    kind: ClassVar[str] = "paper"
    Config = PaperGateConfig

    def __init__(self, config: PaperGateConfig | None = None, *, seed: int = 0, **_: Any) -> None:
        super().__init__(config)
        self.n_modules = 0
        self._selected = 0
        self._window: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.config.window)
        self._fit = TrialFit(self.config)
        self._n_ev = np.zeros(0)
        self._alarmed = False

    def begin_trial(self) -> None:
        self._fit.end_trial(learn=not self._alarmed)
        self._window.clear()
        self._n_ev = np.zeros(self.n_modules)
        self._alarmed = False
        if not self.config.keep_selection:
            self._selected = 0

    def add_module(self) -> None:
        self.n_modules += 1
        self._window.clear()  # the new module has no history in the window
        self._fit.add_module()
        self._n_ev = np.append(self._n_ev, 0.0)

    def current(self) -> int:
        return self._selected

    def in_doubt(self) -> np.ndarray | None:
        return None if self._alarmed else self._fit.in_doubt()

    @staticmethod
    def _unchanged(observation: GateInput) -> bool:
        t = observation.transition
        return t is not None and t[2] == t[0] and not observation.terminal

    def step(self, observation: GateInput) -> GateDecision:
        c = self.config
        p = np.asarray(observation.prob, dtype=float)
        seen = np.asarray(observation.visits) >= c.min_visits
        if not c.state_changes or observation.stay_prob is None:
            self._window.append((p, seen))
        elif not self._unchanged(observation):
            stay = np.asarray(observation.stay_prob, dtype=float)
            self._window.append((np.clip(p / np.maximum(1.0 - stay, 1e-12), 0.0, 1.0), seen))
        probs = np.stack([w[0] for w in self._window]) if self._window else np.zeros((1, len(p)))
        log_g = c.lam * probs.sum(axis=0)  # g_i = prod_t exp(lambda p_i^t)
        if log_g[self._selected] < float(log_g.max()) - 1e-12:
            self._selected = int(np.argmax(log_g))
        self._fit.note_selected(self._selected)
        self._fit.llr(observation)
        if c.new_module_test == "fit":
            all_bad = bool(np.all(self._fit.mature()) and np.all(self._fit.wrong(c.alarm_llr)))
        else:
            evidence = np.stack([w[1] for w in self._window]) if self._window else np.zeros((1, len(p)), bool)
            n_ev = evidence.sum(axis=0)
            self._n_ev += seen
            mean_seen = np.where(n_ev > 0, (probs * evidence).sum(axis=0) / np.maximum(n_ev, 1), 1.0)
            all_bad = bool(
                np.all(self._fit.mature())
                and np.all(self._n_ev >= c.min_evidence)
                and np.all(mean_seen < c.signal_threshold)
            )
        self._alarmed |= all_bad
        return GateDecision(self._selected, all_bad, log_g)

    def state_dict(self) -> dict[str, Any]:
        return {"selected": self._selected, "n_modules": self.n_modules, "fit": self._fit.state_dict(),
                "alarmed": self._alarmed, "n_ev": self._n_ev.tolist(),
                "window": [[p.tolist(), seen.tolist()] for p, seen in self._window]}  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = _n_modules(state, "")
        selected = _index(state, "selected", "", n)
        alarmed = _flag(state, "alarmed", "")
        n_ev = _numbers(state, "n_ev", "", (n,))
        window = _field(state, "window", "")
        if not isinstance(window, list) or len(window) > self.config.window:
            raise ValueError(f"window: expected a list of at most {self.config.window} steps")
        steps = []
        for j, w in enumerate(window):
            cols = {"p": w[0], "seen": w[1]} if isinstance(w, list) and len(w) == 2 else {}
            steps.append((_numbers(cols, "p", f"window.{j}.", (n,)), _numbers(cols, "seen", f"window.{j}.", (n,), "bool")))
        fit = TrialFit(self.config)
        for _ in range(n):
            fit.add_module()
        fit.load_state_dict(_field(state, "fit", ""), n)
        self.n_modules, self._selected, self._fit, self._alarmed, self._n_ev = n, selected, fit, alarmed, n_ev
        self._window.clear()
        self._window.extend(steps)


def module_likelihood(
    prob: np.ndarray, visits: np.ndarray, novel_mass: np.ndarray, unknown_prob: float, backoff: float = 1.0
) -> np.ndarray:
    """Each module's likelihood of the observed transition, for comparing modules and "new".

    A module that never saw (s, a) -- or a fresh module -- gives the transition ``unknown_prob``
    (u): novelty of the state is evidence for no module. A module that knows the pair gives

        p~_i = (1 - m_i) prob_i + m_i u,     m_i = max(b / (visits_i + b), novel_mass_i),

    where m_i is the mass it leaves to what it has not seen there: its measured rate of surprises
    at known pairs (``novel_mass``), so that one surprise in an aliased state space costs a factor
    m_i, not a proof, while predicting a transition better than u counts for the module.
    """
    prob = np.asarray(prob, dtype=float)
    visits = np.asarray(visits, dtype=float)
    m = np.maximum(backoff / (visits + backoff), novel_mass)
    return np.where(visits > 0, (1 - m) * prob + m * unknown_prob, unknown_prob)


class BayesGateConfig(FitConfig):
    stay: float = Field(
        0.999, gt=0, lt=1, description="within a trial, P(the active module stays the same) per step"
    )
    new_prior: float = Field(
        1e-6, gt=0, lt=1, description="prior probability, at a trial's start, that no module fits this trial"
    )
    decide: float = Field(0.99, gt=0.5, lt=1, description="posterior of 'new' above which a module is added")
    unknown_prob: float = Field(
        0.005, gt=0, lt=1, description="likelihood of a transition from a pair a module never saw (see module_likelihood)"
    )
    backoff: float = Field(1.0, gt=0, description="pseudo-count b of what a module has not seen at a pair")
    persistence_rate: float = Field(
        0.1, gt=0, le=1, description="learning rate of P(a trial's module is the previous trial's)"
    )


class BayesGate(Gate):
    """A Bayesian filter over which module fits the current trial, with a "new" hypothesis.

    *Which module* (selection): a posterior over h = i, "module i is right for this trial". Each
    step multiplies it by module i's likelihood of the observed transition
    (:func:`module_likelihood`: a pair the module never saw is neutral, a surprise at a pair it
    knows costs it that pair's unseen mass):

        log P(h = i | data) = log prior_i + sum_t log p~_i(t).

    Within a trial the hypothesis is sticky (``stay``). At a trial's start the prior mixes the
    previous trial's module, weighted by the learned probability that the situation persists from
    one trial to the next, with the modules' shares of past trials (Dirichlet counts). The
    selected module is the most probable one; :meth:`weights` is the posterior.

    *A new module* (section 3.4): h = new, "no module fits this trial", against each h = i, with
    :class:`TrialFit`'s per-step log-likelihood ratio LLR_i (module i wrong : right):

        P(new | data) = new_prior / (new_prior + sum_i prior_i exp(-sum_t LLR_i(t))).

    A module is added when P(new) passes ``decide`` and every module is mature; as with the
    paper gate, the previous trial must have leaned the same way (:meth:`TrialFit.wrong`): a
    single odd trial is not a new situation.
    """

    kind: ClassVar[str] = "bayes"
    Config = BayesGateConfig

    def __init__(self, config: BayesGateConfig | None = None, *, seed: int = 0, **_: Any) -> None:
        super().__init__(config)
        self.n_modules = 0
        self._fit = TrialFit(self.config)
        self._log_post = np.zeros(0)  # per module
        self._log_prior = np.zeros(0)
        self._selected = 0
        self._alarmed = False
        self._last_winner: int | None = None
        self._persist = 0.5  # P(this trial's module is the previous trial's)
        self._stepped = False

    def _prior(self) -> np.ndarray:
        counts = np.array(self._fit.trials_selected, dtype=float)
        share = (counts + 1.0) / (counts.sum() + self.n_modules)
        if self._last_winner is not None and self._last_winner < self.n_modules:
            last = np.zeros(self.n_modules)
            last[self._last_winner] = 1.0
            share = self._persist * last + (1 - self._persist) * share
        return share

    def begin_trial(self) -> None:
        if self._stepped and self.n_modules:
            winner = int(np.argmax(self._log_post))
            if self._last_winner is not None:
                same = float(winner == self._last_winner)
                self._persist += self.config.persistence_rate * (same - self._persist)
            self._last_winner = winner
        self._stepped = False
        self._fit.end_trial(learn=not self._alarmed)
        self._alarmed = False
        self._log_prior = np.log(self._prior())
        self._log_post = self._log_prior.copy()
        if self.n_modules:
            self._selected = int(np.argmax(self._log_post))

    def add_module(self) -> None:
        self.n_modules += 1
        self._fit.add_module()
        if self.n_modules == 1:
            self._log_post = self._log_prior = np.zeros(1)
        else:  # the new module takes the belief that no module fitted
            self._log_post = np.append(self._log_post, self._log_post.max())
            self._log_prior = np.append(self._log_prior, self._log_prior.max())
        self._selected = self.n_modules - 1

    def current(self) -> int:
        return self._selected

    def in_doubt(self) -> np.ndarray | None:
        return None if self._alarmed else self._fit.in_doubt()

    def weights(self) -> np.ndarray | None:
        if self.n_modules == 0:
            return None
        w = np.exp(self._log_post - self._log_post.max())
        return w / w.sum()

    def p_new(self) -> float:
        """P(no module fits this trial | the trial so far)."""
        c = self.config
        odds = np.exp(np.clip(np.log(c.new_prior) - self._log_prior + self._fit.evidence(), -700, 700))
        return float(1.0 / (1.0 + np.sum(1.0 / odds)))

    def step(self, observation: GateInput) -> GateDecision:
        c = self.config
        self._stepped = True
        self._fit.note_selected(self._selected)
        self._fit.llr(observation)
        if observation.novelty is not None:
            unseen_mass = np.asarray(observation.novelty, dtype=float)
        else:
            unseen_mass = np.clip(np.array(self._fit.novelty), 0.02, 0.6)  # each module's rate where it is right
        p = module_likelihood(observation.prob, observation.visits, unseen_mass, c.unknown_prob, c.backoff)
        post = self.weights()
        k = len(post)
        moved = post * c.stay + (1 - c.stay) * (1 - post) / max(k - 1, 1)  # sticky hypothesis
        self._log_post = np.log(np.maximum(moved, 1e-300)) + np.log(p)
        self._log_post -= self._log_post.max()
        self._selected = int(np.argmax(self._log_post))
        all_bad = bool(self.p_new() > c.decide and np.all(self._fit.mature()) and np.all(self._fit.wrong(0.0)))
        self._alarmed |= all_bad
        return GateDecision(self._selected, all_bad, self.weights())

    def state_dict(self) -> dict[str, Any]:
        return {"selected": self._selected, "n_modules": self.n_modules, "fit": self._fit.state_dict(),
                "last_winner": self._last_winner, "persist": self._persist,
                # the trial that ended last, closed when the next one begins
                "stepped": self._stepped, "log_post": self._log_post.tolist(), "log_prior": self._log_prior.tolist(),
                "alarmed": self._alarmed}  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = _n_modules(state, "")
        selected = _index(state, "selected", "", n)
        last_winner = _index(state, "last_winner", "", n, none=True)
        persist = _numbers(state, "persist", "", ())
        if not 0 <= float(persist) <= 1:
            raise ValueError(f"persist: {float(persist)} is not a probability")
        log_post, log_prior = (_numbers(state, k, "", (n,)) for k in ("log_post", "log_prior"))
        stepped, alarmed = _flag(state, "stepped", ""), _flag(state, "alarmed", "")
        fit = TrialFit(self.config)
        for _ in range(n):
            fit.add_module()
        fit.load_state_dict(_field(state, "fit", ""), n)
        self.n_modules, self._fit, self._selected, self._last_winner = n, fit, selected, last_winner
        self._persist, self._log_post, self._log_prior = float(persist), log_post, log_prior
        self._stepped, self._alarmed = stepped, alarmed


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
        n = _n_modules(state, "")
        selected = _index(state, "selected", "", n)
        self._quality = _numbers(state, "quality", "", (n,))
        self.n_modules, self._selected = n, selected


class OracleGateConfig(ComponentConfig):
    before_first_action: bool = Field(
        True,
        description="true: the right module acts from a trial's first action on (the upper bound of any learner); "
        "false: it is chosen at the first observed transition, as a gate that reads transitions could at best, so "
        "the first action comes from the previous trial's module",
    )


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

    def observe_truth(self, opponent_policy: str | None) -> None:
        if self.config.before_first_action:
            self.select_for(opponent_policy)  # the right module from the trial's first action on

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
        n = _n_modules(state, "")
        selected = _index(state, "selected", "", n)
        assigned = _field(state, "assigned", "")
        if not isinstance(assigned, dict) or any(
            not isinstance(v, int) or isinstance(v, bool) or v < 0 for v in assigned.values()
        ) or sorted(assigned.values()) != list(range(len(assigned))):  # fmt: skip
            raise ValueError(f"assigned: {str(assigned)[:80]} does not number the policies seen 0, 1, ...")
        self.n_modules, self._selected = n, selected
        self._assigned = {str(k): int(v) for k, v in assigned.items()}


@hookimpl
def modlearn_register_components(registry: Any) -> None:
    registry.add(PaperGate)
    registry.add(BayesGate)
    registry.add(RLCDGate)
    registry.add(OracleGate)
