"""Every error the gateway answers as RFC 9457 problem details (``application/problem+json``):
``type`` (``about:blank``), ``title`` (the HTTP status phrase), ``status``, ``detail`` and the
extension member ``code``, machine-readable: the bus's `ErrorCode` where a service refused
(``not_found``, ``conflict``, ``unavailable``, ``timeout``, ...), else what HTTP refused
(``unauthorized``, ``forbidden``, ``method_not_allowed``, ``invalid_request``).

`install(app)` registers the handlers and makes the OpenAPI document say so: every declared
4xx/5xx response is served as ``application/problem+json``, and FastAPI's 422 schema is
replaced by `ValidationProblem`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from services.gateway.backend import (
    BackendError,
    BackendUnavailable,
    BadRequest,
    Conflict,
    NotFound,
)
from services.gateway.models import ValidationProblem
from shared.bus.schemas import ErrorCode

log = logging.getLogger(__name__)

PROBLEM_JSON = "application/problem+json"

#: the code of an error HTTP alone raised, by status
_HTTP_CODES = {400: ErrorCode.BAD_REQUEST, 401: "unauthorized", 403: "forbidden",
               404: ErrorCode.NOT_FOUND, 405: "method_not_allowed", 409: ErrorCode.CONFLICT,
               422: "invalid_request", 503: ErrorCode.UNAVAILABLE}
_BACKEND_STATUS: dict[type[BackendError], int] = {NotFound: 404, Conflict: 409, BadRequest: 400,
                                                  BackendUnavailable: 503}


def problem(status: int, detail: str, code: str | None = None,
            headers: dict[str, str] | None = None, **extensions: Any) -> JSONResponse:
    """A problem-details response; ``extensions``: more members of the body."""
    body = {"type": "about:blank", "title": HTTPStatus(status).phrase, "status": status,
            "detail": detail, "code": code or _HTTP_CODES.get(status, "error"), **extensions}
    return JSONResponse(body, status_code=status, headers=headers, media_type=PROBLEM_JSON)


_METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS")


def allowed_methods(request: Request) -> list[str]:
    """Every method some route serves at this request's path. (Starlette's 405 names only the
    methods of the first route whose path matched: GET /goals and POST /goals are two routes.)"""
    routes = request.app.router.routes
    return [m for m in _METHODS
            if any(r.matches({**request.scope, "method": m})[0] == Match.FULL for r in routes)]


async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    headers = dict(exc.headers or {})
    if exc.status_code == 405:
        headers["Allow"] = ", ".join(allowed_methods(request))
    return problem(exc.status_code, str(exc.detail), headers=headers or None)


def _json_safe(value: Any) -> Any:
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
    errors = _json_safe(jsonable_encoder(exc.errors()))
    first = errors[0] if errors else {}
    where = ".".join(str(p) for p in first.get("loc", ()))
    detail = f"{where}: {first.get('msg', 'invalid')}" if where else "the request is not valid"
    if len(errors) > 1:
        detail += f" (and {len(errors) - 1} more)"
    return problem(422, detail, errors=errors)


async def _backend_error(request: Request, exc: Exception) -> JSONResponse:
    status = next((s for cls, s in _BACKEND_STATUS.items() if isinstance(exc, cls)), 503)
    prefix = "backend unavailable: " if status == 503 else ""
    return problem(status, f"{prefix}{exc}", code=getattr(exc, "code", None))


async def _timeout(request: Request, exc: Exception) -> JSONResponse:
    return problem(503, f"backend timed out: {exc}", code=ErrorCode.TIMEOUT)


async def _internal(request: Request, exc: Exception) -> JSONResponse:
    log.error("%s %s failed", request.method, request.url.path, exc_info=exc)
    return problem(500, "the gateway failed on this request (its log says why)",
                   code=ErrorCode.INTERNAL)


def install(app: FastAPI) -> None:
    """The handlers above, and the OpenAPI document that declares problem details."""
    # Starlette types a handler's exception as Exception, so one that takes the class it is
    # registered for fails mypy (starlette#2417; a TypeVar fix is open as #2403)
    app.add_exception_handler(StarletteHTTPException, _http_error)  # type: ignore[arg-type]
    app.add_exception_handler(RequestValidationError, _invalid_request)  # type: ignore[arg-type]
    app.add_exception_handler(BackendError, _backend_error)
    app.add_exception_handler(TimeoutError, _timeout)
    app.add_exception_handler(Exception, _internal)
    app.openapi = _openapi_of(app)  # type: ignore[method-assign]


def _openapi_of(app: FastAPI) -> Callable[[], dict[str, Any]]:
    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(title=app.title, version=app.version,
                                 description=app.description, routes=app.routes)
            app.openapi_schema = as_problems(schema)
        return app.openapi_schema

    return openapi


_VALIDATION_REF = "#/components/schemas/HTTPValidationError"


def as_problems(schema: dict[str, Any]) -> dict[str, Any]:
    """Every 4xx/5xx response of ``schema`` served as problem+json; 422 as ValidationProblem."""
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    for item in schema.get("paths", {}).values():
        for operation in item.values():
            for status, response in operation.get("responses", {}).items():
                content = response.get("content", {})
                if not status.isdigit() or int(status) < 400 or "application/json" not in content:
                    continue
                media = content.pop("application/json")
                if media.get("schema", {}).get("$ref") == _VALIDATION_REF:
                    media = {"schema": {"$ref": "#/components/schemas/ValidationProblem"}}
                content[PROBLEM_JSON] = media
    components["ValidationProblem"] = ValidationProblem.model_json_schema(
        ref_template="#/components/schemas/{model}")
    components.pop("HTTPValidationError", None)
    components.pop("ValidationError", None)
    return schema
