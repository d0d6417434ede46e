"""Chaos: one `stereonav up` system (3 workers), one long goal, and during it every kind of child
SIGKILLed in turn — a recognition worker, the planner, the sensor, the base, the controller, the
gateway and the router. The supervisor brings each back, the goal succeeds, no goal is lost.

Slow (minutes). It prints the table the README shows: what was killed, the seconds until the
system was ready again (`/api/v1/system` 200 with every expected instance, the killed child's pid
new), and the goal's state then. STEREONAV_CHAOS_TABLE=path also writes it there;
STEREONAV_CHAOS_KILL=router,planner kills only those (a quicker run while working on one).
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import httpx
import pytest

from services.cli.demo import pick_target
from services.cli.launcher import LocalSystem, SystemConfig, prepare_map
from shared.bus.session import free_tcp_port
from tests.support.wait import wait_goal_final, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.timeout(3600)]

ROBOT = "robot-1"
VICTIMS = tuple(
    v for v in ("recognition-2", "planner", f"sensor-{ROBOT}", f"base-{ROBOT}", "controller",
                "gateway", "router")
    if v in (os.environ.get("STEREONAV_CHAOS_KILL") or v).split(","))
MIN_HOPS = 8
READY_TIMEOUT_S = 120.0
FINAL_STATES = ("succeeded", "failed", "canceled")


def _get(http: httpx.Client, url: str) -> httpx.Response | None:
    """A GET that a dead gateway or bus answers with None instead of raising."""
    try:
        r = http.get(url)
    except httpx.HTTPError:
        return None
    return r if r.status_code == 200 else None


def _wait_back(system: LocalSystem, http: httpx.Client, name: str, old_pid: int) -> float:
    """Seconds from now until `name` runs again under a new pid and /api/v1/system says 200."""
    t0 = time.monotonic()
    wait_until(lambda: system.pid(name) not in (None, old_pid) and _get(http, "/api/v1/system"),
               READY_TIMEOUT_S, interval_s=0.1,
               message=lambda: f"{name} not back:\n{system.tail(name)}")
    return time.monotonic() - t0


def _goal(http: httpx.Client, goal_id: str, timeout_s: float = 60.0) -> dict:
    """The goal as the gateway says now, waiting out an outage."""
    r = wait_until(lambda: _get(http, f"/api/v1/goals/{goal_id}"), timeout_s, interval_s=0.2,
                   message=f"goal {goal_id} unreadable")
    return r.json()


def test_every_child_killed_in_turn_during_one_goal(tmp_path: Path) -> None:
    config = SystemConfig(workers=3, robots=1, port=free_tcp_port(),
                          zenoh_listen=f"tcp/127.0.0.1:{free_tcp_port()}", profile="none",
                          log_dir=tmp_path / "run", state_dir=tmp_path / "state",
                          start_nodes=[0])
    config.map_path, n_nodes = prepare_map(config)
    rows: list[tuple[str, float, str]] = []
    with LocalSystem(config, n_nodes) as system, httpx.Client(
            base_url=system.gateway_url, headers=system.auth_headers(), timeout=5.0) as http:
        robot = http.get(f"/api/v1/robots/{ROBOT}").raise_for_status().json()
        target = pick_target(http, robot, hops=MIN_HOPS + 2)
        r = http.post("/api/v1/goals", json={"robot_id": ROBOT, "target_node": target})
        assert r.status_code == 202, r.text
        goal_id = r.json()["goal_id"]
        def in_flight() -> dict | None:  # a mission truly in flight: the first node reached
            goal = _goal(http, goal_id)
            assert goal["state"] not in FINAL_STATES, goal
            return goal if goal.get("residuals") else None

        goal = wait_until(in_flight, 600.0, interval_s=0.2, message="no node reached")
        assert len(goal["path"]) - 1 >= MIN_HOPS, goal["path"]

        assert VICTIMS, "STEREONAV_CHAOS_KILL names no child"
        for name in VICTIMS:
            goal = _goal(http, goal_id)
            assert goal["state"] == "active", f"the goal ended before {name} was killed: {goal}"
            pid = system.kill(name, signal.SIGKILL)
            back_s = _wait_back(system, http, name, pid)
            rows.append((name, back_s, _goal(http, goal_id)["state"]))
            print(f"killed {name}: ready again after {back_s:.1f} s, goal {rows[-1][2]}",
                  flush=True)

        goal = wait_goal_final(lambda: _goal(http, goal_id), 600.0, interval_s=0.5)
        listed = http.get("/api/v1/goals").raise_for_status().json()
        restarts = {c.name: system.restarts(c.name) for c in system.children if c.name in VICTIMS}

    table = ["| killed (SIGKILL) | ready again after (s) | goal then |", "|---|---:|---|"]
    table += [f"| {name} | {back_s:.1f} | {state} |" for name, back_s, state in rows]
    table.append(f"| (end) | | {goal['state']}, {len(goal['residuals'])} of "
                 f"{len(goal['path']) - 1} hops |")
    text = "\n".join(table)
    print("\n" + text)
    if os.environ.get("STEREONAV_CHAOS_TABLE"):
        Path(os.environ["STEREONAV_CHAOS_TABLE"]).write_text(text + "\n")

    assert goal["state"] == "succeeded", goal.get("error")
    assert goal["path"][-1] == target and goal["nodes_remaining"] == 0
    assert [g["goal_id"] for g in listed["data"]] == [goal_id]  # none lost, none invented
    assert set(restarts) == set(VICTIMS) and all(n >= 1 for n in restarts.values()), restarts
