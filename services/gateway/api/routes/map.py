from __future__ import annotations

from fastapi import APIRouter

from services.gateway.deps import BackendDep
from services.gateway.models import (
    EdgePublic,
    FloorPlanPublic,
    MapPublic,
    NodePublic,
    Problem,
    segments_public,
)

router = APIRouter(prefix="/map", tags=["map"])


@router.get("")
def read_map(backend: BackendDep) -> MapPublic:
    """The topological map: node positions and edges."""
    m = backend.map()
    return MapPublic(
        nodes=[NodePublic.model_validate(n) for n in m.nodes],
        edges=[EdgePublic(a=a, b=b) for a, b in m.edges],
    )


@router.get("/floorplan", responses={404: {"model": Problem}})
def read_floorplan(backend: BackendDep) -> FloorPlanPublic:
    """Walls and furniture outlines of the map's world, from above: segments in metres."""
    fp = backend.floorplan()
    return FloorPlanPublic(world_seed=fp.world_seed, bounds_m=list(fp.bounds_m),
                           walls=segments_public(fp.walls_m),
                           furniture=segments_public(fp.furniture_m))
