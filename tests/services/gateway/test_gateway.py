"""Gateway REST API against InProcessBackend + a real GoalStore (TestClient, no network)."""

from __future__ import annotations

import dataclasses
import itertools
import warnings

import numpy as np
import pytest

from services.common.goals.model import GoalErrorCode, Residual
from services.common.goals.store import GoalStore
from services.gateway.auth import ApiTokens
from services.gateway.backend import (
    REQUIRED_SERVICES,
    BackendUnavailable,
    Conflict,
    FloorPlanInfo,
    MapInfo,
    NotFound,
)
from services.gateway.main import create_app
from shared.bus.map_schemas import StoredMap, StoredMapList, TeachRequest, TeachStatus
from shared.method.geometry import Pose2D
from tests.support.in_process_backend import InProcessBackend, RobotSnapshot

with warnings.catch_warnings():  # starlette's note that it prefers httpx2 over httpx
    warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")
    from fastapi.testclient import TestClient

GOALS = "/api/v1/goals"
SYSTEM = "/api/v1/system"
OPERATOR_TOKEN = "operator-token-for-tests-0123456789"
VIEWER_TOKEN = "viewer-token-for-tests-0123456789"
TOKENS = ApiTokens(OPERATOR_TOKEN, VIEWER_TOKEN)
AS_OPERATOR = {"Authorization": f"Bearer {OPERATOR_TOKEN}"}


def client_of(backend, token: str | None = OPERATOR_TOKEN, **app_kwargs) -> TestClient:
    """A TestClient of the app over ``backend`` sending ``token`` (None: no token)."""
    headers = {} if token is None else {"Authorization": f"Bearer {token}"}
    return TestClient(create_app(backend, TOKENS, **app_kwargs), headers=headers)


FLOORPLAN = FloorPlanInfo(world_seed=0, bounds_m=(0.0, 0.0, 4.0, 4.0),
                          walls_m=np.array([[[0.0, 0.0], [4.0, 0.0]]]),
                          furniture_m=np.zeros((0, 2, 2)))
MAP = MapInfo.build(nodes=[(0, 0.0, 0.0), (1, 2.0, 0.0), (2, 2.0, 3.5)], edges=[(0, 1), (1, 2)])


class ScriptedMaps:
    """Stored maps as the controller and planner would answer (the gateway's side only; the
    real ones: tests/services/controller/test_teach.py): job0 teaching map0 with r1, map0 stored."""

    def __init__(self) -> None:
        self.jobs = {"job0": TeachStatus(job_id="job0", robot_id="r1", name="map0",
                                         world_seed=0, state="running", nodes_total=72)}
        self.maps = {"map0": StoredMap(name="map0", n_nodes=72, n_edges=90)}
        self.active: str | None = None

    def teach_map(self, req: TeachRequest) -> TeachStatus:
        if any(j.state == "running" and j.robot_id == req.robot_id for j in self.jobs.values()):
            raise Conflict(f"robot {req.robot_id!r} is teaching")
        job = TeachStatus(job_id=f"job{len(self.jobs)}", robot_id=req.robot_id, name=req.name,
                          world_seed=req.world_seed or 0, state="running",
                          nodes_total=req.n_nodes or 72)
        self.jobs[job.job_id] = job
        return job

    def teach_job(self, job_id: str) -> TeachStatus:
        if job_id not in self.jobs:
            raise NotFound(f"unknown teach job {job_id!r}")
        return self.jobs[job_id]

    def cancel_teach(self, job_id: str) -> TeachStatus:
        job = self.teach_job(job_id)
        if job.state != "running":
            raise Conflict(f"teach job {job_id} is {job.state}")
        self.jobs[job_id] = dataclasses.replace(job, state="canceled")
        return self.jobs[job_id]

    def stored_maps(self) -> StoredMapList:
        return StoredMapList(maps=tuple(dataclasses.replace(m, active=m.name == self.active)
                                        for m in self.maps.values()), active=self.active)

    def activate_map(self, name: str) -> StoredMap:
        if name not in self.maps:
            raise NotFound(f"no stored map {name!r}")
        self.active = name
        return dataclasses.replace(self.maps[name], active=True)


class World:
    """The components a gateway test drives: store, robot poses, service presence."""

    def __init__(self) -> None:
        ids = (f"goal{i}" for i in itertools.count())
        self.store = GoalStore(clock=itertools.count(100.0).__next__, id_factory=ids.__next__)
        self.poses = {
            "r1": RobotSnapshot(Pose2D(0.5, -1.0, 0.25), 0),
            "r2": RobotSnapshot(Pose2D(2.0, 0.0, 0.0)),
        }
        self.services = dict.fromkeys(REQUIRED_SERVICES, 1)
        robots = {rid: (lambda rid=rid: self.poses[rid]) for rid in self.poses}
        self.maps = ScriptedMaps()
        self.backend = InProcessBackend(self.store, MAP, robots, readiness=lambda: self.services,
                                        floorplan=FLOORPLAN, maps=self.maps)
        self.client = client_of(self.backend)

    def submit(self, robot_id: str = "r1", target_node: int = 2) -> dict:
        r = self.client.post(GOALS, json={"robot_id": robot_id, "target_node": target_node})
        assert r.status_code == 202, r.text
        return r.json()


@pytest.fixture
def world() -> World:
    return World()


# -- health --------------------------------------------------------------------------------------


def test_health(world: World) -> None:
    world.services.clear()  # liveness does not depend on the backend
    r = world.client.get("/health")
    assert r.status_code == 200 and r.json() == {"status": "ok"}


def test_ready_is_the_gateways_own(world: World) -> None:
    probe = client_of(world.backend, token=None)  # a probe needs no token
    del world.services["recognition"]  # a system without workers: the gateway still serves
    assert probe.get("/ready").json() == {"ready": True, "controller": 1}
    world.services["controller"] = 0
    r = probe.get("/ready")
    assert r.status_code == 503 and r.json()["ready"] is False


def test_system_when_all_present(world: World) -> None:
    world.services["recognition"] = 3
    assert client_of(world.backend, token=None).get(SYSTEM).status_code == 401
    r = world.client.get(SYSTEM)
    assert r.status_code == 200
    assert r.json() == {"ready": True, "services": world.services,
                        "expected": dict.fromkeys(REQUIRED_SERVICES, 1), "missing": [],
                        "gone": {}}
    assert r.json()["services"]["recognition"] == 3


def test_system_503_names_what_is_missing(world: World) -> None:
    world.services["controller"] = 0
    del world.services["recognition"]  # no worker reported at all
    r = world.client.get(SYSTEM)
    assert r.status_code == 503
    body = r.json()
    assert body["ready"] is False
    assert body["missing"] == ["controller", "recognition"]
    assert "controller (0 of 1)" in body["detail"] and "recognition (0 of 1)" in body["detail"]


def test_system_counts_instances_against_the_expected(world: World) -> None:
    client = client_of(world.backend, expected={"recognition": 3, "base": 2})
    world.services.update(recognition=2, base=2)
    r = client.get(SYSTEM)
    assert r.status_code == 503 and r.json()["missing"] == ["recognition"]
    assert r.json()["services"]["recognition"] == 2
    assert "recognition (2 of 3)" in r.json()["detail"]
    world.services["recognition"] = 3
    r = client.get(SYSTEM)
    assert r.status_code == 200 and r.json()["expected"]["recognition"] == 3
    world.services["base"] = 1
    assert client.get(SYSTEM).json()["missing"] == ["base"]


# -- robots and map ------------------------------------------------------------------------------


def test_robots_list_and_one(world: World) -> None:
    r = world.client.get("/api/v1/robots")
    assert r.status_code == 200
    body = r.json()
    assert body["count"] == 2 and [x["robot_id"] for x in body["data"]] == ["r1", "r2"]
    r1 = world.client.get("/api/v1/robots/r1").json()
    assert r1 == {
        "robot_id": "r1",
        "state": "idle",
        "current_node": 0,
        "pose": {"x_m": 0.5, "y_m": -1.0, "theta_rad": 0.25},
        "localisation": None,
    }
    world.submit("r1")
    world.store.activate("r1")
    assert world.client.get("/api/v1/robots/r1").json()["state"] == "navigating"
    assert world.client.get("/api/v1/robots/r2").json()["current_node"] is None


def test_localize_a_robot(world: World) -> None:
    """POST /robots/{id}/localize: 202 and the robot `localizing`; 404 for an unknown robot,
    409 while it drives a goal (a queued one waits for the relocalisation)."""
    world.submit("r1")  # queued: relocalisation goes first
    r = world.client.post("/api/v1/robots/r1/localize")
    assert r.status_code == 202, r.text
    assert r.json()["state"] == "localizing"
    assert r.json()["localisation"] == {"state": "localizing", "node": None, "view": None,
                                        "confidence": 0.0, "error": None}
    assert world.client.get("/api/v1/robots/r1").json()["state"] == "localizing"
    assert world.client.post("/api/v1/robots/nobody/localize").status_code == 404
    world.store.activate("r1")
    r = world.client.post("/api/v1/robots/r1/localize")
    assert r.status_code == 409 and "navigating" in r.json()["detail"]
    assert world.client.get("/api/v1/robots/r1").json()["state"] == "navigating"


@pytest.mark.parametrize("robot_id, status", [("nobody", 404), ("r 1", 422), ("x" * 65, 422)])
def test_robot_bad_ids(world: World, robot_id: str, status: int) -> None:
    r = world.client.get(f"/api/v1/robots/{robot_id}")
    assert r.status_code == status
    assert "detail" in r.json()


def test_map(world: World) -> None:
    r = world.client.get("/api/v1/map")
    assert r.status_code == 200
    assert r.json() == {
        "nodes": [
            {"id": 0, "x_m": 0.0, "y_m": 0.0},
            {"id": 1, "x_m": 2.0, "y_m": 0.0},
            {"id": 2, "x_m": 2.0, "y_m": 3.5},
        ],
        "edges": [{"a": 0, "b": 1}, {"a": 1, "b": 2}],
    }


def test_map_rejects_edges_to_unknown_nodes() -> None:
    with pytest.raises(ValueError):
        MapInfo.build([(0, 0.0, 0.0)], [(0, 5)])
    with pytest.raises(ValueError):
        MapInfo.build([(0, 0.0, 0.0), (0, 1.0, 1.0)], [])


# -- goals ---------------------------------------------------------------------------------------


def test_submit_goal_202_and_read_back(world: World) -> None:
    g = world.submit("r1", 2)
    assert g["goal_id"] == "goal0" and g["state"] == "queued"
    assert (g["robot_id"], g["target_node"], g["path"], g["error"]) == ("r1", 2, [], None)
    assert g["created_at"] == g["updated_at"] == 100.0
    r = world.client.get(f"{GOALS}/goal0")
    assert r.status_code == 200 and r.json() == g


def test_goal_feedback_is_visible(world: World) -> None:
    g = world.submit("r1", 2)
    world.store.activate("r1")
    world.store.update_feedback(
        g["goal_id"], path=[0, 1, 2], current_node=1, next_node=2, nodes_remaining=1,
        distance_remaining_m=3.5, eta_s=9.0, residual=Residual(1, 6.5, -3.0, 0.4),
    )  # fmt: skip
    body = world.client.get(f"{GOALS}/{g['goal_id']}").json()
    assert body["state"] == "active" and body["path"] == [0, 1, 2]
    assert (body["current_node"], body["next_node"], body["nodes_remaining"]) == (1, 2, 1)
    assert body["distance_remaining_m"] == 3.5 and body["eta_s"] == 9.0
    assert body["residuals"] == [{"node": 1, "dx_cm": 6.5, "dy_cm": -3.0, "dtheta_deg": 0.4}]
    world.store.fail(g["goal_id"], GoalErrorCode.NODE_NOT_REACHED, "lost at node 2")
    body = world.client.get(f"{GOALS}/{g['goal_id']}").json()
    assert body["state"] == "failed"
    assert body["error"] == {"code": "node_not_reached", "message": "lost at node 2"}


def test_queued_and_active_ordering_per_robot(world: World) -> None:
    a, b = world.submit("r1", 1), world.submit("r1", 2)
    c = world.submit("r2", 0)
    assert world.store.activate("r1").goal_id == a["goal_id"]
    assert world.store.activate("r2").goal_id == c["goal_id"]
    states = {g["goal_id"]: g["state"] for g in world.client.get(GOALS).json()["data"]}
    assert states == {a["goal_id"]: "active", b["goal_id"]: "queued", c["goal_id"]: "active"}
    world.store.succeed(a["goal_id"])
    assert world.store.activate("r1").goal_id == b["goal_id"]


def test_goal_filters(world: World) -> None:
    a, b = world.submit("r1", 1), world.submit("r1", 2)
    c = world.submit("r2", 0)
    world.store.activate("r1")
    world.client.post(f"{GOALS}/{c['goal_id']}/cancel")

    def ids(query: str) -> list[str]:
        r = world.client.get(f"{GOALS}{query}")
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["count"] == len(body["data"]) and body["next_cursor"] is None
        return [g["goal_id"] for g in body["data"]]

    assert ids("") == [c["goal_id"], b["goal_id"], a["goal_id"]]  # newest first
    assert ids("?order=oldest") == [a["goal_id"], b["goal_id"], c["goal_id"]]
    assert ids("?robot_id=r1&order=oldest") == [a["goal_id"], b["goal_id"]]
    assert ids("?state=queued") == [b["goal_id"]]
    assert ids("?state=canceled&robot_id=r2") == [c["goal_id"]]
    assert ids("?state=active&robot_id=r2") == []
    assert ids("?robot_id=nobody") == []
    for bad in ("?state=bogus", "?state=", "?robot_id=a%20b"):
        assert world.client.get(f"{GOALS}{bad}").status_code == 422


def test_goal_pages_newest_first_with_a_cursor(world: World) -> None:
    ids = [world.submit("r1" if k % 2 else "r2", k % 3)["goal_id"] for k in range(7)]
    first = world.client.get(GOALS, params={"limit": 3}).json()
    assert [g["goal_id"] for g in first["data"]] == ids[::-1][:3]
    assert first["count"] == 7 and first["next_cursor"]
    world.submit("r1", 0)  # a newer goal does not shift the next pages
    seen = [g["goal_id"] for g in first["data"]]
    cursor = first["next_cursor"]
    while cursor:
        page = world.client.get(GOALS, params={"limit": 3, "cursor": cursor}).json()
        seen += [g["goal_id"] for g in page["data"]]
        cursor = page["next_cursor"]
    assert seen == ids[::-1]
    oldest = world.client.get(GOALS, params={"robot_id": "r1", "order": "oldest", "limit": 2})
    assert [g["goal_id"] for g in oldest.json()["data"]] == ids[1:4:2]
    for bad in ({"limit": 0}, {"limit": 501}, {"limit": "x"}, {"cursor": "-3"},
                {"cursor": "1" * 19}, {"cursor": ""}, {"order": "random"}):
        r = world.client.get(GOALS, params=bad)
        assert r.status_code == 422, (bad, r.text)


def test_idempotency_key_returns_the_first_goal_and_409_for_another_body(world: World) -> None:
    body = {"robot_id": "r1", "target_node": 2}
    key = {"Idempotency-Key": "retry-me-7f3a"}
    first = world.client.post(GOALS, json=body, headers=key)
    assert first.status_code == 202
    world.store.activate("r1")
    again = world.client.post(GOALS, json={"target_node": 2, "robot_id": "r1"}, headers=key)
    assert again.status_code == 202
    assert again.json()["goal_id"] == first.json()["goal_id"]
    assert again.json()["state"] == "active"  # the goal as it is now
    assert len(world.store.goals()) == 1
    other = world.client.post(GOALS, json={"robot_id": "r1", "target_node": 1}, headers=key)
    assert other.status_code == 409 and "Idempotency-Key" in other.json()["detail"]
    assert world.client.post(GOALS, json=body).json()["goal_id"] != first.json()["goal_id"]
    for bad in (b"", b"x" * 256, "café".encode(), b"tab\tin"):
        r = world.client.post(GOALS, json=body, headers={"Idempotency-Key": bad})
        assert r.status_code == 422, (bad, r.text)
    assert len(world.store.goals()) == 2


def test_cancel_queued_then_twice_409(world: World) -> None:
    g = world.submit("r1", 1)
    r = world.client.post(f"{GOALS}/{g['goal_id']}/cancel")
    assert r.status_code == 200
    assert r.json()["state"] == "canceled" and r.json()["error"]["code"] == "canceled"
    r = world.client.post(f"{GOALS}/{g['goal_id']}/cancel")
    assert r.status_code == 409 and "canceled" in r.json()["detail"]


def test_cancel_active_frees_robot_and_final_goal_409(world: World) -> None:
    a, b = world.submit("r1", 1), world.submit("r1", 2)
    world.store.activate("r1")
    assert world.client.post(f"{GOALS}/{a['goal_id']}/cancel").json()["state"] == "canceled"
    assert world.store.active("r1") is None
    assert world.store.activate("r1").goal_id == b["goal_id"]
    world.store.succeed(b["goal_id"])
    r = world.client.post(f"{GOALS}/{b['goal_id']}/cancel")
    assert r.status_code == 409 and "succeeded" in r.json()["detail"]


@pytest.mark.parametrize("method, url, allow", [
    ("DELETE", GOALS, "GET, POST"), ("PUT", f"{GOALS}/g1", "GET"),
    ("GET", f"{GOALS}/g1/cancel", "POST"), ("POST", "/health", "GET"),
])
def test_405_names_every_allowed_method(world: World, method: str, url: str, allow: str) -> None:
    # GET and POST /goals are two routes: Starlette's own 405 named only the first one's method
    r = world.client.request(method, url)
    assert r.status_code == 405 and r.headers["allow"] == allow
def test_pause_and_resume_over_rest_with_409s_and_404s(world: World) -> None:
    a, b = world.submit("r1", 1), world.submit("r1", 2)
    pause, resume = f"{GOALS}/{a['goal_id']}/pause", f"{GOALS}/{a['goal_id']}/resume"
    r = world.client.post(pause)  # a queued goal does not pause
    assert r.status_code == 409 and "queued" in r.json()["detail"]
    world.store.activate("r1")
    r = world.client.post(resume)  # nor does an active one resume
    assert r.status_code == 409 and "it is active" in r.json()["detail"]
    r = world.client.post(pause)
    assert r.status_code == 200 and r.json()["state"] == "paused"
    assert world.client.get(f"{GOALS}/{a['goal_id']}").json()["state"] == "paused"
    assert world.client.post(pause).status_code == 409  # paused twice
    assert world.store.wait_for_work("r1", timeout=0.05) is None  # b waits behind it
    assert world.client.get(f"{GOALS}/{b['goal_id']}").json()["state"] == "queued"
    r = world.client.post(resume)
    assert r.status_code == 200 and r.json()["state"] == "active"
    world.store.succeed(a["goal_id"])
    for url in (pause, resume):  # from a final state
        r = world.client.post(url)
        assert r.status_code == 409 and "succeeded" in r.json()["detail"]
    for url in (f"{GOALS}/deadbeef/pause", f"{GOALS}/deadbeef/resume"):
        r = world.client.post(url)
        assert r.status_code == 404 and "deadbeef" in r.json()["detail"]
    assert world.client.post(f"{GOALS}/a%2Fb/pause").status_code in (404, 422)


def test_a_paused_goal_cancels(world: World) -> None:
    a = world.submit("r1", 1)
    world.store.activate("r1")
    world.client.post(f"{GOALS}/{a['goal_id']}/pause")
    r = world.client.post(f"{GOALS}/{a['goal_id']}/cancel")
    assert r.status_code == 200 and r.json()["state"] == "canceled"


def test_unknown_goal_404(world: World) -> None:
    assert world.client.get(f"{GOALS}/deadbeef").status_code == 404
    r = world.client.post(f"{GOALS}/deadbeef/cancel")
    assert r.status_code == 404 and "deadbeef" in r.json()["detail"]


# -- bad input: never a 500 ----------------------------------------------------------------------

JSON = {"content-type": "application/json"}


@pytest.mark.parametrize(
    "kwargs, status",
    [
        (dict(content=b"{not json", headers=JSON), 422),
        (
            dict(
                content=b'{"robot_id": "r1", "target_node": 1}',
                headers={"content-type": "text/plain"},
            ),
            422,
        ),
        (dict(content=b"", headers=JSON), 422),
        (dict(content=b"\xb1I\xff\x07\xe0", headers=JSON), 400),  # not UTF-8: documented 400
        (dict(json=[1, 2]), 422),
        (dict(json={"robot_id": "r1"}), 422),
        (dict(json={"target_node": 1}), 422),
        (dict(json={"robot_id": "r1", "target_node": "1"}), 422),
        (dict(json={"robot_id": "r1", "target_node": "one"}), 422),
        (dict(json={"robot_id": "r1", "target_node": 1.5}), 422),
        # Python's JSON parser takes these: the 422 must still serialise (never a 500)
        (dict(content=b'{"robot_id": "r1", "target_node": Infinity}', headers=JSON), 422),
        (dict(content=b'{"robot_id": "r1", "target_node": NaN}', headers=JSON), 422),
        (dict(content=b'{"robot_id": NaN, "target_node": 1}', headers=JSON), 422),
        (dict(json={"robot_id": "r1", "target_node": 2.0**70}), 422),
        (dict(json={"robot_id": "r1", "target_node": True}), 422),
        (dict(json={"robot_id": "r1", "target_node": None}), 422),
        (dict(json={"robot_id": "r1", "target_node": -1}), 422),
        (dict(json={"robot_id": "r1", "target_node": 2**70}), 422),
        (dict(json={"robot_id": 7, "target_node": 1}), 422),
        (dict(json={"robot_id": "", "target_node": 1}), 422),
        (dict(json={"robot_id": "r/1", "target_node": 1}), 422),
        (dict(json={"robot_id": "r1\n", "target_node": 1}), 422),
        (dict(json={"robot_id": "r" * 65, "target_node": 1}), 422),
        (dict(json={"robot_id": "r1", "target_node": 1, "priority": 3}), 422),
        (dict(json={"robot_id": "nobody", "target_node": 1}), 404),
        (dict(json={"robot_id": "r1", "target_node": 99}), 404),
    ],
)
def test_submit_bad_input(world: World, kwargs: dict, status: int) -> None:
    r = world.client.post(GOALS, **kwargs)
    assert r.status_code == status, r.text
    assert "detail" in r.json()
    assert world.store.goals() == []


def test_an_integral_json_number_is_an_integer(world: World) -> None:
    # JSON Schema (and so the OpenAPI) counts 2.0 as an integer
    r = world.client.post(GOALS, json={"robot_id": "r1", "target_node": 2.0})
    assert r.status_code == 202 and r.json()["target_node"] == 2


def test_unknown_robot_and_node_messages(world: World) -> None:
    r = world.client.post(GOALS, json={"robot_id": "nobody", "target_node": 1})
    assert "robot" in r.json()["detail"] and "nobody" in r.json()["detail"]
    r = world.client.post(GOALS, json={"robot_id": "r1", "target_node": 99})
    assert "node" in r.json()["detail"] and "99" in r.json()["detail"]


# -- backend unavailable -------------------------------------------------------------------------


class DeadBackend:
    """Every call times out, as a bus backend does when the services are gone."""

    def __getattr__(self, name: str):
        def call(*args, **kwargs):
            raise BackendUnavailable(f"{name}: planner did not answer within 2.0 s")

        return call


@pytest.mark.parametrize(
    "method, url, body",
    [
        ("GET", "/ready", None),
        ("GET", SYSTEM, None),
        ("GET", "/api/v1/robots", None),
        ("GET", "/api/v1/robots/r1", None),
        ("GET", "/api/v1/map", None),
        ("GET", "/api/v1/map/floorplan", None),
        ("GET", GOALS, None),
        ("GET", f"{GOALS}/g1", None),
        ("POST", GOALS, {"robot_id": "r1", "target_node": 1}),
        ("POST", f"{GOALS}/g1/cancel", None),
    ],
)
def test_backend_unavailable_503(method: str, url: str, body: dict | None) -> None:
    client = client_of(DeadBackend())
    r = client.request(method, url, json=body)
    assert r.status_code == 503
    assert r.json()["detail"].startswith("backend unavailable:")
    assert "did not answer" in r.json()["detail"]
    assert client.get("/health").status_code == 200


def test_robot_provider_timeout_is_503(world: World) -> None:
    def gone() -> RobotSnapshot:
        raise TimeoutError("base pose query")

    backend = InProcessBackend(world.store, MAP, {"r1": gone})
    r = client_of(backend).get("/api/v1/robots/r1")
    assert r.status_code == 503 and "base pose query" in r.json()["detail"]


# -- docs ----------------------------------------------------------------------------------------


def test_openapi_and_docs(world: World) -> None:
    assert world.client.get("/docs").status_code == 200
    spec = world.client.get("/openapi.json").json()
    for path in (
        "/health",
        "/ready",
        SYSTEM,
        "/api/v1/robots",
        "/api/v1/robots/{robot_id}",
        "/api/v1/map",
        GOALS,
        f"{GOALS}/{{goal_id}}",
        f"{GOALS}/{{goal_id}}/cancel",
    ):
        assert path in spec["paths"], path
    assert {"202", "400", "409", "422"} <= set(spec["paths"][GOALS]["post"]["responses"])
    headers = [p for p in spec["paths"][GOALS]["post"]["parameters"] if p["in"] == "header"]
    assert [p["name"] for p in headers] == ["Idempotency-Key"]
    query = {p["name"] for p in spec["paths"][GOALS]["get"]["parameters"]}
    assert query == {"state", "robot_id", "limit", "cursor", "order"}
    assert "409" in spec["paths"][f"{GOALS}/{{goal_id}}/cancel"]["post"]["responses"]
    for action in ("pause", "resume"):
        responses = spec["paths"][f"{GOALS}/{{goal_id}}/{action}"]["post"]["responses"]
        assert {"200", "404", "409", "422"} <= set(responses), action
    states = spec["components"]["schemas"]["GoalState"]["enum"]
    assert "paused" in states


def test_waypoints_goal_over_rest(world: World) -> None:
    r = world.client.post(GOALS, json={"robot_id": "r1", "waypoints": [2, 0, 1]})
    assert r.status_code == 202, r.text
    g = r.json()
    assert (g["target_node"], g["waypoints"]) == (1, [2, 0, 1])
    assert (g["waypoint_index"], g["next_waypoint"]) == (0, 2)
    world.store.activate("r1")
    world.store.update_feedback(g["goal_id"], waypoint_index=2)
    g = world.client.get(f"{GOALS}/{g['goal_id']}").json()
    assert (g["waypoint_index"], g["next_waypoint"]) == (2, 1)
    plain = world.submit("r2", 1)
    assert (plain["waypoints"], plain["waypoint_index"], plain["next_waypoint"]) == (
        [], None, None)


@pytest.mark.parametrize("body", [
    {"robot_id": "r1", "target_node": 1, "waypoints": [1]},  # both
    {"robot_id": "r1"},  # neither
    {"robot_id": "r1", "waypoints": []},
    {"robot_id": "r1", "waypoints": [1, -1]},
    {"robot_id": "r1", "waypoints": [1, "2"]},
    {"robot_id": "r1", "waypoints": list(range(101))},
    {"robot_id": "r1", "waypoints": 1},
])
def test_waypoints_bad_bodies_are_422(world: World, body: dict) -> None:
    r = world.client.post(GOALS, json=body)
    assert r.status_code == 422, r.text
    assert world.store.goals() == []


def test_waypoints_unknown_node_is_404(world: World) -> None:
    r = world.client.post(GOALS, json={"robot_id": "r1", "waypoints": [1, 7, 2]})
    assert r.status_code == 404 and "unknown node 7" in r.json()["detail"]
    assert world.store.goals() == []
