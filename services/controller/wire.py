"""shared.missions goals on the wire: `GoalStatus` (bus) <-> `Goal` (MissionStore, gateway)."""

from __future__ import annotations

from shared.bus.schemas import ErrorReply, GoalResidual, GoalStatus
from shared.missions import Goal, GoalError, GoalErrorCode, GoalState, Residual

_MESSAGE_LIMIT = 2000  # schemas.Text


def goal_to_wire(goal: Goal) -> GoalStatus:
    error = goal.error
    return GoalStatus(
        goal_id=goal.goal_id,
        robot_id=goal.robot_id,
        target_node=goal.target_node,
        state=goal.state.value,
        created_at_s=goal.created_at,
        updated_at_s=goal.updated_at,
        revision=goal.revision,
        waypoints=goal.waypoints,
        waypoint_index=goal.waypoint_index,
        path_nodes=goal.path,
        current_node=goal.current_node,
        next_node=goal.next_node,
        nodes_remaining=goal.nodes_remaining,
        distance_remaining_m=goal.distance_remaining_m,
        eta_s=goal.eta_s,
        residuals=tuple(
            GoalResidual(node=r.node, dx_cm=r.dx_cm, dy_cm=r.dy_cm, dtheta_deg=r.dtheta_deg)
            for r in goal.residuals
        ),
        recoveries=goal.recoveries,
        blocked_edges=goal.blocked_edges,
        error=None
        if error is None
        else ErrorReply(code=error.code.value, message=error.message[:_MESSAGE_LIMIT]),
    )


def goal_from_wire(msg: GoalStatus) -> Goal:
    """Raises ValueError for an error code shared.missions does not know."""
    error = msg.error
    return Goal(
        goal_id=msg.goal_id,
        robot_id=msg.robot_id,
        target_node=msg.target_node,
        state=GoalState(msg.state),
        created_at=msg.created_at_s,
        updated_at=msg.updated_at_s,
        revision=msg.revision,
        waypoints=msg.waypoints,
        waypoint_index=msg.waypoint_index,
        path=msg.path_nodes,
        current_node=msg.current_node,
        next_node=msg.next_node,
        nodes_remaining=msg.nodes_remaining,
        distance_remaining_m=msg.distance_remaining_m,
        eta_s=msg.eta_s,
        residuals=tuple(Residual(r.node, r.dx_cm, r.dy_cm, r.dtheta_deg) for r in msg.residuals),
        recoveries=msg.recoveries,
        blocked_edges=tuple((int(e[0]), int(e[1])) for e in msg.blocked_edges),
        error=None if error is None else GoalError(GoalErrorCode(error.code), error.message),
    )
