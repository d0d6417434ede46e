"""GET /api/v1/traffic (issue #26): who holds what and who waits for whom, from the
controller's reservation table, in process and over the bus."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

from fastapi.testclient import TestClient

from services.common.goals.store import GoalStore
from services.common.telemetry import TRAFFIC_WAIT_BOUNDS_S, DurationHistogram
from services.controller.traffic import FleetTraffic, TrafficParams
from services.gateway.backend import Telemetry
from services.gateway.events import EventHub
from services.gateway.live import LiveFeed
from services.gateway.main import create_app
from services.gateway.metrics import GatewayMetrics
from services.gateway.zenoh_backend import ZenohBackend
from shared.bus.schemas import MetricsReport
from shared.method.traffic import TrafficGraph
from tests.services.gateway.test_gateway import AS_OPERATOR, TOKENS, client_of
from tests.services.gateway.test_gateway import MAP as GATEWAY_MAP
from tests.services.gateway.test_metrics import scrape, value
from tests.support.in_process_backend import InProcessBackend
from tests.support.scripted_system import ROBOT, System

API = "/api/v1"


def waiting_fleet(wait_times: DurationHistogram | None = None) -> FleetTraffic:
    """r1 on node 1, r2 on node 0 refused the edge to it."""
    traffic = FleetTraffic(TrafficGraph({0: (0.0, 0.0), 1: (2.0, 0.0), 2: (4.0, 0.0)},
                                        [(0, 1), (1, 2)], 0.36), GoalStore(), TrafficParams(),
                           alive=lambda r: True, wait_times=wait_times)
    traffic.passed("r1", 1)
    traffic.passed("r2", 0)
    assert not traffic.table.request("r2", [0, 1], 0.0).granted
    return traffic


def test_traffic_shows_holds_and_waits() -> None:
    traffic = waiting_fleet()
    backend = InProcessBackend(GoalStore(), GATEWAY_MAP, {}, traffic=traffic.to_wire)
    with client_of(backend) as client:
        r = client.get(f"{API}/traffic")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["enabled"] is True and body["deadlock"] == []
    assert [(h["robot_id"], h["nodes"], h["resources"]) for h in body["holds"]] == [
        ("r1", [1], ["node 1"]), ("r2", [0], ["node 0"])]
    assert body["waits"] == [{"robot_id": "r2", "waits_for": ["r1"]}]


def test_traffic_metrics() -> None:
    waits = DurationHistogram("traffic_wait", TRAFFIC_WAIT_BOUNDS_S)
    traffic = waiting_fleet(waits)
    waits.observe(0.3)
    waits.observe(45.0)
    traffic.waits_total = 2
    telemetry = Telemetry(reports=(MetricsReport(service="controller", instance="c",
                                                 histograms=(waits.snapshot(),)),))
    backend = InProcessBackend(GoalStore(), GATEWAY_MAP, {}, telemetry=lambda: telemetry,
                               traffic=traffic.to_wire)
    m = scrape(TestClient(create_app(backend, TOKENS), headers=AS_OPERATOR))
    tw = "stereonav_traffic_waits"
    assert value(m, tw, f"{tw}_total") == 2
    held = "stereonav_traffic_reservations"
    assert value(m, held, held) == 2  # node 1 and node 0
    waiting = "stereonav_traffic_waiting_robots"
    assert value(m, waiting, waiting) == 1
    ws = "stereonav_traffic_wait_seconds"
    assert [value(m, ws, f"{ws}_bucket", le=le) for le in ("0.5", "30.0", "60.0")] == [1, 1, 2]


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


def test_traffic_events_on_the_stream_when_the_table_changes() -> None:
    traffic = waiting_fleet()
    backend = InProcessBackend(GoalStore(), GATEWAY_MAP, {}, traffic=traffic.to_wire)
    hub = EventHub(buffer_size=10, first_id=1)
    feed = LiveFeed(backend, hub, GatewayMetrics(backend.telemetry))
    try:
        assert feed.poll_traffic()
        assert not feed.poll_traffic()  # nothing changed (the leases aged, that is all)
        traffic.passed("r1", 2)  # r1 moves on: a change
        assert feed.poll_traffic()
        loop = asyncio.new_event_loop()
        try:
            sub = hub.subscribe(loop, last_event_id=0)
            events = loop.run_until_complete(sub.next_batch(0.05))
        finally:
            loop.close()
        assert [e.kind for e in events] == ["traffic", "traffic"]
        last = json.loads(events[-1].data)
        assert [(h["robot_id"], h["nodes"]) for h in last["holds"]] == [("r1", [2]),
                                                                       ("r2", [0])]
    finally:
        feed.close()
    off = LiveFeed(InProcessBackend(GoalStore(), GATEWAY_MAP, {}), hub,
                   GatewayMetrics(backend.telemetry))
    try:
        assert not off.poll_traffic()  # traffic control off: no events
    finally:
        off.close()
