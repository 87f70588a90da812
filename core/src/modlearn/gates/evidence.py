"""The trial-fit evidence shared by the ``fit`` and ``bayes`` gates: per step and module, the
log-likelihood ratio "this module is wrong for the current situation" : "it is right"
(:class:`TrialFit`), and its settings (:class:`FitConfig`)."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import Field

from modlearn.gates.state import field, numbers
from modlearn.interfaces import ComponentConfig, GateInput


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
    min_trials: int = Field(
        50,
        ge=0,
        description="a module is judged only after it was the selected one in this many trials: a young "
        "model has too few experiences to evaluate its fitness (paper, section 4.2)",
    )
    outcome_alarm: float | None = Field(
        None,
        gt=0,
        description="None: off. Else a CUSUM (Page 1954) per module over its trials' ends (the outcome evidence "
        "of the module that acted most, rho against rho (1 - outcome_drop)); a mature module whose sum passes "
        "this is wrong too: a run of failed trials where it used to succeed, however short the trials",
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
    at least ``min_known`` pairs in the trial and that, on those, the new-outcome evidence alone
    already points to "wrong".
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
        self._prev_leaned = np.zeros(0, bool)  # per module: the previous trial leaned wrong
        self._steps_selected = np.zeros(0)
        self._novel_seen: set[tuple[int, int, int]] = set()
        self.outcome_cusum = np.zeros(0)  # per module: max(0, sum) of the outcome LLR over its past trials
        self._outcome_llr = np.zeros(0)  # per module: this trial's outcome LLR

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
        self._prev_leaned = np.append(self._prev_leaned, False)
        self._steps_selected = np.append(self._steps_selected, 0)
        # a module was added: every module is young again. Each module's norms were learned from
        # the trials it was selected for; with one more module that choice, and the agent's way
        # of acting (the opening), change, so the old norms no longer say what "right" looks like
        self.trials_selected = [0] * self.n_modules
        self.n_learned = [0] * self.n_modules
        # the outcome runs that called for it are spent
        self.outcome_cusum = np.zeros(self.n_modules)
        self._outcome_llr = np.zeros(self.n_modules)

    def evidence(self) -> np.ndarray:
        """Per module, the LLR (wrong : right) of this trial so far."""
        return self.total

    def wrong(self, threshold: float) -> np.ndarray:
        """Modules shown to be wrong: the accumulated LLR (:meth:`evidence`) passes ``threshold``,
        the trials before this one already leaned that way (a single odd trial is not a new
        situation), and this trial's known pairs alone agree (:meth:`condemned`); or, with
        ``outcome_alarm``, the outcome run passes it (:meth:`outcome_wrong`)."""
        fit = (self.evidence() > threshold) & self._prev_leaned & self.condemned()
        return fit | self.outcome_wrong()

    def outcome_wrong(self) -> np.ndarray:
        """Mature modules whose outcome CUSUM, with this trial's end, passes ``outcome_alarm``
        (none while it is off)."""
        if self.c.outcome_alarm is None:
            return np.zeros(self.n_modules, bool)
        return (self.outcome_cusum + self._outcome_llr > self.c.outcome_alarm) & self.mature()

    def condemned(self) -> np.ndarray:
        """Modules for which the known pairs of this trial themselves say "wrong" (see class doc)."""
        return (self._counts[:, 1] >= self.c.min_known) & (self._known_llr > 0)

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
            if self.c.outcome_alarm is not None and self.mature()[i]:
                # CUSUM of the trials' ends; while a run of bad ends lasts, they do not become the norm
                self.outcome_cusum[i] = max(0.0, self.outcome_cusum[i] + self._outcome_llr[i])
                looked_right &= self.outcome_cusum[i] <= 0.0
            if learn and looked_right and steps >= 5:
                self.n_learned[i] += 1
                rate = max(self.c.baseline_rate, 1.0 / self.n_learned[i])  # running mean, then EMA
                self.coverage[i] += rate * (known / steps - self.coverage[i])
                if self._final is not None:
                    self.outcome[i] += rate * (self._final - self.outcome[i])
                if known >= 5:
                    self.novelty[i] += rate * (novel / known - self.novelty[i])
        self._prev_leaned = self.in_doubt()
        self._counts[:] = 0
        self._known_llr[:] = 0
        self.total[:] = 0
        self._steps_selected[:] = 0
        self._novel_seen.clear()
        self._final = None
        self._outcome_llr[:] = 0

    def note_selected(self, i: int) -> None:
        self._steps_selected[i] += 1

    def llr(self, observation: GateInput) -> np.ndarray:
        c = self.c
        p = np.asarray(observation.prob, dtype=float)
        visits = np.asarray(observation.visits, dtype=float)
        known = visits >= c.min_visits
        novel = known & (p * (visits + 1) < 0.5)
        counted = np.ones(len(p), bool)
        tr = observation.transition
        t = (int(tr.state), int(tr.action), int(tr.next_state))
        if novel.any():
            if t in self._novel_seen:
                counted = ~novel  # the same new transition again: no new evidence
            self._novel_seen.add(t)
        cov = np.clip(np.array(self.coverage), 0.05, 0.98)
        nov = np.clip(np.array(self.novelty), 0.02, 0.6)  # the module's measured rate of surprises where it is right
        # ... or the pair's own unseen mass (Predictor.novelty), if higher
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
        if tr.terminal and self._steps_selected.any():
            # how the trial ended, for the module that acted most in it: a module whose trials
            # usually end well and now end badly is evidence that the situation changed
            self._final = float(np.clip(tr.reward, 0.0, 1.0))
            i = int(np.argmax(self._steps_selected))
            rho = float(np.clip(self.outcome[i], 0.02, 0.98))
            rho_w = rho * (1 - c.outcome_drop)
            r = self._final
            end = r * np.log(rho_w / rho) + (1 - r) * np.log((1 - rho_w) / (1 - rho))
            out[i] += end
            self._outcome_llr[i] = end
        self.total += out
        self._counts += np.stack([counted, counted & known, counted & novel], axis=1)
        return out

    def state_dict(self) -> dict[str, Any]:
        """The evidence's state; with ``outcome_alarm`` also the outcome run (``outcome_cusum``, and
        the open trial's ``outcome_llr``), which is absent while it is off."""
        state = {"coverage": self.coverage, "novelty": self.novelty, "outcome": self.outcome, "n_learned": self.n_learned,
                "trials_selected": self.trials_selected,
                "prev_leaned": self._prev_leaned.tolist(),
                # the trial that ended last: it is closed (end_trial) when the next one begins
                "open_trial": {"counts": self._counts.tolist(), "known_llr": self._known_llr.tolist(),
                               "total": self.total.tolist(), "steps_selected": self._steps_selected.tolist(),
                               "final": self._final, "novel_seen": sorted(list(t) for t in self._novel_seen)}}  # fmt: skip
        if self.c.outcome_alarm is not None:
            state["outcome_cusum"] = self.outcome_cusum.tolist()
            state["open_trial"]["outcome_llr"] = self._outcome_llr.tolist()
        return state

    def load_state_dict(self, state: dict[str, Any], n_modules: int, where: str = "fit.") -> None:
        """Restore :meth:`state_dict` for ``n_modules`` modules; a missing or ill-shaped field
        raises ``ValueError`` naming it (``where`` + key), before anything is changed."""
        n = n_modules
        vecs = {k: numbers(state, k, where, (n,)).tolist() for k in ("coverage", "novelty", "outcome")}
        ints = {k: numbers(state, k, where, (n,), "int").tolist() for k in ("n_learned", "trials_selected")}
        prev = numbers(state, "prev_leaned", where, (n,), "bool")
        o = field(state, "open_trial", where)
        ow = f"{where}open_trial."
        counts = numbers(o, "counts", ow, (n, 3))
        known_llr, total, steps = (numbers(o, k, ow, (n,)) for k in ("known_llr", "total", "steps_selected"))
        final = field(o, "final", ow)
        if final is not None and (not isinstance(final, int | float) or isinstance(final, bool)):
            raise ValueError(f"{ow}final: {final!r} is not a number")
        seen = field(o, "novel_seen", ow)
        if not isinstance(seen, list) or any(
            not isinstance(t, list) or len(t) != 3 or not all(isinstance(x, int) and not isinstance(x, bool) for x in t)
            for t in seen
        ):
            raise ValueError(f"{ow}novel_seen: expected a list of [state, action, next state]")
        cusum, outcome_llr = np.zeros(n), np.zeros(n)
        if self.c.outcome_alarm is not None:
            cusum, outcome_llr = numbers(state, "outcome_cusum", where, (n,)), numbers(o, "outcome_llr", ow, (n,))
        for key, value in {**vecs, **ints}.items():
            setattr(self, key, value)
        self._prev_leaned = prev
        self._counts, self._known_llr, self.total, self._steps_selected = counts, known_llr, total, steps
        self._final = None if final is None else float(final)
        self._novel_seen = {(int(a), int(b), int(c)) for a, b, c in seen}
        self.outcome_cusum, self._outcome_llr = cusum, outcome_llr
