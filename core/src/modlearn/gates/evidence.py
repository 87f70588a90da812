"""The trial-fit evidence shared by the ``fit`` and ``bayes`` gates: per step and module, the
log-likelihood ratio "this module is wrong for the current situation" : "it is right"
(:class:`TrialFit`), and its settings (:class:`FitConfig`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import Field

from modlearn.gates.state import field, numbers
from modlearn.interfaces import ComponentConfig, GateInput, Transition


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
        # Per module, as lists (a gate reads and updates a few modules' numbers at every step,
        # which Python floats do faster than numpy calls):
        self._counts: list[list[float]] = []  # in this trial: steps, known, novel
        self._known_llr: list[float] = []  # in this trial: the new-successor part of the LLR
        self.total: list[float] = []  # the LLR summed over this trial so far
        self._prev_leaned: list[bool] = []  # the previous trial leaned wrong
        self._steps_selected: list[float] = []
        self._novel_seen: set[tuple[int, int, int]] = set()
        self.outcome_cusum: list[float] = []  # max(0, sum) of the outcome LLR over its past trials
        self._outcome_llr: list[float] = []  # this trial's outcome LLR
        self._memo: tuple | None = None  # the norms (coverage, novelty) and _terms() of them

    @property
    def n_modules(self) -> int:
        return len(self.coverage)

    def add_module(self) -> None:
        self.outcome.append(0.5)
        self.coverage.append(0.8)
        self.novelty.append(0.1)
        self.n_learned.append(0)
        self.trials_selected.append(0)
        self._counts.append([0.0, 0.0, 0.0])
        self._known_llr.append(0.0)
        self.total.append(0.0)
        self._prev_leaned.append(False)
        self._steps_selected.append(0.0)
        # a module was added: every module is young again. Each module's norms were learned from
        # the trials it was selected for; with one more module that choice, and the agent's way
        # of acting (the opening), change, so the old norms no longer say what "right" looks like
        self.trials_selected = [0] * self.n_modules
        self.n_learned = [0] * self.n_modules
        # the outcome runs that called for it are spent
        self.outcome_cusum = [0.0] * self.n_modules
        self._outcome_llr = [0.0] * self.n_modules

    def remove_module(self, index: int, into: int) -> None:
        """Module ``index`` was merged into ``into`` (between trials; :meth:`Gate.remove_module`):
        ``into``'s norms become the two modules' means weighted by the trials each learned from,
        the trials they were selected in and learned from add up, the open trial's counts and
        evidence add up, and ``index``'s entries go."""
        wa, wb = self.n_learned[into], self.n_learned[index]
        for norm in (self.coverage, self.novelty, self.outcome):
            if wa + wb:
                norm[into] = (wa * norm[into] + wb * norm[index]) / (wa + wb)
        for counts in (self.n_learned, self.trials_selected, self.total, self._known_llr, self._steps_selected,
                       self._outcome_llr, self.outcome_cusum):  # fmt: skip
            counts[into] += counts[index]
        self._counts[into] = [a + b for a, b in zip(self._counts[into], self._counts[index], strict=True)]
        self._prev_leaned[into] = self._prev_leaned[into] and self._prev_leaned[index]
        for per_module in (self.coverage, self.novelty, self.outcome, self.n_learned, self.trials_selected,
                           self.total, self._known_llr, self._steps_selected, self._outcome_llr, self.outcome_cusum,
                           self._counts, self._prev_leaned):  # fmt: skip
            del per_module[index]

    def evidence(self) -> np.ndarray:
        """Per module, the LLR (wrong : right) of this trial so far."""
        return np.array(self.total)

    def wrong(self, threshold: float) -> list[bool]:
        """Modules shown to be wrong: the accumulated LLR (:meth:`evidence`) passes ``threshold``,
        the trials before this one already leaned that way (a single odd trial is not a new
        situation), and this trial's known pairs alone agree (:meth:`condemned`); or, with
        ``outcome_alarm``, the outcome run passes it (:meth:`outcome_wrong`)."""
        fit = [e > threshold and prev and cond
               for e, prev, cond in zip(self.total, self._prev_leaned, self.condemned(), strict=True)]  # fmt: skip
        if self.c.outcome_alarm is None:  # outcome_wrong() is all False
            return fit
        return [f or o for f, o in zip(fit, self.outcome_wrong(), strict=True)]

    def outcome_wrong(self) -> list[bool]:
        """Mature modules whose outcome CUSUM, with this trial's end, passes ``outcome_alarm``
        (none while it is off)."""
        alarm = self.c.outcome_alarm
        if alarm is None:
            return [False] * self.n_modules
        return [cusum + end > alarm and m
                for cusum, end, m in zip(self.outcome_cusum, self._outcome_llr, self.mature(), strict=True)]  # fmt: skip

    def shown_wrong(self, threshold: float) -> list[bool]:
        """Modules this trial's own evidence has shown wrong: the LLR past ``threshold`` and the
        known pairs agreeing (:meth:`condemned`), in one pass over the modules."""
        mk = self.c.min_known
        return [e > threshold and n[1] >= mk and k > 0
                for e, n, k in zip(self.total, self._counts, self._known_llr, strict=True)]  # fmt: skip

    def all_wrong(self, threshold: float) -> bool:
        """``all(mature()) and all(wrong(threshold))`` (section 3.4's "all gating signals are
        small"), without building the lists: the gate asks it at every step."""
        c = self.c
        if self.trials_selected and min(self.trials_selected) < c.min_trials:  # a young module: not all mature
            return False
        mk, alarm = c.min_known, c.outcome_alarm
        for e, prev, n, k, cusum, end in zip(self.total, self._prev_leaned, self._counts, self._known_llr,
                                             self.outcome_cusum, self._outcome_llr, strict=True):  # fmt: skip
            # wrong(): the trial's fit (the LLR, the trial before leaning wrong, condemned()) or the
            # outcome run (outcome_wrong(); every module is mature here)
            fit_wrong = e > threshold and prev and n[1] >= mk and k > 0
            if not fit_wrong and not (alarm is not None and cusum + end > alarm):
                return False
        return True

    def condemned(self) -> list[bool]:
        """Modules for which the known pairs of this trial themselves say "wrong" (see class doc)."""
        return [n[1] >= self.c.min_known and k > 0 for n, k in zip(self._counts, self._known_llr, strict=True)]

    def mature(self) -> list[bool]:
        return [n >= self.c.min_trials for n in self.trials_selected]

    def in_doubt(self) -> np.ndarray:
        """Per module, before :meth:`end_trial`: this trial leaned wrong (what the alarm asks of
        the trial before it)."""
        return np.array([e > 0 and m for e, m in zip(self.total, self.mature(), strict=True)], bool)

    def end_trial(self, learn: bool) -> None:
        """Close the trial: the module selected most in it learns its baseline from it (if
        ``learn``, i.e. nobody found that every module was wrong, and the trial looked right)."""
        if self.n_modules and any(self._steps_selected):
            i = self._most_selected()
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
        self._prev_leaned = self.in_doubt().tolist()
        n = self.n_modules
        self._counts = [[0.0, 0.0, 0.0] for _ in range(n)]
        self._known_llr = [0.0] * n
        self.total = [0.0] * n
        self._steps_selected = [0.0] * n
        self._novel_seen.clear()
        self._final = None
        self._outcome_llr = [0.0] * n

    def note_selected(self, i: int) -> None:
        self._steps_selected[i] += 1

    def _most_selected(self) -> int:
        """The module selected most in this trial (the first of equals)."""
        return self._steps_selected.index(max(self._steps_selected))

    def _terms(self) -> list[tuple]:
        """Per module, the terms of its LLR that depend only on its norms (coverage, novelty),
        which change between trials: (cov, cov_w, the LLR of an unknown pair, its clipped
        novelty, the LLR terms of a known pair at that novelty (:meth:`_known_terms`)). Kept
        while the norms are the same numbers."""
        key = (self.coverage, self.novelty)
        if self._memo is not None and self._memo[0] == key:
            return self._memo[1]
        terms = []
        for coverage, novelty in zip(self.coverage, self.novelty, strict=True):
            cov = min(max(coverage, 0.05), 0.98)
            cov_w = cov * (1 - self.c.coverage_drop)
            base = min(max(novelty, 0.02), 0.6)
            terms.append((cov, cov_w, math.log((1 - cov_w) / (1 - cov)), base, self._known_terms(cov, cov_w, base)))
        self._memo = ((list(self.coverage), list(self.novelty)), terms)
        return terms

    def _known_terms(self, cov: float, cov_w: float, nov: float) -> tuple[float, float, float, float]:
        """A known pair's LLR at surprise rate ``nov``: a new outcome (the step's LLR, its
        known-pair part), a usual one (the same two)."""
        nov_w = min(nov + self.c.novelty_rise, 0.95)
        return (math.log(cov_w * nov_w / (cov * nov)), math.log(nov_w / nov),
                math.log(cov_w * (1 - nov_w) / (cov * (1 - nov))), math.log((1 - nov_w) / (1 - nov)))  # fmt: skip

    def llr(self, observation: GateInput) -> np.ndarray:
        """This step's LLR per module (added to :meth:`evidence`)."""
        return np.array(self.step_llr(observation.transition, np.asarray(observation.prob, dtype=float).tolist(),
                                      np.asarray(observation.visits, dtype=float).tolist(),
                                      np.asarray(observation.novelty, dtype=float).tolist()))  # fmt: skip

    def step_llr(self, tr: Transition, probs: list[float], visits: list[float], unseen: list[float]) -> list[float]:
        """:meth:`llr` of the :class:`GateInput`'s transition and, as lists, its ``prob``,
        ``visits`` and ``novelty``. Scalar arithmetic module by module: the modules are few and a
        step is one observation, so numpy's per-call cost would outweigh its work."""
        c = self.c
        mv = c.min_visits
        recounted = None  # the same new transition again: no new evidence from the modules it surprises
        out = []
        counts, known_llr = self._counts, self._known_llr
        for i, (p, v, mass, terms) in enumerate(zip(probs, visits, unseen, self._terms(), strict=True)):
            n = counts[i]
            if v < mv:  # an unknown pair
                n[0] += 1
                out.append(terms[2])
                continue
            # a known pair's outcome is new when the module expects fewer than half an occurrence of it
            is_novel = p * (v + 1) < 0.5
            if is_novel:
                if recounted is None:  # the first module it surprises looks the transition up
                    t = (int(tr.state), int(tr.action), int(tr.next_state))
                    recounted = t in self._novel_seen
                    self._novel_seen.add(t)
                if recounted:
                    out.append(0.0)
                    continue
            n[0] += 1
            n[1] += 1
            cov, cov_w, _unknown, base, known = terms
            # the module's measured rate of surprises where it is right, or the pair's own unseen
            # mass (Predictor.novelty) if higher
            nov = mass if mass > base else base  # min(max(max(base, mass), 0.02), 0.6), as comparisons
            nov = 0.02 if nov < 0.02 else 0.6 if nov > 0.6 else nov
            if nov != base:
                known = self._known_terms(cov, cov_w, nov)
            if is_novel:
                n[2] += 1
                out.append(known[0])
                known_llr[i] += known[1]
            else:
                out.append(known[2])
                known_llr[i] += known[3]
        if tr.terminal and any(self._steps_selected):
            # how the trial ended, for the module that acted most in it: a module whose trials
            # usually end well and now end badly is evidence that the situation changed
            self._final = r = min(max(float(tr.reward), 0.0), 1.0)
            i = self._most_selected()
            rho = min(max(self.outcome[i], 0.02), 0.98)
            rho_w = rho * (1 - c.outcome_drop)
            end = r * math.log(rho_w / rho) + (1 - r) * math.log((1 - rho_w) / (1 - rho))
            out[i] += end
            self._outcome_llr[i] = end
        total = self.total = list(self.total)
        for i, x in enumerate(out):
            total[i] += x
        return out

    def state_dict(self) -> dict[str, Any]:
        """The evidence's state; with ``outcome_alarm`` also the outcome run (``outcome_cusum``, and
        the open trial's ``outcome_llr``), which is absent while it is off."""
        state = {"coverage": self.coverage, "novelty": self.novelty, "outcome": self.outcome, "n_learned": self.n_learned,
                "trials_selected": self.trials_selected,
                "prev_leaned": list(self._prev_leaned),
                # the trial that ended last: it is closed (end_trial) when the next one begins
                "open_trial": {"counts": [list(n) for n in self._counts], "known_llr": list(self._known_llr),
                               "total": list(self.total), "steps_selected": list(self._steps_selected),
                               "final": self._final, "novel_seen": sorted(list(t) for t in self._novel_seen)}}  # fmt: skip
        if self.c.outcome_alarm is not None:
            state["outcome_cusum"] = list(self.outcome_cusum)
            state["open_trial"]["outcome_llr"] = list(self._outcome_llr)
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
        self._prev_leaned = prev.tolist()
        self._counts, self._known_llr = counts.tolist(), known_llr.tolist()
        self.total, self._steps_selected = total.tolist(), steps.tolist()
        self._final = None if final is None else float(final)
        self._novel_seen = {(int(a), int(b), int(c)) for a, b, c in seen}
        self.outcome_cusum, self._outcome_llr = cusum.tolist(), outcome_llr.tolist()
