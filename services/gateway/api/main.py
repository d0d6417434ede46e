"""The routers under /api/v1: every route on them needs a token (see services.gateway.deps)."""

from fastapi import APIRouter, Depends

from services.gateway.api.routes import events, goals, map, maps, robots, system, traffic
from services.gateway.deps import authorize, authorize_stream
from services.gateway.models import Problem

#: what every authorised route may answer besides its own responses (each a problem details
#: body, see services.gateway.problems)
AUTH_RESPONSES: dict[int | str, dict] = {
    401: {"model": Problem, "description": "no token, or not a valid one"},
    403: {"model": Problem, "description": "a viewer token on a route that changes something"},
    503: {"model": Problem, "description": "a service behind the gateway did not answer"},
}

api_router = APIRouter(dependencies=[Depends(authorize)], responses=AUTH_RESPONSES)
api_router.include_router(robots.router)
api_router.include_router(map.router)
api_router.include_router(maps.router)
api_router.include_router(goals.router)
api_router.include_router(system.router)
api_router.include_router(traffic.router)

#: routes that an EventSource calls: the token may also come as `?access_token=`
stream_router = APIRouter(dependencies=[Depends(authorize_stream)], responses=AUTH_RESPONSES)
stream_router.include_router(events.router)
