"""Area coverage: plan which shapes to take where to clean a mapped floor, and run the plan on a robot.

    from htetro.coverage import load_map, Planner, Start
    occ = load_map("room.yaml")                       # ROS map_server YAML + PGM/PNG
    plan = Planner(occ).plan(Start(0.6, 0.6, 0.0), mode="any")
    print(plan.summary())

The planner is pure (map and geometry in, plan out); ``htetro cover`` runs a plan through ``Robot`` on the
twin or a real robot (:mod:`.execute`).
"""

from __future__ import annotations

from .footprint import RobotGeometry
from .mapfile import MapError, OccupancyMap, load_map, save_map
from .planner import MODES, Plan, PlanError, Planner, PlannerOptions, Start, Step, shape_library

__all__ = ["MODES", "MapError", "OccupancyMap", "Plan", "PlanError", "Planner", "PlannerOptions",
           "RobotGeometry", "Start", "Step", "load_map", "save_map", "shape_library"]
