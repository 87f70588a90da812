"""The modlearn plugin: registers the drive kind ``mavlink``.

Light on import: pymavlink loads when a drive is configured or its fake vehicle is built.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from modlearn import hookimpl

from modlearn_hw_mavlink.drive import MavlinkDrive

if TYPE_CHECKING:
    from modlearn import Registry


@hookimpl
def modlearn_register_components(registry: Registry) -> None:
    registry.add(MavlinkDrive)
