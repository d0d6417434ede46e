"""The gateway app: goals in, status out (DESIGN §5), and the operator console (the page at
/ui/, the event stream, /metrics). Build it with `create_app(backend, tokens)`;
`close_streams(app)` ends its event streams (a stop begins), `close_app(app)` stops the
console's threads."""

from __future__ import annotations

import math
from collections.abc import Mapping

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from services.gateway.api.main import api_router, stream_router
from services.gateway.api.routes import health, metrics, ui
from services.gateway.auth import ApiTokens
from services.gateway.backend import (
    BackendUnavailable,
    BadRequest,
    Conflict,
    GatewayBackend,
    NotFound,
)
from services.gateway.console import Console, ConsoleSettings
from services.gateway.metrics import HttpMetricsMiddleware

API_V1 = "/api/v1"


def _handler(status_code: int, prefix: str = ""):
    async def handle(request: Request, exc: Exception) -> JSONResponse:
        return JSONResponse(status_code=status_code, content={"detail": f"{prefix}{exc}"})

    return handle


_METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS")


def allowed_methods(request: Request) -> list[str]:
    """Every method some route serves at this request's path. (Starlette's 405 names only the
    methods of the first route whose path matched: GET /goals and POST /goals are two routes.)"""
    routes = request.app.router.routes
    return [m for m in _METHODS
            if any(r.matches({**request.scope, "method": m})[0] == Match.FULL for r in routes)]


async def _http_error(request: Request, exc: StarletteHTTPException):
    if exc.status_code == 405:
        exc.headers = {**(exc.headers or {}), "Allow": ", ".join(allowed_methods(request))}
    return await http_exception_handler(request, exc)


def _json_safe(value):
    """Non-finite floats (NaN, Infinity: Python's JSON parser accepts them) as strings."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


async def _invalid_request(request: Request, exc: RequestValidationError) -> JSONResponse:
    # FastAPI's own handler echoes each bad input back, and a NaN in it made the 422 a 500
    return JSONResponse(status_code=422,
                        content={"detail": _json_safe(jsonable_encoder(exc.errors()))})


def create_app(backend: GatewayBackend, tokens: ApiTokens,
               expected: Mapping[str, int] | None = None,
               console: ConsoleSettings | None = None) -> FastAPI:
    """The app over ``backend``; ``expected``: instances of each service the system view
    (`/api/v1/system`) waits for (default one of each required service)."""
    app = FastAPI(title="stereonav gateway", version="1", openapi_url="/openapi.json")
    app.state.backend = backend
    app.state.tokens = tokens
    app.state.expected = dict(expected or {})
    app.state.console = Console.start(backend, console or ConsoleSettings())
    # Starlette types a handler's exception as Exception, so one that takes the class it is
    # registered for fails mypy (starlette#2417; a TypeVar fix is open as #2403)
    app.add_exception_handler(StarletteHTTPException, _http_error)  # type: ignore[arg-type]
    app.add_exception_handler(RequestValidationError, _invalid_request)  # type: ignore[arg-type]
    app.add_exception_handler(NotFound, _handler(404))
    app.add_exception_handler(Conflict, _handler(409))
    app.add_exception_handler(BadRequest, _handler(400))
    app.add_exception_handler(BackendUnavailable, _handler(503, "backend unavailable: "))
    app.add_exception_handler(TimeoutError, _handler(503, "backend timed out: "))
    app.add_middleware(HttpMetricsMiddleware, metrics=app.state.console.metrics)
    app.include_router(health.router)
    app.include_router(metrics.router)
    app.include_router(ui.router)
    app.include_router(api_router, prefix=API_V1)
    app.include_router(stream_router, prefix=API_V1)
    app.mount("/ui", StaticFiles(directory=ui.UI_DIR, html=True), name="ui")
    return app


def close_app(app: FastAPI) -> None:
    app.state.console.close()


def close_streams(app: FastAPI) -> None:
    app.state.console.hub.close()
