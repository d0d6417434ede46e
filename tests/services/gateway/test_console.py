"""The operator console against the launched system (router + every service as a process,
the default 72-node map): a real headless Chromium (Debian's package) driven by Playwright,
the event stream over HTTP, and /metrics agreeing with the goals that ran.

Playwright cannot download its own browsers here; it drives /usr/bin/chromium. Without it
(or without the playwright package) the browser test skips, saying why; `.ci/run` installs it.
Set STEREONAV_SCREENSHOT=path.png to save the dashboard mid-mission (the README's picture).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import threading
from pathlib import Path

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families

from services.cli.launcher import LocalSystem, SystemConfig, prepare_map
from shared.bus.session import free_tcp_port
from tests.support.gateway_server import sse_events
from tests.support.wait import wait_until

CHROMIUM = Path(shutil.which("chromium") or "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
ROBOT = "robot-1"
NEAR, FAR = 1, 40  #: a goal one hop from the start node 0, and one far enough to cancel
MISSION_S = 180.0


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    config = SystemConfig(workers=2, robots=1, port=free_tcp_port(),
                          zenoh_listen=f"tcp/127.0.0.1:{free_tcp_port()}",
                          log_dir=tmp_path_factory.mktemp("logs"), start_nodes=[0],
                          extra_env={"STEREONAV_SSE_HEARTBEAT_S": "1"})
    config.map_path, n_nodes = prepare_map(config)  # the default map, cached after a first build
    sys_ = LocalSystem(config, n_nodes)
    try:
        sys_.start(ready_timeout_s=180)
        yield sys_
    finally:
        sys_.stop(grace_s=10)


@pytest.fixture(scope="module")
def http(system):
    with httpx.Client(base_url=system.gateway_url, timeout=30.0,
                      headers=system.auth_headers()) as client:
        yield client


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package "
                                   "is not installed (pip install -e '.[dev]')")
    if not CHROMIUM.exists():
        pytest.skip(f"no Chromium at {CHROMIUM}: install Debian's `chromium` package "
                    "(.ci/run does); Playwright's own browsers cannot be downloaded here")
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield b
        b.close()


class Stream:
    """Goal events from /api/v1/events, gathered in a thread while the test drives."""

    def __init__(self, url: str, token: str) -> None:
        self.token = token  # as the page sends it: EventSource cannot set headers
        self.events: list = []
        self.comments: list[str] = []
        self._client = httpx.Client(timeout=httpx.Timeout(30.0, read=None))
        self._thread = threading.Thread(target=self._run, args=(url,), daemon=True)
        self._thread.start()

    def _run(self, url: str) -> None:
        try:
            with self._client.stream("GET", f"{url}/api/v1/events",
                                     params={"access_token": self.token}) as r:
                for ev in sse_events(r, self.comments):
                    self.events.append(ev)
        except httpx.HTTPError:
            pass  # closed by the test

    def goal_events(self, goal_id: str) -> list[dict]:
        return [e.json() for e in self.events if e.event == "goal"
                and json.loads(e.data)["goal_id"] == goal_id]

    def close(self) -> None:
        self._client.close()


def test_dashboard_drives_a_mission_and_a_cancel(browser, system, http) -> None:
    stream = Stream(system.gateway_url, system.api_token)
    errors: list[str] = []
    page = browser.new_page(viewport={"width": 1500, "height": 900})
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        assert httpx.get(f"{system.gateway_url}/").headers["location"].endswith("/ui/")
        # the URL `stereonav up` prints; the page keeps the token for the tab, drops it from
        # the address bar
        page.goto(f"{system.gateway_url}/ui/#token={system.api_token}")
        assert page.url.endswith("/ui/")
        n_nodes = len(http.get("/api/v1/map").json()["nodes"])
        assert n_nodes == 72
        page.wait_for_selector(f"[data-node-id='{n_nodes - 1}']", state="attached")
        assert page.locator("[data-node-id]").count() == n_nodes
        assert page.locator("#map-summary").get_attribute("data-node-count") == str(n_nodes)
        assert page.locator("#floorplan line.wall").count() > 50
        robot = page.locator(f"[data-robot-id='{ROBOT}']")
        robot.wait_for(state="attached")
        # a click on a node sends the robot there; its row follows the goal to the end
        page.locator(f"[data-node-id='{NEAR}']").click()
        row = page.locator("#goals tr[data-goal-id]").first
        row.wait_for()
        goal_id = row.get_attribute("data-goal-id")
        page.wait_for_selector(f"tr[data-goal-id='{goal_id}'][data-state='succeeded']",
                               timeout=MISSION_S * 1000)
        assert row.locator(".residuals").inner_text().startswith(f"{NEAR}:")
        # a far goal, canceled from the page while it runs
        page.locator(f"[data-node-id='{FAR}']").click()
        far = page.locator("#goals tr[data-goal-id]").first
        page.wait_for_function(f"document.querySelector('#goals tr[data-goal-id]')"
                               f".dataset.goalId !== '{goal_id}'")
        far_id = far.get_attribute("data-goal-id")
        page.wait_for_selector(f"tr[data-goal-id='{far_id}'][data-state='active']",
                               timeout=60_000)
        page.wait_for_selector("#paths polyline", state="attached")  # its path highlighted
        shot = os.environ.get("STEREONAV_SCREENSHOT")
        if shot:  # mid-mission: wait for a node or two, then the README's picture
            page.wait_for_function(
                f"document.querySelector(\"tr[data-goal-id='{far_id}'] .residuals\")"
                ".textContent.split('\\n').length >= 2", timeout=MISSION_S * 1000)
            page.screenshot(path=shot)
        far.locator("button[data-action='cancel']").click()
        page.wait_for_selector(f"tr[data-goal-id='{far_id}'][data-state='canceled']",
                               timeout=30_000)
        assert http.get(f"/api/v1/goals/{far_id}").json()["state"] == "canceled"
        assert page.locator("#banner").is_hidden()  # the stream stayed up throughout
        assert errors == []
        # the event stream saw the first goal's whole life, in order
        # (the gateway forwards only revisions newer than the last it forwarded)
        life = stream.goal_events(goal_id)
        states = [g["state"] for g in life]
        assert states[-1] == "succeeded" and "active" in states
        assert set(states) <= {"queued", "active", "succeeded"}
        assert states == sorted(states, key=["queued", "active", "succeeded"].index)
        revisions = [g["revision"] for g in life]
        assert revisions == sorted(set(revisions))
        robot_events = [e for e in stream.events if e.event == "robot"]
        assert robot_events and all(json.loads(e.data)["robot_id"] == ROBOT
                                    for e in robot_events)
        for _ in range(100):  # the robot stands: a quiet stream says it lives every second
            if "heartbeat" in stream.comments:
                break
            threading.Event().wait(0.1)
        assert "heartbeat" in stream.comments  # STEREONAV_SSE_HEARTBEAT_S=1
        ids = [int(e.id) for e in stream.events]
        assert ids == sorted(ids) and len(ids) == len(set(ids))
    finally:
        page.close()
        stream.close()


def scrape(http) -> dict[tuple[str, tuple], float]:
    r = http.get("/metrics")
    assert r.status_code == 200
    return {(s.name, tuple(sorted(s.labels.items()))): s.value
            for fam in text_string_to_metric_families(r.text) for s in fam.samples}


def test_metrics_agree_with_the_goals_run(system, http) -> None:
    """Whatever ran before in this module (the dashboard test, or nothing), plus one goal
    submitted and canceled here: /metrics counts exactly the goals the controller lists."""
    r = http.post("/api/v1/goals", json={"robot_id": ROBOT, "target_node": 0})
    assert r.status_code == 202
    http.post(f"/api/v1/goals/{r.json()['goal_id']}/cancel")
    goals = http.get("/api/v1/goals").json()["data"]
    final = {g["goal_id"]: g["state"] for g in goals}
    want = {s: sum(1 for v in final.values() if v == s) for s in ("succeeded", "canceled")}
    deadline_metrics = None
    for _ in range(300):  # the status stream reaches the gateway just after the REST answer
        m = scrape(http)
        got = {s: m[("stereonav_goals_total", (("state", s),))] for s in want}
        if got == want:
            deadline_metrics = m
            break
        threading.Event().wait(0.1)
    assert deadline_metrics is not None, (got, want)
    m = deadline_metrics
    assert m[("stereonav_goals_total", (("state", "queued"),))] == len(goals)
    assert m[("stereonav_goal_duration_seconds_count", (("state", "canceled"),))] == \
        want["canceled"]
    assert m[("stereonav_recognition_workers", ())] == 2
    ran = want["succeeded"] > 0
    if ran:  # a mission ran: control steps and recognition jobs were timed and reported
        for _ in range(150):  # reports come every second
            m = scrape(http)
            if m[("stereonav_recognition_job_seconds_count", ())] > 0 and \
                    m[("stereonav_control_step_seconds_count", ())] > 0:
                break
            threading.Event().wait(0.2)
        # (each step waits on three jobs, but the worker and controller reports are snapshots
        # taken at different moments: no ratio between them holds at every scrape)
        assert m[("stereonav_control_step_seconds_count", ())] > 0
        assert m[("stereonav_recognition_job_seconds_count", ())] > 0
    # every service reports once a second from its start: the last started may not have yet
    every = {"gateway", "planner", "controller", "base", "sensor", "recognition"}

    def reporting() -> set[str]:
        return {dict(k[1])["service"] for k in scrape(http)
                if k[0] == "stereonav_bus_rejected_messages_total"}
    wait_until(lambda: reporting() >= every, 30.0, interval_s=0.2,
               message=lambda: f"services reporting: {sorted(reporting())}")
    assert m[("stereonav_http_requests_total", (("method", "POST"), ("route", "/api/v1/goals"),
                                                ("status", "202")))] >= 1
    assert any(re.fullmatch(r"/api/v1/goals/\{goal_id\}/cancel", dict(k[1]).get("route", ""))
               for k in m if k[0] == "stereonav_http_requests_total")
