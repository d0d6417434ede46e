from __future__ import annotations

from fastapi import APIRouter, HTTPException

from services.gateway.deps import BackendDep, IdPath
from services.gateway.models import Problem, RobotPublic, RobotsPublic

router = APIRouter(prefix="/robots", tags=["robots"])


@router.get("")
def read_robots(backend: BackendDep) -> RobotsPublic:
    """Every known robot with its state, node and pose."""
    robots = [RobotPublic.model_validate(r) for r in backend.robots()]
    return RobotsPublic(data=robots, count=len(robots))


@router.post("/{robot_id}/localize", status_code=202,
             responses={404: {"model": Problem}, 409: {"model": Problem}})
def localize_robot(backend: BackendDep, robot_id: IdPath) -> RobotPublic:
    """Relocalise the robot (issue 10): it turns on the spot, names the node it is at and
    approaches it; its state is `localizing`, then `localisation` holds the node, view and
    confidence, or the state is `lost` with the error. A goal submitted meanwhile waits.
    409 while the robot drives a goal."""
    return RobotPublic.model_validate(backend.localize(robot_id))


@router.get("/{robot_id}", responses={404: {"model": Problem}})
def read_robot(backend: BackendDep, robot_id: IdPath) -> RobotPublic:
    """One robot by id."""
    robot = backend.robot(robot_id)
    if robot is None:
        raise HTTPException(status_code=404, detail=f"unknown robot {robot_id!r}")
    return RobotPublic.model_validate(robot)
