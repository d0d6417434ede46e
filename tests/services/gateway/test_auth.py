"""REST authorisation: 401 / 403 / 2xx for every route of the app and every role, the token file,
the token settings, the event-stream dependency, and tokens kept out of the logs.

The route table is the app's own (`app.routes`): a route added without a sample here, or
without authorisation, fails these tests.
"""

from __future__ import annotations

import logging
import os
import re
import stat
from dataclasses import dataclass

import numpy as np
import pytest
from fastapi import FastAPI

from services.gateway.auth import TOKEN_FILE, ApiTokens, Role, operator_token
from services.gateway.deps import SAFE_METHODS, StreamRoleDep
from services.gateway.main import API_V1, create_app
from shared.bus.schemas import StereoView
from shared.bus.session import ConfigError
from tests.services.gateway.test_gateway import (
    OPERATOR_TOKEN,
    TOKENS,
    VIEWER_TOKEN,
    TestClient,
    World,
    client_of,
)

#: routes anyone may call: the probes and the API's own documentation
OPEN_PATHS = {"/health", "/ready", "/docs", "/docs/oauth2-redirect", "/redoc", "/openapi.json",
              # the console's page (it asks for the token itself) and the scrapers' /metrics
              # (counts and timings only: README)
              "/", "/ui", "/metrics"}
#: a value for each path parameter, naming something the World has
PATH_SAMPLES = {"robot_id": "r1", "goal_id": "goal0", "job_id": "job0", "name": "map0"}
#: a valid body for each route that takes one
BODY_SAMPLES = {("POST", f"{API_V1}/goals"): {"robot_id": "r1", "target_node": 2},
                ("POST", f"{API_V1}/maps/teach"): {"robot_id": "r2", "name": "new-map",
                                                 "path": [[0.0, 0.0], [1.0, 0.0]]}}


def _world_with_a_goal() -> World:
    world = World()
    world.store.submit("r1", 1)  # goal0, queued: it can be read and cancelled
    world.backend.views["r1"] = StereoView(  # r1's camera can be looked at
        robot_id="r1", seq=0, stamp_s=0.0, left=np.zeros((8, 8), np.uint8),
        lines_px=np.zeros((0, 4), np.float32), lifted=np.zeros(0, bool))
    return world


@dataclass(frozen=True)
class Route:
    method: str
    path: str  #: the full path, /api/v1 included
    takes_body: bool


def app_routes() -> list[Route]:
    """Every (method, path) the app serves, as it routes them (FastAPI >= 0.16x nests the
    included routers, and `iter_route_contexts` flattens them; older ones list them flat)."""
    routes = create_app(World().backend, TOKENS).routes
    try:
        from fastapi.routing import iter_route_contexts
    except ImportError:
        flat = [(r.path, r.methods, r) for r in routes]
    else:
        flat = [(c.path, c.methods, c.original_route) for c in iter_route_contexts(routes)]
    return [Route(m, path, getattr(orig, "body_field", None) is not None)
            for path, methods, orig in flat for m in sorted(methods or ())]


#: the event stream never ends, so TestClient cannot read it: its roles are tested over a real
#: socket in tests/services/gateway/test_events.py (header and ?access_token=)
STREAM_PATHS = {f"{API_V1}/events"}


def _api_cases() -> list[Route]:
    cases = [r for r in app_routes() if r.path.startswith(API_V1) and r.path not in STREAM_PATHS]
    assert len(cases) >= 6, "the API's routes were not found"
    return cases


def _request(client: TestClient, route: Route):
    try:
        url = route.path.format(**{p: PATH_SAMPLES[p] for p in re.findall(r"{(\w+)}", route.path)})
    except KeyError as e:
        raise AssertionError(f"{route}: add a sample for {e} to PATH_SAMPLES") from None
    body = BODY_SAMPLES.get((route.method, route.path))
    if route.takes_body and body is None:
        raise AssertionError(f"{route}: add a body to BODY_SAMPLES")
    return client.request(route.method, url, json=body)


ROLES = {"none": None, "wrong": "not-the-token-0123456789abcdef", "viewer": VIEWER_TOKEN,
         "operator": OPERATOR_TOKEN}


@pytest.mark.parametrize("route", _api_cases(), ids=lambda r: f"{r.method} {r.path}")
@pytest.mark.parametrize("role", list(ROLES))
def test_every_api_route_by_role(route: Route, role: str) -> None:
    world = _world_with_a_goal()
    if route.path.endswith(("/pause", "/resume")):  # goal0 in the state the route acts on
        world.store.activate("r1")
        if route.path.endswith("/resume"):
            world.store.pause("goal0")
    before = [g.to_dict() for g in world.store.goals()]
    r = _request(client_of(world.backend, token=ROLES[role]), route)
    mutating = route.method not in SAFE_METHODS
    if role in ("none", "wrong"):
        assert r.status_code == 401, r.text
        assert r.headers["www-authenticate"].startswith("Bearer")
        assert "detail" in r.json()
    elif role == "viewer" and mutating:
        assert r.status_code == 403, r.text
        assert "read" in r.json()["detail"]
    else:
        assert 200 <= r.status_code < 300, r.text
    if role != "operator" or not mutating:  # refused and read-only calls change nothing
        assert [g.to_dict() for g in world.store.goals()] == before


def test_open_routes_need_no_token_and_nothing_else_is_open() -> None:
    client = client_of(World().backend, token=None)
    outside = {r.path for r in app_routes() if not r.path.startswith(API_V1)}
    assert outside <= OPEN_PATHS, f"routes outside {API_V1} that are not probes: {outside}"
    for path in ("/health", "/ready", "/docs", "/openapi.json"):
        assert client.get(path).status_code == 200, path


def test_openapi_declares_the_bearer_scheme_on_every_api_operation() -> None:
    spec = client_of(World().backend).get("/openapi.json").json()
    schemes = spec["components"]["securitySchemes"]
    assert [(s["type"], s["scheme"]) for s in schemes.values()] == [("http", "bearer")]
    name = next(iter(schemes))
    for path, ops in spec["paths"].items():
        for method, op in ops.items():
            if path.startswith(API_V1):
                assert op.get("security") == [{name: []}], (method, path)
                assert {"401", "403"} <= set(op["responses"]), (method, path)
            else:
                assert "security" not in op, (method, path)


def test_a_viewer_cannot_cancel_and_the_operator_can() -> None:
    world = _world_with_a_goal()
    viewer = client_of(world.backend, token=VIEWER_TOKEN)
    assert viewer.post(f"{API_V1}/goals/goal0/cancel").status_code == 403
    assert viewer.get(f"{API_V1}/goals/goal0").json()["state"] == "queued"
    r = client_of(world.backend).post(f"{API_V1}/goals/goal0/cancel")
    assert r.status_code == 200 and r.json()["state"] == "canceled"


@pytest.mark.parametrize("header", ["Bearer", "Bearer ", "Basic b3A6cGFzcw==", OPERATOR_TOKEN,
                                    f"Bearer {OPERATOR_TOKEN}x", f"Bearer {OPERATOR_TOKEN[:-1]}",
                                    "Bearer \u00e9\u00e8".encode("latin-1")])
def test_malformed_or_near_miss_authorization_is_401(header: str | bytes) -> None:
    client = client_of(World().backend, token=None)
    r = client.get(f"{API_V1}/robots", headers={"Authorization": header})
    assert r.status_code == 401 and r.headers["www-authenticate"].startswith("Bearer")


def test_only_the_stream_dependency_takes_a_query_token() -> None:
    client = client_of(World().backend, token=None)
    r = client.get(f"{API_V1}/robots", params={"access_token": OPERATOR_TOKEN})
    assert r.status_code == 401  # a token in a URL is for EventSource routes only

    app = FastAPI()
    app.state.tokens = TOKENS

    @app.get("/stream")
    def stream(role: StreamRoleDep) -> dict:
        return {"role": role.name}

    @app.post("/stream")
    def poke(role: StreamRoleDep) -> dict:
        return {"role": role.name}

    c = TestClient(app)
    assert c.get("/stream", params={"access_token": VIEWER_TOKEN}).json() == {"role": "VIEWER"}
    assert c.get("/stream", headers={"Authorization": f"Bearer {OPERATOR_TOKEN}"}).json() == \
        {"role": "OPERATOR"}
    assert c.get("/stream").status_code == 401
    assert c.get("/stream", params={"access_token": "nope-nope-nope-nope"}).status_code == 401
    assert c.post("/stream", params={"access_token": VIEWER_TOKEN}).status_code == 403


def test_tokens_never_reach_the_logs(caplog: pytest.LogCaptureFixture) -> None:
    world = _world_with_a_goal()
    with caplog.at_level(logging.DEBUG):
        for token in (OPERATOR_TOKEN, VIEWER_TOKEN, "wrong-token-0123456789abcdef"):
            c = client_of(world.backend, token=token)
            c.get(f"{API_V1}/goals")
            c.post(f"{API_V1}/goals", json={"robot_id": "r1", "target_node": 2})
    text = caplog.text + repr(TOKENS)
    for token in (OPERATOR_TOKEN, VIEWER_TOKEN, "wrong-token-0123456789abcdef"):
        assert token not in text


# -- settings and the token file -----------------------------------------------------------------


def test_role_of() -> None:
    assert TOKENS.role_of(OPERATOR_TOKEN) is Role.OPERATOR
    assert TOKENS.role_of(VIEWER_TOKEN) is Role.VIEWER
    assert TOKENS.role_of("") is None and TOKENS.role_of(OPERATOR_TOKEN + " ") is None
    assert ApiTokens(OPERATOR_TOKEN).role_of(VIEWER_TOKEN) is None  # no viewer configured


@pytest.mark.parametrize("operator, viewer, what", [
    ("short", None, "STEREONAV_API_TOKEN"),
    ("has a space in it, sixteen+", None, "STEREONAV_API_TOKEN"),
    (OPERATOR_TOKEN, "short", "STEREONAV_VIEWER_TOKEN"),
    (OPERATOR_TOKEN, OPERATOR_TOKEN, "must differ"),
])
def test_bad_tokens_are_refused_without_showing_them(operator, viewer, what) -> None:
    with pytest.raises(ConfigError, match=what) as e:
        ApiTokens(operator, viewer)
    assert operator not in str(e.value)


def test_tokens_from_env_prefer_the_variables(tmp_path) -> None:
    env = {"STEREONAV_STATE_DIR": str(tmp_path / "state"), "STEREONAV_API_TOKEN": OPERATOR_TOKEN,
           "STEREONAV_VIEWER_TOKEN": VIEWER_TOKEN}
    assert ApiTokens.from_env(env) == TOKENS
    assert not (tmp_path / "state").exists()  # a configured token makes no file


def test_operator_token_is_made_once_with_mode_0600(tmp_path) -> None:
    env = {"STEREONAV_STATE_DIR": str(tmp_path / "state")}
    token, path = operator_token(env)
    assert path == tmp_path / "state" / TOKEN_FILE
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert len(token) >= 32 and ApiTokens(token).role_of(token) is Role.OPERATOR
    assert operator_token(env) == (token, path)  # kept: the second start reads it back
    assert ApiTokens.from_env(env).operator == token
    assert [p.name for p in path.parent.iterdir()] == [TOKEN_FILE]  # no temporary left


def test_operator_token_file_readable_by_others_is_refused(tmp_path) -> None:
    env = {"STEREONAV_STATE_DIR": str(tmp_path)}
    _, path = operator_token(env)
    os.chmod(path, 0o644)
    with pytest.raises(ConfigError, match="chmod 600"):
        operator_token(env)
    os.chmod(path, 0o600)
    path.write_text("x\n")
    with pytest.raises(ConfigError, match=str(path)):
        operator_token(env)
