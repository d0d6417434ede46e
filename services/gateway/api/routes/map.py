from __future__ import annotations

from fastapi import APIRouter

from services.gateway.deps import BackendDep
from services.gateway.models import EdgePublic, MapPublic, NodePublic

router = APIRouter(prefix="/map", tags=["map"])


@router.get("")
def read_map(backend: BackendDep) -> MapPublic:
    """The topological map: node positions and edges."""
    m = backend.map()
    return MapPublic(
        nodes=[NodePublic.model_validate(n) for n in m.nodes],
        edges=[EdgePublic(a=a, b=b) for a, b in m.edges],
    )
