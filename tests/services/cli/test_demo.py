"""`stereonav demo` picks its goal from where the robot is, not from its last goal."""

from __future__ import annotations

import httpx

from services.cli.demo import pick_target, start_node

# a corridor 0 - 1 - 2 - 3 - 4, one metre a hop
GRAPH = {"nodes": [{"id": k, "x_m": float(k), "y_m": 0.0} for k in range(5)],
         "edges": [{"a": k, "b": k + 1} for k in range(4)]}


def gateway() -> httpx.Client:
    return httpx.Client(base_url="http://gw", transport=httpx.MockTransport(
        lambda request: httpx.Response(200, json=GRAPH)))


def test_the_start_is_the_node_nearest_the_robots_pose_not_its_last_goals_node() -> None:
    # a base restarted on node 0 while the store still remembers its last goal ending on 4
    robot = {"current_node": 4, "pose": {"x_m": 0.1, "y_m": -0.05, "theta_rad": 0.0}}
    assert start_node(GRAPH, robot) == 0
    with gateway() as http:
        assert pick_target(http, robot, hops=3) == 3  # three hops from node 0, not from 4


def test_without_a_pose_the_last_goals_node_is_the_start() -> None:
    assert start_node(GRAPH, {"current_node": 2, "pose": None}) == 2
    assert start_node(GRAPH, {"current_node": None, "pose": None}) == 0
