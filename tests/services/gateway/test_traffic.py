"""GET /api/v1/traffic (issue #26): who holds what and who waits for whom, from the
controller's reservation table, in process and over the bus."""

from __future__ import annotations

from pathlib import Path

from services.common.goals.store import GoalStore
from services.controller.traffic import FleetTraffic, TrafficParams
from services.gateway.zenoh_backend import ZenohBackend
from shared.method.traffic import TrafficGraph
from tests.services.gateway.test_gateway import MAP as GATEWAY_MAP
from tests.services.gateway.test_gateway import client_of
from tests.support.in_process_backend import InProcessBackend
from tests.support.scripted_system import ROBOT, System

API = "/api/v1"


def test_traffic_shows_holds_and_waits() -> None:
    traffic = FleetTraffic(TrafficGraph({0: (0.0, 0.0), 1: (2.0, 0.0), 2: (4.0, 0.0)},
                                        [(0, 1), (1, 2)], 0.36), GoalStore(), TrafficParams(),
                           alive=lambda r: True)
    traffic.passed("r1", 1)
    traffic.passed("r2", 0)
    assert not traffic.table.request("r2", [0, 1], 0.0).granted
    backend = InProcessBackend(GoalStore(), GATEWAY_MAP, {}, traffic=traffic.to_wire)
    with client_of(backend) as client:
        r = client.get(f"{API}/traffic")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["enabled"] is True and body["deadlock"] == []
    assert [(h["robot_id"], h["nodes"], h["resources"]) for h in body["holds"]] == [
        ("r1", [1], ["node 1"]), ("r2", [0], ["node 0"])]
    assert body["waits"] == [{"robot_id": "r2", "waits_for": ["r1"]}]


def test_traffic_off_says_so() -> None:
    with client_of(InProcessBackend(GoalStore(), GATEWAY_MAP, {})) as client:
        body = client.get(f"{API}/traffic").json()
    assert body["enabled"] is False and body["holds"] == []


def test_traffic_over_the_bus_after_a_goal(tmp_path: Path) -> None:
    system = System(tmp_path)
    backend = ZenohBackend(system.client, timeout_s=5.0)
    try:
        goal = system.submit(2)
        system.status.wait(goal.goal_id, "succeeded")
        with client_of(backend) as client:
            body = client.get(f"{API}/traffic").json()
        assert body["enabled"] is True
        assert [(h["robot_id"], h["nodes"]) for h in body["holds"]] == [(ROBOT, [2])]
        assert body["waits_total"] == 0
    finally:
        backend.close()
        system.close()
