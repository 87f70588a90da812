"""The component contracts of modlearn.

Four slots make a modular model-based learner (Takahashi, Edazawa, Asada):

* :class:`Environment` -- a discrete-state, discrete-action episodic task.
* :class:`Predictor` -- a forward model, estimated P(s'|s,a) (eq. 1) and R(s,a,s') (eq. 2).
* :class:`Planner` -- Q(s,a) from a predictor's model (eq. 3) and the policy it implies.
* :class:`Gate` -- picks the module that best predicted recent transitions (section 3.3) and
  says when every module predicts badly, so that a new module is added (section 3.4).

Every component is constructed by the core as ``cls(config, **context)``, where ``config`` is an
instance of the class's own ``Config`` pydantic model (see :class:`ComponentConfig`) and the context
keywords are documented per slot below. Implementations live in plugins; the core composes them.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict

__all__ = [
    "ComponentConfig",
    "Component",
    "Outcome",
    "Environment",
    "PlanningModel",
    "transition_batch",
    "Predictor",
    "Planner",
    "GateInput",
    "GateDecision",
    "Gate",
]


class ComponentConfig(BaseModel):
    """Base of every component's config model.

    Subclass it with the component's own fields. Unknown keys are rejected. The ``kind`` field is
    added by the registry when the component is registered, so a config model never declares it.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)


class Component:
    """Base of every registered component.

    ``slot`` and ``kind`` name where it plugs in (``predictor``/``counts``); ``Config`` is its
    config model. The registry reads these three class attributes.
    """

    slot: ClassVar[str]
    kind: ClassVar[str]
    Config: ClassVar[type[ComponentConfig]] = ComponentConfig

    def __init__(self, config: ComponentConfig | None = None, **context: Any) -> None:
        self.config = config if config is not None else type(self).Config()


class Outcome(enum.IntEnum):
    """How a trial ended (HFO-style codes). ``NONE`` while a trial is running."""

    NONE = 0
    SUCCESS_LEFT = 1  #: the ball reached the left teammate untouched by the opponent
    SUCCESS_RIGHT = 2  #: the ball reached the right teammate untouched by the opponent
    INTERCEPTED = 3  #: the opponent touched the ball
    OUT_OF_BOUNDS = 4  #: the ball hit a wall after a kick or left the field
    BALL_STOPPED = 5  #: the ball came to rest outside every reception zone
    TIMEOUT = 6  #: the step limit was reached (a truncation, not a termination)

    @property
    def is_success(self) -> bool:
        return self in (Outcome.SUCCESS_LEFT, Outcome.SUCCESS_RIGHT)


class Environment(Component, ABC):
    """An episodic task with discrete states and actions, Gymnasium-style.

    Context keywords at construction: none (seeding is done through :meth:`reset`).

    ``reset`` and ``step`` follow Gymnasium's API; the observation *is* the discrete state index
    in ``range(n_states)``. ``info`` is a fresh dict each call and always holds

    * ``"outcome"``: an :class:`Outcome` (``Outcome.NONE`` until the trial ends),
    * ``"opponent_policy"``: the name of the other agent's policy in this trial (ground truth,
      for metrics and the oracle baseline; a learner must not use it otherwise).

    The learning schedule chooses the other agent's policy for the next trial through
    ``reset(options={"opponent_policy": name})``; names are listed in ``opponent_policies``.
    """

    slot: ClassVar[str] = "environment"
    n_states: int
    n_actions: int
    opponent_policies: tuple[str, ...] = ()

    @abstractmethod
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[int, dict[str, Any]]:
        """Start a trial; return ``(state, info)``."""

    @abstractmethod
    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """Apply ``action``; return ``(state, reward, terminated, truncated, info)``."""

    def close(self) -> None:
        """Release resources."""


@dataclass(frozen=True)
class PlanningModel:
    """A sparse estimated MDP, the input of a planner (eq. 1 and 2 in array form).

    Rows are the (state, action) pairs the model knows (``row_state[k]``, ``row_action[k]``);
    row ``k`` owns the edges ``indptr[k]:indptr[k+1]``. Edge ``e`` goes to ``next_state[e]``
    with probability ``prob[e]`` and expected reward ``reward[e]``; if ``terminal[e]`` the trial
    ends there and the successor's value is 0. Each row's probabilities sum to 1. Pairs that are
    not rows are *unknown* to the model; the planner decides what they are worth.
    ``row_visits[k]``, when given, is the evidence behind row ``k`` (stored transitions), for
    planners whose exploration depends on how well a state is known.
    """

    n_states: int
    n_actions: int
    row_state: np.ndarray  # int64 (K,)
    row_action: np.ndarray  # int64 (K,)
    indptr: np.ndarray  # int64 (K+1,)
    next_state: np.ndarray  # int64 (E,)
    prob: np.ndarray  # float64 (E,)
    reward: np.ndarray  # float64 (E,)
    terminal: np.ndarray  # bool (E,)
    row_visits: np.ndarray | None = None  # float or int (K,), optional

    @property
    def n_rows(self) -> int:
        return int(self.row_state.shape[0])

    def validate(self) -> None:
        """Raise ``ValueError`` if the arrays are inconsistent."""
        k, e = self.n_rows, int(self.next_state.shape[0])
        if self.row_action.shape != (k,) or self.indptr.shape != (k + 1,):
            raise ValueError("PlanningModel: row arrays and indptr disagree in length")
        if int(self.indptr[0]) != 0 or int(self.indptr[-1]) != e or np.any(np.diff(self.indptr) < 1):
            raise ValueError("PlanningModel: indptr must start at 0, end at n_edges and give each row an edge")
        if self.row_visits is not None and self.row_visits.shape != (k,):
            raise ValueError(f"PlanningModel: row_visits has {self.row_visits.shape}, expected ({k},)")
        for name in ("prob", "reward", "terminal"):
            if getattr(self, name).shape != (e,):
                raise ValueError(f"PlanningModel: {name} has {getattr(self, name).shape}, expected ({e},)")
        if k and (self.row_state.min() < 0 or self.row_state.max() >= self.n_states):
            raise ValueError("PlanningModel: row_state out of range")
        if k and (self.row_action.min() < 0 or self.row_action.max() >= self.n_actions):
            raise ValueError("PlanningModel: row_action out of range")
        if e and (self.next_state.min() < 0 or self.next_state.max() >= self.n_states):
            raise ValueError("PlanningModel: next_state out of range")
        sums = np.add.reduceat(self.prob, self.indptr[:-1]) if k else np.zeros(0)
        if not np.allclose(sums, 1.0, atol=1e-6):
            raise ValueError("PlanningModel: a row's probabilities do not sum to 1")


def transition_batch(
    owner: str, n_states: int, n_actions: int, state: Any, action: Any, next_state: Any, reward: Any, terminal: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The arguments of :meth:`Predictor.update` as flat arrays (int64, int64, int64, float64,
    bool), checked: equal lengths, states and actions in range, finite rewards. ``owner`` names
    the caller in the ``ValueError``."""
    s = np.asarray(state, np.int64).ravel()
    a = np.asarray(action, np.int64).ravel()
    s2 = np.asarray(next_state, np.int64).ravel()
    r = np.asarray(reward, np.float64).ravel()
    t = np.asarray(terminal, bool).ravel()
    if not (len(a) == len(s2) == len(r) == len(t) == len(s)):
        raise ValueError(f"{owner}: state, action, next_state, reward, terminal differ in length")
    if len(s):
        if s.min() < 0 or s.max() >= n_states or s2.min() < 0 or s2.max() >= n_states:
            raise ValueError(f"{owner}: a state is outside range({n_states})")
        if a.min() < 0 or a.max() >= n_actions:
            raise ValueError(f"{owner}: an action is outside range({n_actions})")
        if not np.all(np.isfinite(r)):
            raise ValueError(f"{owner}: rewards must be finite")
    return s, a, s2, r, t


class Predictor(Component, ABC):
    """A forward model learned from experience (paper section 3.1).

    Context keywords at construction: ``n_states: int``, ``n_actions: int``, ``seed: int``.

    All methods are batched over 1-D integer arrays of equal length.
    """

    slot: ClassVar[str] = "predictor"

    @abstractmethod
    def update(
        self,
        state: np.ndarray,
        action: np.ndarray,
        next_state: np.ndarray,
        reward: np.ndarray,
        terminal: np.ndarray,
    ) -> None:
        """Store transitions; ``terminal[i]`` marks a transition that ended the trial."""

    @abstractmethod
    def prob(self, state: np.ndarray, action: np.ndarray, next_state: np.ndarray) -> np.ndarray:
        """P(s'|s,a) of each transition (eq. 1), prior included: every value is in (0, 1]."""

    @abstractmethod
    def visits(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """How much evidence the model has for each (s, a): the number of stored transitions
        (or an equivalent confidence count). 0 means "never seen": a low :meth:`prob` there is
        novelty of the state, not evidence that the model is wrong."""

    def transition_prob(
        self,
        state: np.ndarray,
        action: np.ndarray,
        next_state: np.ndarray,
        terminal: np.ndarray,
        reward: np.ndarray | None = None,
    ) -> np.ndarray:
        """P(s', terminal, reward | s, a): the probability of the observed transition together
        with whether it ended the trial and the reward it gave (a kick that used to reach a
        teammate and is now intercepted is a surprise even where the next state is the same).
        Default: :meth:`prob`, for a model that predicts successor states only. This is what the
        learner gives the gate."""
        return self.prob(state, action, next_state)

    def novelty(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """For each (s, a): the probability that its next successor is one the model has never
        seen there (1 where (s, a) was never seen). A surprise at a pair whose successors are
        well known is strong evidence that the model is wrong; at a noisy pair it is not.
        Default: 1 / (visits + 1); count models give Good-Turing's unseen mass."""
        return 1.0 / (np.asarray(self.visits(state, action), dtype=float) + 1.0)

    @abstractmethod
    def planning_model(self) -> PlanningModel:
        """Successor distributions and expected rewards of the known (s, a) pairs (eq. 1, 2)."""

    @property
    @abstractmethod
    def n_transitions(self) -> int:
        """How many transitions have been stored."""

    @abstractmethod
    def save(self, path: Path) -> None:
        """Write the model to ``path`` (one file, written atomically)."""

    @classmethod
    @abstractmethod
    def load(cls, path: Path) -> Predictor:
        """Read a model written by :meth:`save`; raise ``ValueError`` naming the file and the
        problem if it is truncated, foreign, or of another version."""


class Planner(Component, ABC):
    """Action values from a forward model (paper section 3.2, eq. 3) and the policy they give.

    Context keywords at construction: ``n_states: int``, ``n_actions: int``, ``seed: int``.
    """

    slot: ClassVar[str] = "planner"

    @abstractmethod
    def plan(self, model: PlanningModel) -> None:
        """(Re-)compute Q on ``model``; may warm-start from the previous solution."""

    @abstractmethod
    def q_values(self, state: int) -> np.ndarray:
        """Q(state, .) as a float array of length ``n_actions``."""

    @abstractmethod
    def act(self, state: int, *, explore: bool = True) -> int:
        """The action to take: greedy on Q (ties broken by the seeded generator), with the
        planner's exploration when ``explore``."""

    def reseed(self, seed: int) -> None:
        """Restart the generator behind exploration and tie-breaking from ``seed``. The learner
        calls it at each trial start so that a resumed run acts exactly like an uninterrupted
        one; a planner without it still works, but resumed runs then diverge."""
        raise NotImplementedError

    def save(self, path: Path) -> None:
        """Write the planner's state (values) to ``path``; optional, since it can re-plan."""
        raise NotImplementedError

    def load_state(self, path: Path) -> None:
        """Read what :meth:`save` wrote."""
        raise NotImplementedError


@dataclass(frozen=True)
class GateInput:
    """What a gate sees at one step, one entry per module.

    ``prob[i]`` is module i's P(s_t | s_{t-1}, a_{t-1}) of the transition just observed;
    ``visits[i]`` is module i's evidence for (s_{t-1}, a_{t-1}) (0 = never seen).
    ``opponent_policy`` is ground truth, present only so that the oracle baseline can exist;
    a learning gate must ignore it. ``transition`` is the observed (s, a, s'), for gates that
    treat a repeated transition differently from a new one. ``novelty[i]`` is module i's
    :meth:`Predictor.novelty` of (s_{t-1}, a_{t-1}), when the learner provides it; ``reward``
    and ``terminal`` are the transition's reward and whether it ended the trial. ``stay_prob[i]``
    is module i's probability that the state stays the same, P(s_{t-1}, not terminal |
    s_{t-1}, a_{t-1}) (a held action that changes nothing), for gates that score state changes.
    """

    prob: np.ndarray
    visits: np.ndarray
    opponent_policy: str | None = None
    transition: tuple[int, int, int] | None = None
    novelty: np.ndarray | None = None
    reward: float | None = None
    terminal: bool | None = None
    stay_prob: np.ndarray | None = None


@dataclass(frozen=True)
class GateDecision:
    """A gate's answer: the selected module, whether every module predicts badly (a new module
    should be added, section 3.4), and the per-module gating signals for logs."""

    selected: int
    all_bad: bool
    signal: np.ndarray


class Gate(Component, ABC):
    """Module selection (paper section 3.3) and the "all modules predict badly" test (3.4).

    Context keywords at construction: ``seed: int``.

    The learner calls :meth:`begin_trial` when a trial starts, :meth:`step` after each observed
    transition, and :meth:`add_module` after it appends a module (which gets index
    ``n_modules - 1``). Before the first transition of a trial, :meth:`current` says which module
    acts.
    """

    slot: ClassVar[str] = "gate"

    @abstractmethod
    def begin_trial(self) -> None:
        """A new trial starts; the other agent may have changed its policy."""

    @abstractmethod
    def add_module(self) -> None:
        """A module was appended."""

    @abstractmethod
    def step(self, observation: GateInput) -> GateDecision:
        """Take one transition's per-module probabilities; return the decision."""

    @abstractmethod
    def current(self) -> int:
        """The module selected now."""

    def weights(self) -> np.ndarray | None:
        """The gate's belief over the modules now (non-negative, summing to 1), for an agent
        that acts on a mixture of the modules' values; ``None`` (the default) if it has none."""
        return None

    def in_doubt(self) -> np.ndarray | None:
        """At a trial's end (before the next :meth:`begin_trial`): per module, whether the trial
        put it in doubt (its transitions looked like another situation's, but not yet enough to
        add a module). The agent then holds that trial's experience back from the module until
        the next trial decides. ``None`` (the default): never in doubt."""
        return None

    def observe_truth(self, opponent_policy: str | None) -> None:
        """Ground truth at a trial's start (the other agent's policy), called right after
        :meth:`begin_trial`. Only the oracle baseline uses it; a learning gate ignores it."""

    def state_dict(self) -> dict[str, Any]:
        """JSON-serialisable state for checkpoints."""
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` gave."""
