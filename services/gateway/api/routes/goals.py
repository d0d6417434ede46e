from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Header, HTTPException, Query

from services.common.goals.model import Goal, GoalState
from services.gateway.deps import BackendDep, IdPath
from services.gateway.models import (
    CURSOR_PATTERN,
    ID_MAX_LEN,
    ID_PATTERN,
    IDEMPOTENCY_KEY_PATTERN,
    PAGE_LIMIT_MAX,
    GoalCreate,
    GoalPublic,
    GoalsPublic,
    Problem,
)

router = APIRouter(prefix="/goals", tags=["goals"])

RobotFilter = Annotated[str | None, Query(max_length=ID_MAX_LEN, pattern=ID_PATTERN)]
Limit = Annotated[int, Query(ge=1, le=PAGE_LIMIT_MAX, description="goals on one page")]
Cursor = Annotated[str | None, Query(
    pattern=CURSOR_PATTERN, description="a previous page's `next_cursor`: the page goes on "
                                        "after that page's last goal")]
Order = Annotated[Literal["newest", "oldest"], Query(
    description="newest (last submitted) or oldest first")]
IdempotencyKey = Annotated[str | None, Header(
    alias="Idempotency-Key", min_length=1, max_length=255, pattern=IDEMPOTENCY_KEY_PATTERN,
    description="A retry with the same key and body returns the goal the first request "
                "created (kept 24 h); the same key with another body is 409.")]


def _public(goal: Goal) -> GoalPublic:
    return GoalPublic.of(goal)


#: FastAPI answers 400 (not 422) for a body it cannot decode at all, e.g. bytes that are not UTF-8
UNREADABLE_BODY: dict[int | str, dict[str, Any]] = {
    400: {"model": Problem, "description": "the body could not be decoded"}}


@router.post("", status_code=202,
             responses={404: {"model": Problem}, 409: {"model": Problem}, **UNREADABLE_BODY})
def create_goal(backend: BackendDep, goal_in: GoalCreate,
                idempotency_key: IdempotencyKey = None) -> GoalPublic:
    """Queue a navigation goal (to `target_node`, or through `waypoints` in order; 422 for
    both or neither, 404 for a node not in the map); it runs after the robot's earlier
    goals."""
    return _public(backend.submit_goal(goal_in.robot_id, goal_in.target_node,
                                       idempotency_key=idempotency_key,
                                       waypoints=tuple(goal_in.waypoints or ())))


@router.get("")
def read_goals(
    backend: BackendDep, state: GoalState | None = None, robot_id: RobotFilter = None,
    limit: Limit = 100, cursor: Cursor = None, order: Order = "newest",
) -> GoalsPublic:
    """One page of goals, newest first unless asked otherwise, filtered by state and robot."""
    page = backend.goals(state=state, robot_id=robot_id, limit=limit, cursor=cursor,
                         order=order)
    return GoalsPublic(data=[_public(g) for g in page.goals], count=page.total,
                       next_cursor=page.next_cursor)


@router.get("/{goal_id}", responses={404: {"model": Problem}})
def read_goal(backend: BackendDep, goal_id: IdPath) -> GoalPublic:
    """One goal with its latest feedback."""
    goal = backend.goal(goal_id)
    if goal is None:
        raise HTTPException(status_code=404, detail=f"unknown goal {goal_id!r}")
    return _public(goal)


@router.post("/{goal_id}/cancel", responses={404: {"model": Problem}, 409: {"model": Problem}})
def cancel_goal(backend: BackendDep, goal_id: IdPath) -> GoalPublic:
    """Cancel a queued, active or paused goal; 409 if it already ended."""
    return _public(backend.cancel_goal(goal_id))


@router.post("/{goal_id}/pause", responses={404: {"model": Problem}, 409: {"model": Problem}})
def pause_goal(backend: BackendDep, goal_id: IdPath) -> GoalPublic:
    """Stop the robot of an active goal, which becomes `paused`; the robot's other goals wait
    until it is resumed. 409 if the goal is not active (queued, paused or ended)."""
    return _public(backend.pause_goal(goal_id))


@router.post("/{goal_id}/resume", responses={404: {"model": Problem}, 409: {"model": Problem}})
def resume_goal(backend: BackendDep, goal_id: IdPath) -> GoalPublic:
    """Make a paused goal active again: the robot goes on from the node it last reached.
    409 if the goal is not paused."""
    return _public(backend.resume_goal(goal_id))
