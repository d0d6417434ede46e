"""The gateway over the bus: ZenohBackend behind the REST routes, and the gateway process.

The system behind it is the one of test_controller: the real planner and controller, a
scripted robot and scripted recognition workers, on an embedded loopback router.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import threading
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from services.common import declare_service_token
from services.gateway.__main__ import GatewaySettings
from services.gateway.zenoh_backend import ZenohBackend
from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.schemas import MetricsReport, Odometry
from shared.bus.session import ConfigError, free_tcp_port, open_session, start_router
from tests.services.gateway.test_gateway import OPERATOR_TOKEN, client_of
from tests.support.scripted_system import MAP, ROBOT, System
from tests.support.service_harness import (
    GARBAGE,
    REPO,
    WAIT_S,
    child_env,
    run_service,
    service_process,
)
from tests.support.wait import wait_until

API = "/api/v1"


@pytest.fixture
def gateway(tmp_path: Path) -> Iterator[tuple[System, ZenohBackend, TestClient]]:
    system = System(tmp_path)
    backend = ZenohBackend(system.client, timeout_s=5.0)
    try:
        with client_of(backend) as client:
            yield system, backend, client
    finally:
        backend.close()
        system.close()


def test_readiness_names_what_is_missing_until_everything_is_up(gateway) -> None:
    system, _, client = gateway
    assert client.get("/ready").json() == {"ready": True, "controller": 1}  # the gateway's own
    r = client.get(f"{API}/system")
    assert r.status_code == 503
    assert r.json()["missing"] == ["sensor"]  # the scripted robot declares only its base
    assert "not ready, missing: sensor" in r.json()["detail"]
    token = declare_service_token(system.robot_session, "sensor", ROBOT)
    fresh = ZenohBackend(system.client)  # its first liveliness query sees the new token
    try:
        r = client_of(fresh).get(f"{API}/system")
        assert r.status_code == 200 and r.json()["ready"] is True
        # one token per instance: the system runs two scripted workers
        assert r.json()["services"] == {"planner": 1, "controller": 1, "sensor": 1, "base": 1,
                                        "recognition": 2}
    finally:
        fresh.close()
        token.undeclare()


def test_map_comes_from_the_planner(gateway) -> None:
    _, _, client = gateway
    body = client.get(f"{API}/map").json()
    assert [(n["id"], n["x_m"], n["y_m"]) for n in body["nodes"]] == [
        (n.id, n.pose.x_m, n.pose.y_m) for n in MAP.nodes]
    assert [(e["a"], e["b"]) for e in body["edges"]] == list(MAP.edges)


def test_goal_submitted_over_rest_runs_and_reports_feedback(gateway) -> None:
    system, backend, client = gateway
    r = client.post(f"{API}/goals", json={"robot_id": ROBOT, "target_node": 2})
    assert r.status_code == 202 and r.json()["state"] == "queued"
    goal_id = r.json()["goal_id"]
    system.status.wait(goal_id, "succeeded")
    body = client.get(f"{API}/goals/{goal_id}").json()
    assert body["state"] == "succeeded" and body["path"] == [0, 1, 2]
    assert [r["node"] for r in body["residuals"]] == [1, 2]
    assert body["residuals"][0]["dx_cm"] == pytest.approx(5.0)
    listed = client.get(f"{API}/goals", params={"state": "succeeded", "robot_id": ROBOT}).json()
    assert listed["count"] == 1 and listed["data"][0]["goal_id"] == goal_id
    assert client.get(f"{API}/goals", params={"state": "queued"}).json()["count"] == 0
    assert client.get(f"{API}/goals", params={"robot_id": ".hidden"}).json()["count"] == 0

    robot = client.get(f"{API}/robots/{ROBOT}").json()
    assert (robot["state"], robot["current_node"]) == ("idle", 2)
    assert robot["pose"] is None  # nothing published odometry yet
    r = client.post(f"{API}/goals/{goal_id}/cancel")
    assert r.status_code == 409 and "succeeded" in r.json()["detail"]


def test_a_restarted_base_is_no_longer_on_its_last_goals_node(gateway) -> None:
    """A base that restarts puts its robot where it starts, not on its last goal's node: the
    gateway stops showing that node once it sees the base's token go and come back, and
    shows the node nearest the new base's odometry instead (the controller's start rule)."""
    system, backend, client = gateway
    r = client.post(f"{API}/goals", json={"robot_id": ROBOT, "target_node": 2})
    system.status.wait(r.json()["goal_id"], "succeeded")
    assert client.get(f"{API}/robots/{ROBOT}").json()["current_node"] == 2
    key = f"{keys.ROOT}/service/base/{ROBOT}"
    system.robot.token.undeclare()
    system.robot.token = declare_service_token(system.robot_session, "base", ROBOT)
    # the gateway's subscriber sees the token go and come back
    wait_until(lambda: backend._services.back_since(key) is not None, WAIT_S,
               message="the restart was not seen")
    assert client.get(f"{API}/robots/{ROBOT}").json()["current_node"] is None  # no pose yet
    system.robot_session.put(keys.robot_odom(ROBOT), encode(
        Odometry(x_m=0.9, y_m=0.1, theta_rad=0.0, stamp_s=0.0)))
    assert backend.wait_for_pose(ROBOT, WAIT_S) is not None
    robot = client.get(f"{API}/robots/{ROBOT}").json()
    assert (robot["state"], robot["current_node"]) == ("idle", 1)


def test_idempotent_submission_and_pages_over_the_bus(gateway) -> None:
    system, _, client = gateway
    system.script.scale = 0.9  # never reached: the goals stay where they are
    key = {"Idempotency-Key": "k-1"}
    first = client.post(f"{API}/goals", json={"robot_id": ROBOT, "target_node": 1}, headers=key)
    again = client.post(f"{API}/goals", json={"robot_id": ROBOT, "target_node": 1}, headers=key)
    assert first.status_code == again.status_code == 202
    assert again.json()["goal_id"] == first.json()["goal_id"]
    r = client.post(f"{API}/goals", json={"robot_id": ROBOT, "target_node": 2}, headers=key)
    assert r.status_code == 409 and "another request" in r.json()["detail"]
    more = [client.post(f"{API}/goals", json={"robot_id": ROBOT, "target_node": 2}).json()
            for _ in range(3)]
    page = client.get(f"{API}/goals", params={"limit": 2}).json()
    assert page["count"] == 4 and [g["goal_id"] for g in page["data"]] == [
        more[2]["goal_id"], more[1]["goal_id"]]
    rest = client.get(f"{API}/goals", params={"limit": 2, "cursor": page["next_cursor"]}).json()
    assert [g["goal_id"] for g in rest["data"]] == [more[0]["goal_id"], first.json()["goal_id"]]
    assert rest["next_cursor"] is None
    for g in (*more, first.json()):
        client.post(f"{API}/goals/{g['goal_id']}/cancel")


def test_robot_pose_from_odometry_and_garbage_is_counted(gateway) -> None:
    system, backend, client = gateway
    for payload in GARBAGE:
        system.robot_session.put(keys.robot_odom(ROBOT), payload)
    system.robot_session.put(keys.robot_odom(ROBOT), encode(
        Odometry(x_m=1.5, y_m=-0.5, theta_rad=0.25, stamp_s=3.0)))
    # samples of one publisher arrive in order: the pose comes after every garbage payload
    assert backend.wait_for_pose(ROBOT, WAIT_S) is not None
    assert backend.counters.snapshot()["rejected"][keys.ROBOT_ODOM_ALL] == len(GARBAGE)
    robots = client.get(f"{API}/robots").json()
    assert robots["count"] == 1
    assert robots["data"][0]["pose"] == {"x_m": 1.5, "y_m": -0.5, "theta_rad": 0.25}


def test_navigating_robot_and_cancel_over_rest(gateway) -> None:
    system, _, client = gateway
    system.script.scale = 0.9  # never reached: stays active
    first = client.post(f"{API}/goals", json={"robot_id": ROBOT, "target_node": 1}).json()
    second = client.post(f"{API}/goals", json={"robot_id": ROBOT, "target_node": 2}).json()
    system.status.wait(first["goal_id"], "active")
    assert client.get(f"{API}/robots/{ROBOT}").json()["state"] == "navigating"
    assert client.get(f"{API}/goals/{second['goal_id']}").json()["state"] == "queued"
    r = client.post(f"{API}/goals/{second['goal_id']}/cancel")
    assert r.status_code == 200 and r.json()["state"] == "canceled"
    r = client.post(f"{API}/goals/{first['goal_id']}/cancel")
    assert r.status_code == 200 and r.json()["state"] == "canceled"
    assert r.json()["error"]["code"] == "canceled"


def test_pause_and_resume_over_rest_and_the_bus(tmp_path: Path) -> None:
    from tests.services.goals.test_pause import PATIENT

    system = System(tmp_path, params=PATIENT)
    backend = ZenohBackend(system.client, timeout_s=5.0)
    try:
        with client_of(backend) as client:
            system.script.scale = 0.9  # node 1 is not reached while this holds
            goal = client.post(f"{API}/goals", json={"robot_id": ROBOT, "target_node": 2})
            url = f"{API}/goals/{goal.json()['goal_id']}"
            r = client.post(f"{url}/resume")
            assert r.status_code == 409 and "cannot resume" in r.json()["detail"]  # not paused
            system.status.wait(goal.json()["goal_id"], "active")
            r = client.post(f"{url}/pause")
            assert r.status_code == 200 and r.json()["state"] == "paused"
            assert client.post(f"{url}/pause").status_code == 409
            system.script.scale = 1.0
            r = client.post(f"{url}/resume")
            assert r.status_code == 200 and r.json()["state"] == "active"
            assert system.status.wait(goal.json()["goal_id"], "succeeded").current_node == 2
            r = client.post(f"{url}/resume")
            assert r.status_code == 409 and "succeeded" in r.json()["detail"]
            assert client.post(f"{API}/goals/no-such-goal/pause").status_code == 404
            assert client.post(f"{API}/goals/no-such-goal/resume").status_code == 404
    finally:
        backend.close()
        system.close()


def test_unknown_things_are_404(gateway) -> None:
    _, _, client = gateway
    r = client.post(f"{API}/goals", json={"robot_id": ROBOT, "target_node": 99})
    assert r.status_code == 404 and "unknown node 99" in r.json()["detail"]
    r = client.post(f"{API}/goals", json={"robot_id": "robot-9", "target_node": 1})
    assert r.status_code == 404 and "robot-9" in r.json()["detail"]
    # valid for the REST schema, impossible on the bus: no robot can have it
    r = client.post(f"{API}/goals", json={"robot_id": ".x", "target_node": 1})
    assert r.status_code == 404
    assert client.get(f"{API}/goals/no-such-goal").status_code == 404
    assert client.post(f"{API}/goals/no-such-goal/cancel").status_code == 404
    assert client.get(f"{API}/robots/robot-9").status_code == 404


def test_without_the_services_the_gateway_answers_503() -> None:
    with start_router() as router, open_session(router.client_settings()) as session:
        backend = ZenohBackend(session, timeout_s=0.5)
        try:
            client = client_of(backend)
            assert client.get("/ready").status_code == 503
            r = client.get(f"{API}/system")
            assert r.status_code == 503
            assert r.json()["missing"] == ["planner", "controller", "sensor", "base",
                                           "recognition"]
            assert client.get(f"{API}/map").status_code == 503
            r = client.post(f"{API}/goals", json={"robot_id": ROBOT, "target_node": 1})
            assert r.status_code == 503 and "controller" in r.json()["detail"]
            assert client.get(f"{API}/goals").status_code == 503
            assert client.get(f"{API}/robots").json() == {"data": [], "count": 0}
            assert client.get("/health").status_code == 200
        finally:
            backend.close()


# --- settings and the process ---------------------------------------------------------------


def test_settings_from_env() -> None:
    s = GatewaySettings.from_env({})
    assert (s.host, s.port, s.bus.mode, s.log_level) == ("127.0.0.1", 8000, "peer", "INFO")
    s = GatewaySettings.from_env({"STEREONAV_HTTP_HOST": "0.0.0.0", "STEREONAV_HTTP_PORT": "8080",
                                  "STEREONAV_ZENOH_MODE": "client",
                                  "STEREONAV_ZENOH_CONNECT": "tcp/zenoh:7447"})
    assert (s.host, s.port, s.bus.connect) == ("0.0.0.0", 8080, ("tcp/zenoh:7447",))
    assert GatewaySettings.from_env({"STEREONAV_HTTP_HOST": "gateway.local"}).host == \
        "gateway.local"
    # the front ends of sensor mode images may be waited for; a service no one runs may not
    assert GatewaySettings.from_env({"STEREONAV_EXPECTED_SERVICES": "frontend=2,base=2"}
                                    ).expected == (("frontend", 2), ("base", 2))
    for env, what in [
        ({"STEREONAV_EXPECTED_SERVICES": "camera=1"}, "STEREONAV_EXPECTED_SERVICES"),
        ({"STEREONAV_HTTP_PORT": "0"}, "STEREONAV_HTTP_PORT"),
        ({"STEREONAV_HTTP_PORT": "70000"}, "STEREONAV_HTTP_PORT"),
        ({"STEREONAV_HTTP_PORT": "80a"}, "STEREONAV_HTTP_PORT"),
        ({"STEREONAV_HTTP_PORT": "-1"}, "STEREONAV_HTTP_PORT"),
        ({"STEREONAV_HTTP_HOST": "bad host!"}, "STEREONAV_HTTP_HOST"),
        ({"STEREONAV_BUS_TIMEOUT_S": "soon"}, "STEREONAV_BUS_TIMEOUT_S"),
        ({"STEREONAV_LOG_LEVEL": "chatty"}, "STEREONAV_LOG_LEVEL"),
        ({"STEREONAV_ZENOH_MODE": "client"}, "STEREONAV_ZENOH"),
    ]:
        with pytest.raises(ConfigError, match=what):
            GatewaySettings.from_env(env)


class Lines:
    """The lines of a stream, read by one thread, waited for with a timeout."""

    def __init__(self, stream) -> None:
        self._queue: queue.Queue[str | None] = queue.Queue()
        self.seen: list[str] = []

        def pump() -> None:
            for line in stream:
                self._queue.put(line)
            self._queue.put(None)

        threading.Thread(target=pump, daemon=True).start()

    def until(self, needle: str, timeout_s: float) -> bool:
        """Read until a line contains `needle` (True), the stream ends or time is up."""
        while True:
            try:
                line = self._queue.get(timeout=timeout_s)
            except queue.Empty:
                return False
            if line is None:
                return False
            self.seen.append(line)
            if needle in line:
                return True


def test_gateway_process_serves_and_stops_cleanly_on_sigterm() -> None:
    with start_router() as router:
        port = free_tcp_port()
        env = child_env(router, STEREONAV_HTTP_PORT=str(port), STEREONAV_API_TOKEN=OPERATOR_TOKEN)
        with service_process("gateway", env, stderr=subprocess.PIPE) as proc:
            lines = Lines(proc.stderr)
            assert lines.until("Uvicorn running", 30.0), "".join(lines.seen)
            base = f"http://127.0.0.1:{port}"
            assert httpx.get(f"{base}/health", timeout=5).status_code == 200
            r = httpx.get(f"{base}/ready", timeout=5)  # no controller on this bus
            assert r.status_code == 503 and r.json()["controller"] == 0
            proc.send_signal(signal.SIGTERM)
            assert lines.until("gateway stopped", 30.0), "".join(lines.seen)
            assert proc.wait(timeout=30) == 0


def test_gateway_process_refuses_bad_settings() -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("STEREONAV_")}
    env.update(STEREONAV_HTTP_PORT="99999", PYTHONPATH=str(REPO))
    out = run_service("gateway", env)
    assert out.returncode == 2
    assert "STEREONAV_HTTP_PORT" in out.stderr and "Traceback" not in out.stderr


def test_goal_changes_and_service_reports_come_from_the_bus(gateway) -> None:
    """watch_goals follows the controller's status stream, telemetry keeps each service's
    latest report; garbage and a report on another instance's key are counted, not kept."""
    system, backend, client = gateway
    seen: queue.Queue = queue.Queue()
    unwatch = backend.watch_goals(seen.put)
    try:
        for junk in GARBAGE:
            system.robot_session.put(keys.controller_status("junk"), junk)
            system.robot_session.put(keys.service_metrics("planner", "p-1"), junk)
        system.robot_session.put(keys.service_metrics("planner", "p-1"), encode(
            MetricsReport(service="planner", instance="someone-else", rejected_messages=99)))
        goal_id = client.post(f"{API}/goals", json={"robot_id": ROBOT,
                                                    "target_node": 2}).json()["goal_id"]
        system.status.wait(goal_id, "succeeded")
        life = []
        while not life or life[-1].state != "succeeded":
            life.append(seen.get(timeout=WAIT_S))
    finally:
        unwatch()
    assert [g.goal_id for g in life] == [goal_id] * len(life)
    assert [g.revision for g in life] == sorted({g.revision for g in life})
    assert life[0].state == "queued" and "active" in [g.state for g in life]
    rejected = backend.counters.snapshot()["rejected"]
    assert rejected[keys.CONTROLLER_STATUS_ALL] == 2 * len(GARBAGE)  # the app's watch and ours
    assert rejected[keys.SERVICE_METRICS_ALL] == len(GARBAGE) + 1
    # the real planner and controller report every second: the controller timed its steps
    def timed() -> bool:
        nonlocal reports, ctl
        reports = {(r.service, r.instance): r for r in backend.telemetry().reports}
        ctl = reports.get(("controller", "controller-test"))
        return bool(ctl and any(ctl.histograms[0].bucket_counts))

    reports: dict = {}
    ctl = None
    wait_until(timed, WAIT_S, interval_s=0.2, message=lambda: f"no timed step in {reports}")
    assert ("planner", "planner-test") in reports and ("planner", "p-1") not in reports
    assert ctl is not None and sum(ctl.histograms[0].bucket_counts) > 0
    assert backend.telemetry().recognition_workers == 2
    text = client.get("/metrics").text
    assert 'stereonav_bus_rejected_messages_total{service="gateway"} ' \
        f"{float(3 * len(GARBAGE) + 1)}" in text
