"""The hooks a modlearn plugin may implement.

A plugin is a module (found through the ``modlearn`` entry-point group) that defines functions
with these names, decorated with :data:`modlearn.hookimpl`. Each hook documents when it is called
and what it may do. Hooks are called once per plugin; an exception in one plugin's hook is
reported with the plugin's name and does not stop the others.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import pluggy

if TYPE_CHECKING:
    import typer

    from modlearn.registry import Registry

hookspec = pluggy.HookspecMarker("modlearn")
hookimpl = pluggy.HookimplMarker("modlearn")


@hookspec
def modlearn_register_components(registry: Registry) -> None:
    """Register component classes (environments, predictors, planners, gates, drives, ...)
    and named objects such as opponent policies, with ``registry.add(cls)`` or
    ``registry.add_object(slot, name, obj)``.

    Called once, after every plugin is loaded. Keep it light: import heavy libraries (torch,
    pymunk, python-can) inside the component, not at the top of the plugin module.
    """


@hookspec
def modlearn_register_commands(app: typer.Typer) -> None:
    """Add sub-commands to the ``modlearn`` command line (``app.command()`` or
    ``app.add_typer(...)``)."""


@hookspec
def modlearn_run_started(run_dir: str, config: dict[str, Any]) -> None:
    """A training run started (or resumed) in ``run_dir`` with the resolved ``config``."""


@hookspec
def modlearn_trial_finished(run_dir: str, record: dict[str, Any]) -> None:
    """A trial ended; ``record`` is the row written to the run's metrics file."""


@hookspec
def modlearn_run_finished(run_dir: str, summary: dict[str, Any]) -> None:
    """A run ended (completed or interrupted); ``summary`` says how."""
