"""The gateway app: goals in, status out (DESIGN §5), and the operator console (the page at
/ui/, the event stream, /metrics). Build it with `create_app(backend, tokens)`;
`close_streams(app)` ends its event streams (a stop begins), `close_app(app)` stops the
console's threads."""

from __future__ import annotations

from collections.abc import Mapping

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from services.common.version import package_version
from services.gateway import problems
from services.gateway.api.main import api_router, stream_router
from services.gateway.api.routes import health, metrics, ui
from services.gateway.auth import ApiTokens
from services.gateway.backend import GatewayBackend
from services.gateway.console import Console, ConsoleSettings
from services.gateway.metrics import HttpMetricsMiddleware

API_V1 = "/api/v1"


def create_app(backend: GatewayBackend, tokens: ApiTokens,
               expected: Mapping[str, int] | None = None,
               console: ConsoleSettings | None = None) -> FastAPI:
    """The app over ``backend``; ``expected``: instances of each service the system view
    (`/api/v1/system`) waits for (default one of each required service)."""
    app = FastAPI(title="stereonav gateway", version=package_version(),
                  openapi_url="/openapi.json")
    app.state.backend = backend
    app.state.tokens = tokens
    app.state.expected = dict(expected or {})
    app.state.console = Console.start(backend, console or ConsoleSettings())
    problems.install(app)  # every 4xx/5xx as RFC 9457 problem details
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
