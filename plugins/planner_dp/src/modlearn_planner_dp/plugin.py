"""Entry point of the ``planner_dp`` plugin: registers planner ``dp``."""

from modlearn import hookimpl


@hookimpl
def modlearn_register_components(registry):
    from modlearn_planner_dp.planner import DPPlanner
    from modlearn_planner_dp.robust import RobustDPPlanner

    registry.add(DPPlanner)
    registry.add(RobustDPPlanner)
