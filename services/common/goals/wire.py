"""services.common.goals.model goals on the wire: `GoalStatus` (bus) <-> `Goal` (MissionStore, gateway)."""

from __future__ import annotations

from services.common.goals.model import Goal, GoalError, GoalErrorCode, GoalState, Residual
from shared.bus.schemas import ErrorReply, GoalResidual, GoalStatus

_MESSAGE_LIMIT = 2000  # schemas.Text


#: Goal fields that travel under their own name, and those GoalStatus names otherwise
_SAME = ("goal_id", "robot_id", "target_node", "revision", "waypoints", "waypoint_index",
         "current_node", "next_node", "nodes_remaining", "distance_remaining_m", "eta_s",
         "recoveries")
_RENAMED = {"created_at": "created_at_s", "updated_at": "updated_at_s", "path": "path_nodes"}


def goal_to_wire(goal: Goal) -> GoalStatus:
    error = goal.error
    return GoalStatus(
        **{f: getattr(goal, f) for f in _SAME},
        **{w: getattr(goal, g) for g, w in _RENAMED.items()},
        state=goal.state.value,
        residuals=tuple(
            GoalResidual(node=r.node, dx_cm=r.dx_cm, dy_cm=r.dy_cm, dtheta_deg=r.dtheta_deg)
            for r in goal.residuals
        ),
        blocked_edges=goal.blocked_edges,
        error=None
        if error is None
        else ErrorReply(code=error.code.value, message=error.message[:_MESSAGE_LIMIT]),
    )


def goal_from_wire(msg: GoalStatus) -> Goal:
    """Raises ValueError for an error code services.common.goals.model does not know."""
    error = msg.error
    return Goal(
        **{f: getattr(msg, f) for f in _SAME},
        **{g: getattr(msg, w) for g, w in _RENAMED.items()},
        state=GoalState(msg.state),
        residuals=tuple(Residual(r.node, r.dx_cm, r.dy_cm, r.dtheta_deg) for r in msg.residuals),
        blocked_edges=tuple((int(e[0]), int(e[1])) for e in msg.blocked_edges),
        error=None if error is None else GoalError(GoalErrorCode(error.code), error.message),
    )
