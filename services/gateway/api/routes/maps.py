"""Stored maps: teach one through the running system, list them, switch the planner to one."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path

from services.gateway.api.routes.goals import UNREADABLE_BODY
from services.gateway.backend import NotFound
from services.gateway.deps import BackendDep, IdPath
from services.gateway.models import (
    ID_MAX_LEN,
    MAP_NAME_PATTERN,
    Problem,
    StoredMapPublic,
    StoredMapsPublic,
    TeachCreate,
    TeachPublic,
)
from shared.bus import keys
from shared.bus.map_schemas import TeachRequest

NamePath = Annotated[str, Path(min_length=1, max_length=ID_MAX_LEN, pattern=MAP_NAME_PATTERN)]


def _id(value: str, what: str) -> str:
    """An id the bus takes (the REST pattern is a little wider: a leading '.'), else 404."""
    try:
        return keys.validate_id(value)
    except keys.InvalidIdError:
        raise NotFound(f"unknown {what} {value!r}") from None

router = APIRouter(prefix="/maps", tags=["maps"])


@router.get("")
def read_maps(backend: BackendDep) -> StoredMapsPublic:
    """The maps the planner keeps (a file that does not parse is listed with its error)."""
    maps = backend.stored_maps()
    return StoredMapsPublic(data=[StoredMapPublic.of(m) for m in maps.maps],
                            count=len(maps.maps), active=maps.active)


@router.post("/teach", status_code=202,
             responses={404: {"model": Problem}, 409: {"model": Problem}, **UNREADABLE_BODY})
def teach_map(backend: BackendDep, teach: TeachCreate) -> TeachPublic:
    """Teach a map: the robot runs the exploration phase (drives the path, learns 12 stereo
    models per node) and the planner stores the map under `name`. 409 while the robot has
    goals or teaches; follow the job at `GET /maps/teach/{job_id}`."""
    return TeachPublic.of(backend.teach_map(TeachRequest(
        robot_id=_id(teach.robot_id, "robot"), name=teach.name, world_seed=teach.world_seed,
        n_nodes=teach.n_nodes, path_m=tuple(tuple(p) for p in teach.path or ()))))


@router.get("/teach/{job_id}", responses={404: {"model": Problem}})
def read_teach_job(backend: BackendDep, job_id: IdPath) -> TeachPublic:
    """A teach job's progress: nodes done of total, time left."""
    return TeachPublic.of(backend.teach_job(_id(job_id, "teach job")))


@router.post("/teach/{job_id}/cancel",
             responses={404: {"model": Problem}, 409: {"model": Problem}})
def cancel_teach_job(backend: BackendDep, job_id: IdPath) -> TeachPublic:
    """Stop a running teach job (the robot stops; nothing is stored). 409 once it ended."""
    return TeachPublic.of(backend.cancel_teach(_id(job_id, "teach job")))


@router.post("/{name}/activate", responses={400: {"model": Problem}, 404: {"model": Problem},
                                            409: {"model": Problem}})
def activate_map(backend: BackendDep, name: NamePath) -> StoredMapPublic:
    """Switch the planner (and the controller) to stored map `name`. 409 while a goal is
    active, paused or queued, or a map is being taught; 400 for a file that does not parse
    or was made in another world."""
    return StoredMapPublic.of(backend.activate_map(name))
