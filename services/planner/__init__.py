"""The planner: holds the topological map and answers questions about it (DESIGN §5).

Queryables (no payload unless said): ``PLANNER_MAP`` -> MapSummary; ``PLANNER_NODES`` ->
MapNodes (every node's believed and true pose, view pans, neighbours; the edges);
``planner_node(n)`` -> NodeInfo; ``planner_model(n, view)`` -> StereoModel (float32 segments
in the capture camera frame); ``PLANNER_PLAN``: PlanRequest -> Plan (A*, fewest nodes).
Unknown nodes or views are answered ``ErrorReply(not_found)``, a target with no path
``ErrorReply(unreachable)``. Run with ``python -m services.planner``.
"""

from services.planner.service import Planner, run

__all__ = ["Planner", "run"]
