"""A ROS 2 goal pose as a stereonav goal: the map node nearest to it (DESIGN §13).

stereonav navigates between the nodes of its topological map, so a goal pose (RViz's
"2D Goal Pose") becomes the node whose believed position is nearest, if one lies within
``snap_radius_m``; the pose's heading is not used (a node is reached at its own heading).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared.bus.schemas import MapNodes

SNAP_RADIUS_M = 1.0  #: a goal farther than this from every node is refused [m]
GOAL_FRAMES = ("map", "")  #: frames a goal pose may be given in (empty: the map's)


class GoalRejected(ValueError):
    """A goal pose that cannot become a stereonav goal; the message says why."""


@dataclass(frozen=True)
class SnappedGoal:
    node_id: int
    distance_m: float


def snap_to_node(nodes: MapNodes, x_m: float, y_m: float,
                 snap_radius_m: float = SNAP_RADIUS_M) -> SnappedGoal:
    """The node nearest to ``(x_m, y_m)`` in the map's frame, within ``snap_radius_m``."""
    if not (math.isfinite(x_m) and math.isfinite(y_m)):
        raise GoalRejected(f"goal position ({x_m}, {y_m}) is not finite")
    if not nodes.nodes:
        raise GoalRejected("the map has no nodes")
    best = min(nodes.nodes, key=lambda n: math.hypot(n.x_m - x_m, n.y_m - y_m))
    distance_m = math.hypot(best.x_m - x_m, best.y_m - y_m)
    if distance_m > snap_radius_m:
        raise GoalRejected(f"goal ({x_m:.2f}, {y_m:.2f}) m is {distance_m:.2f} m from the "
                           f"nearest node ({best.node_id}): farther than {snap_radius_m} m")
    return SnappedGoal(best.node_id, distance_m)
