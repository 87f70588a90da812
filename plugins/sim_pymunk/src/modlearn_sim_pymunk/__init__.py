"""modlearn-sim_pymunk: the 3-on-1 passing task of Takahashi, Edazawa and Asada in pymunk.

Importing the package registers the gymnasium environment ``modlearn/Passing3on1-v0``, so
``gymnasium.make("modlearn_sim_pymunk:modlearn/Passing3on1-v0")`` works. pymunk itself is
imported only when an environment is built.
"""

from __future__ import annotations

import gymnasium

from modlearn_sim_pymunk.config import PassingConfig
from modlearn_sim_pymunk.env import PassingEnv
from modlearn_sim_pymunk.opponents import BUILTIN_POLICIES, OpponentPolicy, WorldView
from modlearn_sim_pymunk.outcomes import PassOutcome
from modlearn_sim_pymunk.spaces import (
    N_ACTIONS,
    N_STATES,
    STATE_SHAPE,
    action_velocity,
    decode_action,
    decode_state,
    encode_state,
)

GYM_ID = "modlearn/Passing3on1-v0"

if GYM_ID not in gymnasium.registry:
    gymnasium.register(id=GYM_ID, entry_point="modlearn_sim_pymunk.env:PassingEnv")

__all__ = [
    "GYM_ID",
    "PassingConfig",
    "PassingEnv",
    "PassOutcome",
    "OpponentPolicy",
    "WorldView",
    "BUILTIN_POLICIES",
    "N_STATES",
    "N_ACTIONS",
    "STATE_SHAPE",
    "encode_state",
    "decode_state",
    "decode_action",
    "action_velocity",
]
