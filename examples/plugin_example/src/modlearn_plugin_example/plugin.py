"""Entry point (``plugin_example`` in the ``modlearn`` group). Light: the components are imported
inside the hook."""

from modlearn import hookimpl


@hookimpl
def modlearn_register_components(registry):
    from modlearn_plugin_example.gate import MosaicGate
    from modlearn_plugin_example.opponents import BlockFacing, SwitchLane

    registry.add(MosaicGate)
    registry.add_object("opponent_policy", "switch_lane", SwitchLane)
    registry.add_object("opponent_policy", "block_facing", BlockFacing)
