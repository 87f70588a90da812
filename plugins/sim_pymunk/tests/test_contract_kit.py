"""The hardware-in-the-loop perceptions (kinds sim, sim_camera) pass modlearn's perception check
(check_perception): lifecycle, observations in range(n_states) and a new trial after a done one
(short trials: 12 frames)."""

from __future__ import annotations

import pytest
from modlearn.testing import check_perception
from modlearn_sim_pymunk.config import PassingConfig
from modlearn_sim_pymunk.hil import SimCameraPerception, SimPerception, SimPerceptionConfig
from modlearn_sim_pymunk.spaces import N_STATES


@pytest.mark.parametrize("cls", [SimPerception, SimCameraPerception])
def test_passes_the_kit(cls):
    config = SimPerceptionConfig(task=PassingConfig(max_frames=12), opponent_policy="block_right")
    check_perception(lambda: cls(config), n_states=N_STATES, frames=30)
