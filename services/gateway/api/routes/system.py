from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse

from services.gateway.backend import REQUIRED_SERVICES
from services.gateway.deps import BackendDep
from services.gateway.models import NotReadyPublic, ReadinessPublic
from services.gateway.problems import problem

router = APIRouter(tags=["system"])


@router.get("/system", response_model=ReadinessPublic, responses={503: {"model": NotReadyPublic, "description": "something is missing"}})
def system(request: Request, backend: BackendDep) -> ReadinessPublic | JSONResponse:
    """The whole system: 200 once every required service has its expected live instances (by
    default one each of planner, controller, sensor, base and recognition), else 503 naming
    what is missing; `services` counts them, `gone` names the instances that died."""
    services = backend.readiness()
    expected = {s: 1 for s in REQUIRED_SERVICES} | request.app.state.expected
    missing = [s for s, n in expected.items() if services.get(s, 0) < n]
    body = ReadinessPublic(ready=not missing, services=services, expected=expected,
                           missing=missing, gone=backend.gone_instances())
    if missing:
        names = ", ".join(f"{s} ({services.get(s, 0)} of {expected[s]})" for s in missing)
        return problem(503, f"not ready, missing: {names}", **body.model_dump())
    return body
