"""modlearn planner ``dp``: eq. 3 by value iteration over a sparse model (paper section 3.2)."""

from modlearn_planner_dp.planner import DPPlanner

__all__ = ["DPPlanner"]
