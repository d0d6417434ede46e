"""`stereonav demo`: one navigation goal through the REST gateway, watched to its end."""

from __future__ import annotations

import math
import sys
import time

import httpx
from tqdm import tqdm


def start_node(graph: dict, robot: dict) -> int:
    """The map node nearest the robot's odometry; its last goal's node when it has no pose.

    Not ``current_node`` first: that is the last node a goal reached, which a robot whose
    simulated base restarted (a second ``make demo`` on a kept state directory) has left:
    the demo would then send it to the node it stands on and show an empty table.
    """
    pose = robot.get("pose")
    if pose is not None and graph["nodes"]:
        nearest = min(graph["nodes"], key=lambda n: math.hypot(n["x_m"] - pose["x_m"],
                                                               n["y_m"] - pose["y_m"]))
        return int(nearest["id"])
    return robot.get("current_node") or 0


def pick_target(http: httpx.Client, robot: dict, hops: int = 12) -> int:
    """A node about `hops` edges from the robot's node (BFS over the gateway's map)."""
    graph = http.get("/api/v1/map").raise_for_status().json()
    adj: dict[int, list[int]] = {n["id"]: [] for n in graph["nodes"]}
    for e in graph["edges"]:
        adj[e["a"]].append(e["b"])
        adj[e["b"]].append(e["a"])
    start = start_node(graph, robot)
    dist, frontier = {start: 0}, [start]
    while frontier:
        nxt = []
        for n in frontier:
            for m in sorted(adj[n]):
                if m not in dist:
                    dist[m] = dist[n] + 1
                    nxt.append(m)
        frontier = nxt
    return max(dist, key=lambda n: (min(dist[n], hops), -n))


def run_demo(base_url: str, target: int | None = None, robot_id: str = "robot-1",
             timeout_s: float = 900.0, token: str | None = None) -> int:
    """Submit one goal with the operator ``token`` and follow it to its end."""
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    with httpx.Client(base_url=base_url, headers=headers, timeout=10.0) as http:
        robot = http.get(f"/api/v1/robots/{robot_id}").raise_for_status().json()
        if target is None:
            target = pick_target(http, robot)
        r = http.post("/api/v1/goals", json={"robot_id": robot_id, "target_node": target})
        if r.status_code != 202:
            print(f"stereonav: goal refused ({r.status_code}): {r.text}", file=sys.stderr)
            return 1
        goal = r.json()
        print(f"POST /api/v1/goals -> 202: goal {goal['goal_id']} for {robot_id}, "
              f"from {_where(robot)} to node {target}", flush=True)
        bar = tqdm(desc="navigating", unit="node", file=sys.stderr, dynamic_ncols=True)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            goal = http.get(f"/api/v1/goals/{goal['goal_id']}").raise_for_status().json()
            if goal.get("path"):
                bar.total = len(goal["path"]) - 1
            bar.n = len(goal.get("residuals") or [])
            bar.set_postfix_str(f"{goal['state']}, next node {goal.get('next_node')}, "
                                f"eta {goal.get('eta_s') or 0:.0f} s")
            bar.refresh()
            if goal["state"] in ("succeeded", "failed", "canceled"):
                break
            time.sleep(0.5)
        bar.close()
    print(residual_table(goal))
    if goal["state"] != "succeeded":
        err = goal.get("error") or {}
        print(f"goal {goal['state']}: {err.get('code')}: {err.get('message')}", file=sys.stderr)
        return 1
    return 0


def _where(robot: dict) -> str:
    pose = robot.get("pose")
    if pose is not None:
        return f"its pose ({pose['x_m']:.2f}, {pose['y_m']:.2f}) m"
    node = robot.get("current_node")
    return f"node {node}" if node is not None else "an unknown place"


def residual_table(goal: dict) -> str:
    rows = goal.get("residuals") or []
    lines = [f"goal {goal['goal_id']}: {goal['state']}, path {goal.get('path')}",
             f"{'node':>6}{'ΔX (cm)':>10}{'ΔY (cm)':>10}{'Δθ (°)':>9}"]
    for r in rows:
        lines.append(f"{r['node']:>6}{r['dx_cm']:>10.2f}{r['dy_cm']:>10.2f}{r['dtheta_deg']:>9.2f}")
    if rows:
        n = len(rows)
        mx = sum(abs(r["dx_cm"]) for r in rows) / n
        my = sum(abs(r["dy_cm"]) for r in rows) / n
        mt = sum(abs(r["dtheta_deg"]) for r in rows) / n
        lines.append(f"{'mean|·|':>6}{mx:>10.2f}{my:>10.2f}{mt:>9.2f}")
    return "\n".join(lines)
