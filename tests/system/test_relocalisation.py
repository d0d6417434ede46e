"""Relocalisation through the launched system (issue 10): a robot whose base starts with
STEREONAV_START_UNKNOWN=1 (its odometry in an arbitrary frame) off its node, with a turned
heading, is relocalised by the controller at start (state `localizing`, then the node, view and
confidence in the robot's JSON); a goal then plans from that node and succeeds; an operator's
POST /robots/{id}/localize relocalises it again, a viewer's is refused.

As tests/system/test_system.py: every service its own process, the `none` profile on a short stretch
of the default world's corridor (these tests are about the plumbing; the accuracy under noise
is `stereonav localize-eval`'s)."""

from __future__ import annotations

import math

import httpx
import pytest

from shared.method.topomap import load_map
from shared.sim.capture_truth import attach_truth, load_truth, true_pose_of
from tests.support.wait import wait_goal_final, wait_until
from tests.system.test_system import (
    N_NODES,
    ROBOT,
    assert_succeeded,
    corridor_map,
    launched,
    run_goal,
)

__all__ = ["corridor_map"]  # the module fixture: the same stretch of corridor as test_system's
START_NODE = 1


@pytest.fixture(scope="module")
def system(corridor_map, tmp_path_factory):
    # where the node truly is: the simulator's sidecar, not the map (DESIGN §9)
    node = true_pose_of(attach_truth(load_map(corridor_map), load_truth(corridor_map))
                        .node(START_NODE))
    # 0.25 m off node 1 and turned by 100 degrees: neither the odometry nor the pose says
    # which node the robot is on
    start = f"{node.x_m + 0.2},{node.y_m - 0.15},{node.theta_rad + math.radians(100)}"
    yield from launched(corridor_map, tmp_path_factory, workers=2, start_nodes=[START_NODE],
                        extra_env={"STEREONAV_START_UNKNOWN": "1", "STEREONAV_START_POSE": start})


def wait_localised(http, timeout_s: float = 240.0) -> dict:
    """The robot's JSON once its relocalisation ended (localized or lost); every state seen
    on the way is in `seen`."""
    seen: list[str] = []

    def ended() -> dict | None:
        robot = http.get(f"/api/v1/robots/{ROBOT}").json()
        seen.append(robot["state"])
        loc = robot.get("localisation")
        ok = loc is not None and loc["state"] in ("localized", "lost")
        return robot | {"seen": seen} if ok else None

    return wait_until(ended, timeout_s, interval_s=0.2, message=lambda: f"robot {seen[-1:]}")


def test_unknown_start_is_relocalised_then_a_goal_succeeds(system, http):
    robot = wait_localised(http)
    loc = robot["localisation"]
    assert loc["state"] == "localized", loc
    assert loc["node"] == START_NODE and loc["view"] is not None and 0.5 <= loc["confidence"] <= 1
    assert robot["state"] == "idle" and robot["current_node"] == START_NODE
    goal = run_goal(http, N_NODES - 1, timeout_s=180.0)
    assert_succeeded(goal, N_NODES - 1)
    assert goal["path"][0] == START_NODE  # planned from the node it was relocalised on
    # the odometry is in the base's arbitrary frame: far from the map's node positions
    nodes = {n["id"]: n for n in http.get("/api/v1/map").json()["nodes"]}
    pose = http.get(f"/api/v1/robots/{ROBOT}").json()["pose"]
    target = nodes[N_NODES - 1]
    assert math.hypot(pose["x_m"] - target["x_m"], pose["y_m"] - target["y_m"]) > 1.0


def test_operator_asks_for_a_relocalisation_and_a_goal_waits_for_it(system, http):
    anonymous = httpx.post(f"{system.gateway_url}/api/v1/robots/{ROBOT}/localize")
    assert anonymous.status_code == 401
    r = http.post(f"/api/v1/robots/{ROBOT}/localize")
    assert r.status_code == 202, r.text
    assert r.json()["state"] == "localizing"
    assert http.post("/api/v1/robots/nobody/localize").status_code == 404
    # a goal submitted meanwhile stays queued until the relocalisation has ended: the goal is
    # read before the robot, so an active goal beside a robot still localizing is a real one
    goal_id = http.post("/api/v1/goals", json={"robot_id": ROBOT, "target_node": 0}).json()[
        "goal_id"]
    pairs: list[tuple[str, str]] = []

    def relocalised() -> dict | None:
        goal = http.get(f"/api/v1/goals/{goal_id}").json()
        robot = http.get(f"/api/v1/robots/{ROBOT}").json()
        pairs.append((robot["localisation"]["state"], goal["state"]))
        return robot if robot["localisation"]["state"] != "localizing" else None

    robot = wait_until(relocalised, 240.0, interval_s=0.2, message=lambda: f"{pairs[-1:]}")
    assert pairs and pairs[0][0] == "localizing"
    assert all(g == "queued" for r, g in pairs if r == "localizing"), pairs
    assert robot["localisation"]["state"] == "localized", robot["localisation"]
    assert robot["localisation"]["node"] == N_NODES - 1  # where the last goal left it
    done = wait_goal(http, goal_id)
    assert_succeeded(done, 0)
    assert done["path"][0] == N_NODES - 1  # planned from the node it was relocalised on


def wait_goal(http, goal_id: str, timeout_s: float = 180.0) -> dict:
    return wait_goal_final(lambda: http.get(f"/api/v1/goals/{goal_id}").json(), timeout_s)
