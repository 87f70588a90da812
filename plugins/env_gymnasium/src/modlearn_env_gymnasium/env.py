"""Environment kind ``gymnasium``: any registered gymnasium environment with Discrete observation
and action spaces as a :class:`modlearn.Environment`, in named contexts.

A context is a set of ``gymnasium.make()`` keywords and wrappers (a FrozenLake map, a slippery
floor). The schedule picks the context of each trial as it picks an opponent elsewhere:
``reset(options={"opponent_policy": name})`` names it, ``opponent_policies`` lists them and
``info["opponent_policy"]`` reports it (ground truth, for the metrics and the oracle gate). One
gymnasium environment is made per context when the component is built, so switching costs nothing.

States and actions are the Discrete spaces' elements shifted to start at 0 (``Discrete(n, start)``).
Pictures for ``modlearn replay`` (:meth:`GymnasiumEnv.record_frames`) are the environment's own
``render_mode="rgb_array"`` images, from a second environment per context made when recording
starts (FrozenLake's need pygame: the plugin's ``video`` extra).
How a trial ends (:class:`modlearn.Outcome`): gymnasium's ``terminated`` with a last reward of at
least ``success_reward`` is ``SUCCESS`` (FrozenLake's goal gives 1), any other termination
``FAILURE`` (a hole), a truncation without termination ``TIMEOUT`` (the step limit).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from modlearn import Environment, Outcome

from modlearn_env_gymnasium.config import GymnasiumEnvConfig, import_object


def _discrete(space: Any, what: str, where: str) -> tuple[int, int]:
    """(n, start) of a Discrete space, else a ``ValueError`` naming the context."""
    import gymnasium

    if not isinstance(space, gymnasium.spaces.Discrete):
        shown = str(space) if len(str(space)) <= 80 else f"{type(space).__name__} of shape {space.shape}"
        raise ValueError(f"{where}: its {what} space is {shown}, not Discrete: the gymnasium kind takes Discrete "
                         "observations and actions only (a wrapper in the context's wrappers can discretize)")  # fmt: skip
    return int(space.n), int(space.start)


class GymnasiumEnv(Environment):
    """A gymnasium environment per context (see the module's doc)."""

    kind: ClassVar[str] = "gymnasium"
    Config = GymnasiumEnvConfig

    @classmethod
    def policies_for(cls, config: GymnasiumEnvConfig) -> tuple[str, ...]:  # type: ignore[override]
        """The contexts' names (what the schedule's ``opponent`` may name), from the config."""
        return config.opponent_policies

    def __init__(self, config: GymnasiumEnvConfig | None = None, **context: Any) -> None:
        if config is None:
            raise ValueError("environment kind 'gymnasium' needs a config: at least its 'id'")
        super().__init__(config)
        self.opponent_policies = config.opponent_policies
        self._envs: dict[str, Any] = {}
        self._drawing: dict[str, Any] = {}  # per context, the same environment made with render_mode="rgb_array"
        self._sink: Callable[[np.ndarray], None] | None = None
        try:
            for name in self.opponent_policies:
                self._envs[name] = self._make(name)
            spaces = {name: (_discrete(env.observation_space, "observation", self._where(name)),
                             _discrete(env.action_space, "action", self._where(name)))
                      for name, env in self._envs.items()}  # fmt: skip
        except ValueError:
            self.close()
            raise
        first = self.opponent_policies[0]
        for name, sizes in spaces.items():
            if sizes != spaces[first]:
                self.close()
                raise ValueError(f"{self._where(name)}: {sizes[0][0]} states and {sizes[1][0]} actions, but context "
                                 f"'{first}' has {spaces[first][0][0]} and {spaces[first][1][0]}: every context needs "
                                 "spaces of the same sizes")  # fmt: skip
        (self.n_states, self._obs_start), (self.n_actions, self._act_start) = spaces[first]
        shape = config.state_shape
        if shape is not None and math.prod(shape) != self.n_states:
            self.close()
            raise ValueError(f"environment.state_shape: {list(shape)} has {math.prod(shape)} cells, but "
                             f"{config.id} has {self.n_states} states")  # fmt: skip
        self._state_shape = shape or (self.n_states,)
        self._context = first
        self._env = self._envs[first]

    @property
    def state_shape(self) -> tuple[int, ...]:
        return self._state_shape

    def _where(self, name: str) -> str:
        return f"environment.contexts.{name} ({self.config.id})"

    def _make(self, name: str, render_mode: str | None = None) -> Any:
        import gymnasium

        c = self.config
        ctx = c.context(name)
        kwargs = {**c.kwargs, **ctx.kwargs}
        if c.max_episode_steps is not None:
            kwargs["max_episode_steps"] = c.max_episode_steps
        if render_mode is not None:
            kwargs["render_mode"] = render_mode
        try:
            env = gymnasium.make(c.id, **kwargs)
        except Exception as exc:  # noqa: BLE001 -- the env's own check of its keywords: any exception
            raise ValueError(f"{self._where(name)}: gymnasium.make with {kwargs} failed: {type(exc).__name__}: {exc}") from None
        shared = len(c.wrappers)
        for i, wrapper in enumerate([*c.wrappers, *ctx.wrappers]):
            where = f"environment.wrappers.{i}" if i < shared else f"{self._where(name)}.wrappers.{i - shared}"
            try:
                env = import_object(wrapper.path)(env, **wrapper.kwargs)
            except Exception as exc:  # noqa: BLE001 -- a third-party wrapper's own check: any exception
                env.close()
                raise ValueError(f"{where}: {wrapper.path} failed: {type(exc).__name__}: {exc}") from None
        return env

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        name = (options or {}).get("opponent_policy") or self._context
        if name not in self._envs:
            raise ValueError(f"unknown context {name!r} (the opponent_policy of reset); the contexts: "
                             f"{', '.join(self.opponent_policies)}")  # fmt: skip
        self._context, self._env = name, (self._drawing if self._sink is not None else self._envs)[name]
        obs, _ = self._env.reset(seed=seed)
        self._draw()
        return int(obs) - self._obs_start, {"outcome": Outcome.NONE, "opponent_policy": name}

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, _ = self._env.step(int(action) + self._act_start)
        self._draw()
        reward = float(reward)
        if terminated:
            outcome = Outcome.SUCCESS if reward >= self.config.success_reward else Outcome.FAILURE
        else:
            outcome = Outcome.TIMEOUT if truncated else Outcome.NONE
        return int(obs) - self._obs_start, reward, bool(terminated), bool(truncated), {
            "outcome": outcome, "opponent_policy": self._context}  # fmt: skip

    def record_frames(self, sink: Callable[[np.ndarray], None] | None) -> float | None:
        """Pass ``sink`` the environment's ``rgb_array`` picture after the next :meth:`reset` and
        after each :meth:`step` (one frame per step), at its ``metadata["render_fps"]`` (4 if it
        gives none); ``None`` stops (the drawing environments are closed by :meth:`close`). The pictures come from a second environment per context, made
        with ``render_mode="rgb_array"`` here, which a trial starts on from its next :meth:`reset`:
        with the same seed it gives the same states, rewards and infos. Returns ``None`` (no
        pictures) when the environment has no ``rgb_array`` mode; a context whose drawing
        environment cannot be made raises ``ValueError`` naming it."""
        if sink is None:
            self._sink = None  # a trial under way goes on, undrawn; the next reset is on the plain environment
            return None
        first = self._envs[self.opponent_policies[0]]
        if "rgb_array" not in first.metadata.get("render_modes", ()):
            return None
        if not self._drawing:
            try:
                for name in self.opponent_policies:
                    self._drawing[name] = self._make(name, render_mode="rgb_array")
            except ValueError:
                self._close_drawing()
                raise
        self._sink = sink
        return float(first.metadata.get("render_fps") or 4)

    def _draw(self) -> None:
        if self._sink is None:
            return
        try:
            picture = self._env.render()
        except Exception as exc:  # noqa: BLE001 -- the environment's own renderer (a missing pygame): any exception
            raise ValueError(f"{self._where(self._context)}: render() failed: {type(exc).__name__}: {exc} (pictures of "
                             "the toy-text tasks need pygame: pip install 'modlearn-env_gymnasium[video]')") from None
        frame = np.asarray(picture)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(f"{self._where(self._context)}: render() gave an array of shape {frame.shape} and dtype "
                             f"{frame.dtype}, not an H x W x 3 uint8 picture")  # fmt: skip
        self._sink(frame)

    def _close_drawing(self) -> None:
        for env in self._drawing.values():
            env.close()
        self._drawing = {}

    def close(self) -> None:
        for env in getattr(self, "_envs", {}).values():
            env.close()
        if getattr(self, "_drawing", None):
            self._close_drawing()
