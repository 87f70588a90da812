"""Entry point of the ``planner_dp`` plugin: registers planner ``dp``."""

from modlearn import hookimpl


@hookimpl
def modlearn_register_components(registry):
    from modlearn_planner_dp.planner import DPPlanner

    registry.add(DPPlanner)
