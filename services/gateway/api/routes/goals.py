from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query

from services.gateway.deps import BackendDep, IdPath
from services.gateway.models import (
    ID_MAX_LEN,
    ID_PATTERN,
    GoalCreate,
    GoalPublic,
    GoalsPublic,
    Message,
)
from shared.missions import Goal, GoalState

router = APIRouter(prefix="/goals", tags=["goals"])

RobotFilter = Annotated[str | None, Query(max_length=ID_MAX_LEN, pattern=ID_PATTERN)]


def _public(goal: Goal) -> GoalPublic:
    return GoalPublic.model_validate(goal.to_dict())


@router.post("", status_code=202, responses={404: {"model": Message}})
def create_goal(backend: BackendDep, goal_in: GoalCreate) -> GoalPublic:
    """Queue a navigation goal; it runs after the robot's earlier goals."""
    return _public(backend.submit_goal(goal_in.robot_id, goal_in.target_node))


@router.get("")
def read_goals(
    backend: BackendDep, state: GoalState | None = None, robot_id: RobotFilter = None
) -> GoalsPublic:
    """Goals in submission order, optionally filtered by state and robot."""
    goals = [_public(g) for g in backend.goals(state=state, robot_id=robot_id)]
    return GoalsPublic(data=goals, count=len(goals))


@router.get("/{goal_id}", responses={404: {"model": Message}})
def read_goal(backend: BackendDep, goal_id: IdPath) -> GoalPublic:
    """One goal with its latest feedback."""
    goal = backend.goal(goal_id)
    if goal is None:
        raise HTTPException(status_code=404, detail=f"unknown goal {goal_id!r}")
    return _public(goal)


@router.post("/{goal_id}/cancel", responses={404: {"model": Message}, 409: {"model": Message}})
def cancel_goal(backend: BackendDep, goal_id: IdPath) -> GoalPublic:
    """Cancel a queued or active goal; 409 if it already ended."""
    return _public(backend.cancel_goal(goal_id))
