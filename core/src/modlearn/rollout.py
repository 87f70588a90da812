"""One trial of an agent: begin the trial, act, step, observe until it ends. Training and
evaluation (:mod:`modlearn.training`) step an :class:`~modlearn.interfaces.Environment`, the
deploy loop (:mod:`modlearn.deploy`) a robot presented as one (:class:`modlearn.deploy.RobotStepper`)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

from modlearn.interfaces import Outcome

if TYPE_CHECKING:
    from modlearn.learner import ModularAgent, StepResult


class Stepper(Protocol):
    """What :func:`rollout` steps: ``reset`` and ``step`` as an
    :class:`~modlearn.interfaces.Environment` has them (``info["outcome"]`` an :class:`Outcome`,
    ``info["outcome_detail"]`` an optional ``str``)."""

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        ...

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        ...


class Episode(NamedTuple):
    """What one :func:`rollout` gave."""

    outcome: Outcome
    detail: str  #: the environment's ``info["outcome_detail"]``, else the outcome's name in lower case
    reward: float  #: the sum of the step rewards
    steps: int
    selected: list[int]  #: the module selected at each step
    added_at: list[int]  #: the steps (1-based) at which a module was added
    simulation_s: float  #: seconds spent in the environment (``env.reset`` and ``env.step``)
    gating_s: float  #: seconds spent in ``agent.observe`` (scoring, gate, storing)
    signals: list[Any]  #: the gate's signal at each step (:attr:`~modlearn.learner.StepResult.signal`)


class Step(NamedTuple):
    """One step of a :func:`rollout`, as its ``on_step`` gets it (after the agent observed it)."""

    action: int
    result: StepResult  #: what the agent's observe gave (the module selected next, the gate's signal)
    info: dict[str, Any]  #: the environment's
    ended: bool  #: the trial ended with this step


def rollout(
    env: Stepper, agent: ModularAgent, trial: int, opponent: str | None, reset_seed: int, *,
    explore: bool = True, max_steps: int | None = None, on_step: Callable[[Step], None] | None = None,
) -> Episode:  # fmt: skip
    """One trial of ``agent`` in ``env``: reset with the opponent, then act, step and observe
    until the trial ends (or ``max_steps``, a truncation). The caller ends the trial
    (:meth:`ModularAgent.end_trial`) if the agent learns. An exception from ``env.step`` ends
    it at once, unobserved. ``on_step`` is called with each :class:`Step` (not timed: its
    seconds are in neither ``simulation_s`` nor ``gating_s``)."""
    t0 = time.perf_counter()
    state, info = env.reset(seed=reset_seed, options={"opponent_policy": opponent})
    sim_time = time.perf_counter() - t0
    agent.begin_trial(trial, opponent)
    selected: list[int] = []
    signals: list[Any] = []
    added: list[int] = []
    total_reward, steps, gate_time = 0.0, 0, 0.0
    while True:
        action = agent.act(state, explore=explore)
        ts = time.perf_counter()
        nxt, reward, terminated, truncated, info = env.step(action)
        tg = time.perf_counter()
        sim_time += tg - ts
        steps += 1
        if max_steps is not None and steps >= max_steps and not terminated:
            truncated = True
        res = agent.observe(state, action, nxt, reward, terminated)
        gate_time += time.perf_counter() - tg
        if res.added_module:
            added.append(steps)
        selected.append(res.selected)
        signals.append(res.signal)
        total_reward += float(reward)
        state = nxt
        if on_step is not None:
            on_step(Step(action, res, info, terminated or truncated))
        if terminated or truncated:
            outcome = reported = Outcome(info["outcome"])
            if not terminated and reported is Outcome.NONE:  # cut short by max_steps
                outcome = Outcome.TIMEOUT
            detail = info.get("outcome_detail") if outcome is reported else None
            return Episode(outcome, str(detail or outcome.name.lower()), total_reward, steps, selected, added,
                           sim_time, gate_time, signals)  # fmt: skip
