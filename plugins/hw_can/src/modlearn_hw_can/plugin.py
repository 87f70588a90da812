"""The modlearn plugin: registers the drive kind ``can`` and the ``modlearn can`` commands.

Light on import: python-can and cantools load when a drive is configured or a command runs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from modlearn import hookimpl

from modlearn_hw_can.drive import CanDrive

if TYPE_CHECKING:
    import typer
    from modlearn import Registry


@hookimpl
def modlearn_register_components(registry: Registry) -> None:
    registry.add(CanDrive)


@hookimpl
def modlearn_register_commands(app: typer.Typer) -> None:
    from modlearn_hw_can.cli import make_app

    app.add_typer(make_app(), name="can")
