"""Probes: `/health` (liveness) and `/ready` (readiness of the gateway itself), open to all.

Readiness is the gateway's own, not the system's: a load balancer or a Kubernetes readiness
probe takes a gateway out of service when *it* cannot serve, never because a recognition worker
died somewhere (the system-wide view is ``GET /api/v1/system``)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from services.gateway.deps import BackendDep
from services.gateway.models import GatewayNotReadyPublic, GatewayReadyPublic, HealthPublic
from services.gateway.problems import problem

router = APIRouter(tags=["health"])


@router.get("/health")
def health() -> HealthPublic:
    """Liveness: 200 while the gateway process serves requests."""
    return HealthPublic()


@router.get("/ready", response_model=GatewayReadyPublic,
            responses={503: {"model": GatewayNotReadyPublic,
                             "description": "no controller on the bus"}})
def ready(backend: BackendDep) -> GatewayReadyPublic | JSONResponse:
    """Readiness: 200 while the gateway sees a controller on the bus (its readiness token
    reaches the gateway only through the bus, so this also says the bus is reachable)."""
    controllers = backend.readiness().get("controller", 0)
    if controllers < 1:
        return problem(503, "not ready: no controller on the bus", ready=False, controller=0)
    return GatewayReadyPublic(ready=True, controller=controllers)
