"""Shared fixtures of the sim_pymunk tests."""

from __future__ import annotations

import pytest
from modlearn_sim_pymunk import PassingEnv


@pytest.fixture
def env() -> PassingEnv:
    return PassingEnv(hold_action=False)
