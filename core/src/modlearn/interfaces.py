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
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict

__all__ = [
    "StrictModel",
    "ComponentConfig",
    "Component",
    "Outcome",
    "Environment",
    "PlanningModel",
    "Transition",
    "Score",
    "transition_batch",
    "Predictor",
    "Planner",
    "GateInput",
    "GateDecision",
    "Gate",
    "renumber",
]


class StrictModel(BaseModel):
    """Base of every config model of modlearn and its plugins: unknown keys are rejected and a
    validated config is frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class ComponentConfig(StrictModel):
    """Base of every component's config model.

    Subclass it with the component's own fields. Unknown keys are rejected. The ``kind`` field is
    added by the registry when the component is registered, so a config model never declares it.
    """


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
    """How a trial ended, in any task; ``NONE`` while it runs. The environment names its own
    case (a pass intercepted, a ball out of bounds) in ``info["outcome_detail"]``."""

    NONE = 0
    SUCCESS = 1  #: the trial ended in the task's goal
    FAILURE = 2  #: the trial ended without it
    TIMEOUT = 3  #: the step limit was reached (a truncation, not a termination)

    @property
    def is_success(self) -> bool:
        return self is Outcome.SUCCESS


class Environment(Component, ABC):
    """An episodic task with discrete states and actions, Gymnasium-style.

    Context keywords at construction: none (seeding is done through :meth:`reset`).

    ``reset`` and ``step`` follow Gymnasium's API; the observation *is* the discrete state index
    in ``range(n_states)``. ``info`` is a fresh dict each call and always holds

    * ``"outcome"``: an :class:`Outcome` (``Outcome.NONE`` until the trial ends; ``TIMEOUT``
      with ``truncated``, ``SUCCESS`` or ``FAILURE`` with ``terminated``),
    * ``"opponent_policy"``: the name of the other agent's policy in this trial (ground truth,
      for metrics and the oracle baseline; a learner must not use it otherwise),

    and, optionally, ``"outcome_detail"``: a ``str``, the task's own name for how the trial ended
    (``"intercepted"``), which the metrics record (default: the outcome's name, ``"success"``).

    The learning schedule chooses the other agent's policy for the next trial through
    ``reset(options={"opponent_policy": name})``; names are listed in ``opponent_policies``.
    :attr:`state_shape` says how a state index is made of components (the predictors get it).
    """

    slot: ClassVar[str] = "environment"
    n_states: int
    n_actions: int
    opponent_policies: tuple[str, ...] = ()

    @classmethod
    def policies_for(cls, config: ComponentConfig) -> tuple[str, ...]:
        """The names ``opponent_policies`` will list once the environment is built from
        ``config``: what a schedule may name, checked when the config is read, before anything is
        built. Default: the class's ``opponent_policies``. An environment whose policies come
        from its config (named contexts) overrides it."""
        return tuple(cls.opponent_policies)

    @property
    def state_shape(self) -> tuple[int, ...]:
        """The sizes of the state's components, whose C-order ravel is the state index (their
        product is ``n_states``). Default ``(n_states,)``: one component."""
        return (int(self.n_states),)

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

    def record_frames(self, sink: Callable[[np.ndarray], None] | None) -> float | None:
        """Optional: pictures of every simulated frame (``modlearn replay`` records them). While
        ``sink`` is set, the environment passes it each frame it simulates as an RGB image
        (``H x W x 3`` ``uint8``, the same size all along): the first at :meth:`reset`, then each
        frame a :meth:`step` covers (a held action covers several), before the step returns.
        ``None`` stops it. Return the frames per second of simulated time, or ``None`` when the
        environment draws no pictures (the default)."""
        return None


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

    A model's arrays are never modified after a predictor returned it (a new model has new
    arrays; arrays may be shared between models): a planner may keep what it derived from a
    model's structure (``row_state``, ``row_action``, ``indptr``, ``next_state``, ``terminal``)
    for as long as the next model has the very same structure arrays.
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


class Transition(NamedTuple):
    """One observed step: from ``state`` the agent took ``action``, the world went to
    ``next_state`` with ``reward``; ``terminal`` if that ended the trial. What a module stores
    (``Module.pending``, held trials, checkpoints) and what a gate sees (:attr:`GateInput.transition`)."""

    state: int
    action: int
    next_state: int
    reward: float
    terminal: bool


class Score(NamedTuple):
    """One module's view of one :class:`Transition` (:meth:`Predictor.score`): what the gate gets
    per module in :class:`GateInput`."""

    prob: float  #: P(s', terminal, reward | s, a) (:meth:`Predictor.transition_prob`)
    visits: float  #: the evidence for (s, a) (:meth:`Predictor.visits`)
    novelty: float  #: the probability that (s, a)'s next successor is new (:meth:`Predictor.novelty`)
    stay_prob: float  #: P(s, not terminal | s, a): that the state stays the same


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
        # one pass per check: seen as unsigned, a negative int64 is above every range's end. The
        # largest value by argmax and the finite ones counted: on a trial's few transitions, a
        # reduction (max, all) costs several times more
        us, us2, ua = s.view(np.uint64), s2.view(np.uint64), a.view(np.uint64)
        if max(us[us.argmax()], us2[us2.argmax()]) >= n_states:
            raise ValueError(f"{owner}: a state is outside range({n_states})")
        if ua[ua.argmax()] >= n_actions:
            raise ValueError(f"{owner}: an action is outside range({n_actions})")
        if np.count_nonzero(np.isfinite(r)) < len(r):
            raise ValueError(f"{owner}: rewards must be finite")
    return s, a, s2, r, t


class Predictor(Component, ABC):
    """A forward model learned from experience (paper section 3.1).

    Context keywords at construction: ``n_states: int``, ``n_actions: int``, ``seed: int``,
    ``state_shape: tuple[int, ...]`` (the environment's :attr:`Environment.state_shape`).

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

    def score(self, t: Transition) -> Score:
        """Everything the gate needs from this model about one observed transition, in one call
        (the learner calls it once per module per step). Default: :meth:`transition_prob`,
        :meth:`visits`, :meth:`novelty` and the probability of no change, each on a batch of one;
        a model may answer them together."""
        s, a, s2 = np.array([t.state]), np.array([t.action]), np.array([t.next_state])
        prob = self.transition_prob(s, a, s2, np.array([bool(t.terminal)]), np.array([float(t.reward)]))
        stay = self.transition_prob(s, a, s, np.array([False]))
        return Score(float(prob[0]), float(self.visits(s, a)[0]), float(self.novelty(s, a)[0]), float(stay[0]))

    @abstractmethod
    def planning_model(self) -> PlanningModel:
        """Successor distributions and expected rewards of the known (s, a) pairs (eq. 1, 2)."""

    @property
    @abstractmethod
    def n_transitions(self) -> int:
        """How many transitions have been stored."""

    def experience(self) -> dict[str, np.ndarray] | None:
        """The stored transitions in arrival order, as columns ``s``, ``a``, ``s2``, ``r``,
        ``term`` (equal-length arrays); the caller does not modify them. What merging two modules
        compares and moves (:mod:`modlearn.merging`): another model given them by :meth:`update`
        becomes as if it had observed them. Default: ``None``, a model that keeps no transitions
        (it cannot be merged)."""
        return None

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

    @abstractmethod
    def reseed(self, seed: int) -> None:
        """Restart the generator behind exploration and tie-breaking from ``seed``. The learner
        calls it at each trial start so that a resumed run acts exactly like an uninterrupted one."""

    def begin_trial(self) -> None:
        """A trial starts (optional, default: nothing; the learner calls it for every module)."""

    def observe(self, transition: Transition) -> None:
        """A transition of the current trial that the module was selected for, while learning
        (optional, default: nothing; for planners that use a trial's own evidence)."""

    def behaviour_changed(self) -> None:
        """The agent acts otherwise from the next trial on (optional, default: nothing): what
        the planner gathered about the outcomes of its old way of acting, not about the world
        (``dp_robust``'s observed returns), no longer holds. The learner calls it for every
        module it has when the trials' opening starts (the module that makes ``opening.min_modules``
        is added), then re-plans them."""

    def state_dict(self) -> dict[str, np.ndarray] | None:
        """What the planner keeps between trials (what :meth:`plan` computed, what :meth:`observe`
        gathered) as named bool, integer or float arrays, copies, so that a loaded agent acts
        exactly as it did: the learner writes them into the module's planner file in checkpoints.
        Default ``None``: nothing to keep; the learner re-plans on load."""
        return None

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        """Restore what :meth:`state_dict` gave (the learner calls it on a freshly built planner,
        only with a state read back from a planner file); raise ``ValueError`` naming the problem
        (an array missing, or of the wrong shape, dtype or range). Default: a planner that keeps
        nothing accepts only an empty state."""
        if state:
            raise ValueError(f"arrays {sorted(state)}: this planner keeps no state (its state_dict() is None)")


class GateInput(NamedTuple):
    """What a gate sees at one step: the transition just observed and, per module i (float64
    arrays of length ``n_modules``), module i's view of it. Every field is always set. A named
    tuple (made at every step, as :class:`Transition` and :class:`Score`).

    * ``prob[i]``: P_i(s', terminal, reward | s, a) of the transition (:meth:`Predictor.transition_prob`);
    * ``visits[i]``: module i's evidence for (s, a) (0 = never seen, :meth:`Predictor.visits`);
    * ``novelty[i]``: the probability that (s, a)'s next successor is new to module i
      (:meth:`Predictor.novelty`);
    * ``stay_prob[i]``: P_i(s, not terminal | s, a), that the state stays the same (a held action
      that changes nothing), for gates that score changes of state.

    Ground truth (the other agent's policy) is not part of it: a gate that needs it (the oracle
    baseline) keeps what :meth:`Gate.observe_truth` gave it.
    """

    transition: Transition
    prob: np.ndarray
    visits: np.ndarray
    novelty: np.ndarray
    stay_prob: np.ndarray


class GateDecision(NamedTuple):
    """A gate's answer: the selected module, whether every module predicts badly (a new module
    should be added, section 3.4), and the per-module gating signals for logs (a named tuple:
    made at every step)."""

    selected: int
    all_bad: bool
    signal: np.ndarray


def renumber(module: int, index: int, into: int) -> int:
    """Where ``module`` is once module ``index`` was merged into ``into`` and removed (the
    modules after ``index`` move down by one)."""
    if module == index:
        module = into
    return module - 1 if module > index else module


class Gate(Component, ABC):
    """Module selection (paper section 3.3) and the "all modules predict badly" test (3.4).

    Context keywords at construction: ``seed: int``.

    The learner calls :meth:`begin_trial` when a trial starts, then :meth:`observe_truth`,
    :meth:`step` after each observed transition, and :meth:`add_module` after it appends a module
    (which gets index ``n_modules - 1``). Before the first transition of a trial, :meth:`current`
    says which module acts.

    The base keeps the bookkeeping every gate needs: ``n_modules`` (counted by :meth:`add_module`;
    an override calls ``super().add_module()``) and ``selected``, the module :meth:`current`
    returns. Only :meth:`step` is required.
    """

    slot: ClassVar[str] = "gate"
    n_modules: int = 0  #: how many modules there are (the base's :meth:`add_module` counts them)
    selected: int = 0  #: the module selected now (:meth:`current`)

    def begin_trial(self) -> None:
        """A new trial starts; the other agent may have changed its policy. Default: nothing."""

    def add_module(self) -> None:
        """A module was appended (index ``n_modules - 1``). Default: count it."""
        self.n_modules += 1

    @abstractmethod
    def step(self, observation: GateInput) -> GateDecision:
        """Take one transition's per-module view; return the decision (and set ``selected``)."""

    def current(self) -> int:
        """The module selected now."""
        return self.selected

    def remove_module(self, index: int, into: int) -> None:
        """Module ``index`` was merged into module ``into`` between trials (after the agent's
        end of a trial, before the next :meth:`begin_trial`) and removed: the modules after it
        are renumbered down by one. An override first calls ``super().remove_module(index, into)``
        (it checks the indices, updates ``n_modules`` and moves ``selected`` with its module,
        ``index``'s to ``into``; :func:`renumber`), then keeps its per-module state in step:
        ``into``'s takes ``index``'s in, ``index``'s goes. The base alone raises
        ``NotImplementedError``: a gate that does not override it cannot have its modules merged
        (``agent.merge`` refuses it)."""
        if type(self).remove_module is Gate.remove_module:
            raise NotImplementedError(f"gate {getattr(self, 'kind', type(self).__name__)!r} cannot merge modules")
        if not (0 <= into < self.n_modules and 0 <= index < self.n_modules and into != index):
            raise ValueError(f"remove_module: {index} into {into} are not two modules of {self.n_modules}")
        self.selected = renumber(self.selected, index, into)
        self.n_modules -= 1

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
        """Restore what :meth:`state_dict` gave; raise ``ValueError`` whose message starts with the
        bad field (``"selected: ..."``)."""
