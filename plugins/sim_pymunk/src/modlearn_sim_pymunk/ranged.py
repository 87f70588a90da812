"""Environment ``pymunk_passing_ranged``: the passing task with the opponent's distance in the
state (beyond the paper).

The paper's state (section 4, Fig. 4; :mod:`.spaces`) sees the opponent only as the angle from
the ball, seen from the passer, in 45-degree bins. Opponents that differ in how near they come
(one that marks the passer, one that runs at the ball) are then the same state sequence for
several steps (``benchmarks/opponent_views.py``). This environment adds one component, the
opponent's distance from the passer in ``distance_bins`` bins of ``distance_step`` metres (the
last bin open-ended): state ``index = paper_index * distance_bins + distance_bin``, in
``range(61952 * distance_bins)``. Everything else is :class:`~modlearn_sim_pymunk.env.PassingEnv`'s,
including that a held action lasts until the (now finer) state changes.

Simulation only: the perception sources of ``modlearn deploy`` give the paper's state.
"""

from __future__ import annotations

from math import hypot
from typing import Any, ClassVar

from gymnasium import spaces as gym_spaces
from pydantic import Field

from modlearn_sim_pymunk.config import PassingConfig
from modlearn_sim_pymunk.env import PassingEnv
from modlearn_sim_pymunk.spaces import N_STATES, STATE_SHAPE, decode_state, encode_state


class RangedConfig(PassingConfig):
    distance_bins: int = Field(8, ge=2, le=64, description="bins of the opponent's distance from the passer")
    distance_step: float = Field(0.25, gt=0, description="width of a distance bin [m]; the last bin is open-ended")


class RangedPassingEnv(PassingEnv):
    """:class:`PassingEnv` whose state also holds the opponent's distance bin (see the module doc)."""

    kind: ClassVar[str] = "pymunk_passing_ranged"
    Config: ClassVar[type[PassingConfig]] = RangedConfig

    def __init__(self, config: RangedConfig | None = None, *, render_mode: str | None = None, **overrides: Any) -> None:
        super().__init__(config, render_mode=render_mode, **overrides)
        cfg: RangedConfig = self.config  # type: ignore[assignment]
        self._bins, self._step_m = cfg.distance_bins, cfg.distance_step
        self.n_states = N_STATES * self._bins
        self.state_shape = (*STATE_SHAPE, self._bins)
        self.observation_space = gym_spaces.Discrete(self.n_states)

    def distance_bin(self) -> int:
        """The opponent's distance from the passer (centre to centre) as its bin."""
        view = self.view
        assert view is not None
        px, py, _ = view.passer
        ox, oy, _ = view.opponent
        return min(int(hypot(ox - px, oy - py) / self._step_m), self._bins - 1)

    def _compute_state(self, kick: bool = False) -> int:
        return super()._compute_state(kick) * self._bins + self.distance_bin()

    def encode_state(self, components: tuple[int, ...]) -> int:  # type: ignore[override]
        """State index of ``(col, row, opp, left, right, distance)``."""
        *paper, distance = components
        if not 0 <= distance < self._bins:
            raise ValueError(f"state component distance={distance} not in range({self._bins})")
        return encode_state(tuple(paper)) * self._bins + distance  # type: ignore[arg-type]

    def decode_state(self, index: int) -> tuple[int, ...]:  # type: ignore[override]
        """``(col, row, opp, left, right, distance)`` of a state index."""
        if not 0 <= index < self.n_states:
            raise ValueError(f"state index {index} not in range({self.n_states})")
        paper, distance = divmod(int(index), self._bins)
        return (*decode_state(paper), distance)

    def state_components(self) -> tuple[int, ...]:  # type: ignore[override]
        """The current state split into ``(col, row, opp, left, right, distance)``."""
        return self.decode_state(self.state)
