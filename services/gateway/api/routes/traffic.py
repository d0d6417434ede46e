"""The fleet's right of way (issue #26, DESIGN §12): the controller's reservation table."""

from __future__ import annotations

from fastapi import APIRouter

from services.gateway.deps import BackendDep
from services.gateway.models import TrafficPublic

router = APIRouter(prefix="/traffic", tags=["traffic"])


@router.get("")  # 503 while the controller does not answer: AUTH_RESPONSES declares it
def read_traffic(backend: BackendDep) -> TrafficPublic:
    """Who holds which nodes and edges, who waits for whom, and the waits and deadlocks so
    far. 503 while the controller does not answer."""
    return TrafficPublic.model_validate(backend.traffic())
