"""Errors as RFC 9457 problem details carrying the bus's error code, each declared in the
OpenAPI document as application/problem+json; the document's version is the package's."""

from __future__ import annotations

from importlib import metadata

import pytest
from fastapi.testclient import TestClient

from services.gateway.backend import BackendUnavailable, Telemetry
from services.gateway.main import create_app
from tests.services.gateway.test_gateway import GOALS, TOKENS, VIEWER_TOKEN, World, client_of

PROBLEM_JSON = "application/problem+json"
MEMBERS = {"type", "title", "status", "detail", "code"}


def _problem(r, status: int, code: str) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == PROBLEM_JSON
    body = r.json()
    assert set(body) >= MEMBERS, body
    assert (body["type"], body["status"], body["code"]) == ("about:blank", status, code)
    assert isinstance(body["detail"], str) and body["detail"]
    return body


def test_refusals_of_http_itself() -> None:
    world = World()
    r = client_of(world.backend, token=None).get(GOALS)
    body = _problem(r, 401, "unauthorized")
    assert body["title"] == "Unauthorized" and r.headers["www-authenticate"] == "Bearer"
    _problem(client_of(world.backend, token=VIEWER_TOKEN).post(
        GOALS, json={"robot_id": "r1", "target_node": 1}), 403, "forbidden")
    r = world.client.delete(GOALS)
    _problem(r, 405, "method_not_allowed")
    assert set(r.headers["allow"].split(", ")) == {"GET", "POST"}
    body = _problem(world.client.post(GOALS, json={"robot_id": "r1", "target_node": "x"}),
                    422, "invalid_request")
    assert body["title"] in ("Unprocessable Content", "Unprocessable Entity")  # by Python
    assert "target_node" in body["detail"]
    assert body["errors"] and all("target_node" in e["loc"] for e in body["errors"])


def test_refusals_of_the_services_carry_the_bus_code() -> None:
    world = World()
    body = _problem(world.client.get(f"{GOALS}/nope"), 404, "not_found")
    assert body["title"] == "Not Found"
    goal = world.submit()
    assert world.client.post(f"{GOALS}/{goal['goal_id']}/cancel").status_code == 200
    _problem(world.client.post(f"{GOALS}/{goal['goal_id']}/cancel"), 409, "conflict")
    world.services["controller"] = 0
    body = _problem(world.client.get("/ready"), 503, "unavailable")
    assert body["ready"] is False  # the readiness members ride along
    body = _problem(world.client.get("/api/v1/system"), 503, "unavailable")
    assert body["missing"] == ["controller"]


class _Failing:
    """A backend whose services answer with one bus error code, or whose code raises."""

    def __init__(self, error: Exception) -> None:
        self.error = error

    # the console starts (its feed and metrics); the routes fail
    def watch_goals(self, listener):
        return lambda: None

    def telemetry(self) -> Telemetry:
        return Telemetry()

    def __getattr__(self, name: str):
        def call(*args, **kwargs):
            raise self.error

        return call


@pytest.mark.parametrize("error, status, code", [
    (BackendUnavailable("controller: handler_error: boom", code="handler_error"), 503,
     "handler_error"),
    (BackendUnavailable("planner: no answer"), 503, "unavailable"),
    (TimeoutError("base pose query"), 503, "timeout"),
    (RuntimeError("a bug"), 500, "internal"),
])
def test_backend_failures(error: Exception, status: int, code: str) -> None:
    client = TestClient(create_app(_Failing(error), TOKENS), raise_server_exceptions=False,
                        headers={"Authorization": f"Bearer {TOKENS.operator}"})
    body = _problem(client.get(GOALS), status, code)
    if status == 500:
        assert "a bug" not in body["detail"]  # the log says why, not the client


def test_the_openapi_document_declares_problems_and_the_package_version() -> None:
    spec = World().client.get("/openapi.json").json()
    assert spec["info"]["version"] == metadata.version("stereonav")
    errors = 0
    for path, item in spec["paths"].items():
        for method, operation in item.items():
            responses = operation["responses"]
            if path.startswith("/api/v1/"):
                assert {"401", "403", "503"} <= set(responses), (method, path)
            for status, response in responses.items():
                if int(status) >= 400:
                    errors += 1
                    assert list(response["content"]) == [PROBLEM_JSON], (method, path, status)
                    ref = response["content"][PROBLEM_JSON]["schema"]["$ref"]
                    name = ref.rsplit("/", 1)[-1]
                    assert set(spec["components"]["schemas"][name]["properties"]) >= MEMBERS
    assert errors > 50
    assert "HTTPValidationError" not in spec["components"]["schemas"]
    assert spec["paths"][GOALS]["post"]["responses"]["422"]["content"][PROBLEM_JSON][
        "schema"]["$ref"].endswith("/ValidationProblem")
