"""Grasp planning: the planner interface, the registry, and its planners.

Planners register under a name in :data:`PLANNERS` (``oracle``, ``gpd``, ...) and
turn a :class:`PlanRequest` (a view's point cloud, its camera pose and the target
region of interest) into grasps ranked by score. Import a planner module to
register it; :func:`make_planner` imports the built-in ones.
"""

from redsim.grasping.base import (
    PLANNERS,
    Grasp,
    GraspPlanner,
    PlanRequest,
    PlanResult,
    make_planner,
)

__all__ = ["PLANNERS", "Grasp", "GraspPlanner", "PlanRequest", "PlanResult", "make_planner"]
