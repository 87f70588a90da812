"""The modlearn plugin: registers the passing environment, the opponent policies and the
hardware-in-the-loop perception sources (``sim``, ``sim_camera``).

Importing this module does not import pymunk (the environment imports it when built).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from modlearn import hookimpl

from modlearn_sim_pymunk.env import PassingEnv
from modlearn_sim_pymunk.hil import SimCameraPerception, SimPerception
from modlearn_sim_pymunk.opponents import BUILTIN_POLICIES
from modlearn_sim_pymunk.ranged import RangedPassingEnv

if TYPE_CHECKING:
    import typer
    from modlearn import Registry


@hookimpl
def modlearn_register_components(registry: Registry) -> None:
    registry.add(PassingEnv)
    registry.add(RangedPassingEnv)
    registry.add(SimPerception)
    registry.add(SimCameraPerception)
    for name, cls in BUILTIN_POLICIES.items():
        registry.add_object("opponent_policy", name, cls)


@hookimpl
def modlearn_register_commands(app: typer.Typer) -> None:
    from modlearn_sim_pymunk.cli import make_app

    app.add_typer(make_app(), name="sim")
