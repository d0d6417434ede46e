from __future__ import annotations

from fastapi import APIRouter, HTTPException
from fastapi.responses import Response

from services.gateway.backend import NotFound
from services.gateway.camera import camera_png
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


@router.get("/{robot_id}/camera", response_class=Response,
            responses={200: {"content": {"image/png": {}},
                             "description": "the left image, PNG"},
                       204: {"description": "no picture of this robot (yet): the reason in "
                                            "X-Stereonav-Reason"}})
def read_camera(backend: BackendDep, robot_id: IdPath, segments: bool = True) -> Response:
    """The robot's latest left image as PNG, with the front end's segments over it (green:
    lifted by stereo, orange: not) and, in red, the reference model where the control step
    that recognised this scene placed it; `segments=false` for the image alone. 204 (no
    content) while there is no picture: the system runs in sensor mode lines, or the robot
    has not been captured yet."""
    try:
        picture = backend.camera_view(robot_id)
    except NotFound as e:  # not an error for a console that asks: nothing to show
        return Response(status_code=204, headers={"X-Stereonav-Reason": str(e)})
    return Response(camera_png(picture, segments), media_type="image/png",
                    headers={"Cache-Control": "no-store",
                             "X-Stereonav-Seq": str(picture.view.seq),
                             "X-Stereonav-Stamp-S": f"{picture.view.stamp_s:.6f}",
                             "X-Stereonav-Model": picture.model_label})
