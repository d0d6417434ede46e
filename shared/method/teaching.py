"""Teaching a map (paper §3.1), the part a real robot runs: drive a path by odometry to the
node stops and join the taught nodes into a graph.

The robot follows a predefined path that covers most of the free space, stopping at
`n_nodes` points spaced uniformly along it. It drives by dead reckoning whose heading the
compass holds (`heading_reference`, DESIGN §9: `shared.method.compass_dead_reckoning`), so
the node poses it stores are its *beliefs*; at each stop the head pans through `views_per_node` directions and
a 3D stereo edge model is stored per direction. Edges join consecutive path nodes and nodes
within `edge_radius_m` that the map builder's :class:`~shared.method.ports.EdgeCheck` clears:
on a robot, :func:`seen_clear` (no edge its stereo models saw stands between the two nodes);
the simulator's offline build, a line of sight between their true capture positions.

Exploring a simulated world (`shared.sim.exploration`) and the controller's teach jobs over
the bus (`services.controller.teach`) both build on these pieces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.method.compass_dead_reckoning import HEADING_REFERENCES
from shared.method.geometry import world_to_robot
from shared.method.ports import DrivenBase, EdgeCheck
from shared.method.topomap import Node


@dataclass(frozen=True)
class ExplorationParams:
    n_nodes: int = 72
    views_per_node: int = 12
    edge_radius_m: float = 1.6
    #: distance to the next node under which the explorer counts it reached (odometry)
    arrive_tol_m: float = 0.01
    #: the heading the teach run's belief keeps: "compass" (DESIGN §9) or "odometry" (the
    #: first teach, which integrated the drift: kept for comparison only)
    heading_reference: str = "compass"

    def __post_init__(self) -> None:
        if self.heading_reference not in HEADING_REFERENCES:
            raise ValueError(f"heading_reference must be one of {HEADING_REFERENCES}, got "
                             f"{self.heading_reference!r}")


def resample_polyline(points_m: np.ndarray, n: int) -> np.ndarray:
    """`n` points spaced uniformly by arc length along a (P, 2) polyline, ends included."""
    p = np.asarray(points_m, dtype=np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    targets = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(targets, s, p[:, 0]), np.interp(targets, s, p[:, 1])], axis=1)


def drive_to(base: DrivenBase, target_xy_m: np.ndarray, heading_rad: float,
             arrive_tol_m: float, max_steps: int = 2000) -> None:
    """Turn to `heading_rad`, then drive straight to `target_xy_m`, both judged on odometry."""
    p = base.params
    for _ in range(max_steps):
        err = math.remainder(heading_rad - base.odometry.theta_rad, math.tau)
        if abs(err) < 1e-3:
            break
        base.command(0.0, 0.0, float(np.clip(err / p.control_period_s, -p.max_omega_radps, p.max_omega_radps)))
    for _ in range(max_steps):
        d = world_to_robot(np.asarray(target_xy_m), base.odometry)
        dist = float(np.hypot(*d))
        if dist < arrive_tol_m:
            return
        speed = min(p.max_speed_mps, dist / p.control_period_s)
        base.command(float(d[0] / dist * speed), float(d[1] / dist * speed), 0.0)


def map_edges(nodes: tuple[Node, ...], radius_m: float,
              clear: EdgeCheck) -> tuple[tuple[int, int], ...]:
    """Consecutive path nodes (the robot drove between them), plus nodes believed closer than
    `radius_m` that `clear` joins."""
    edges = {(k, k + 1) for k in range(len(nodes) - 1)}
    xy = np.array([[n.pose.x_m, n.pose.y_m] for n in nodes])
    for i in range(len(nodes)):
        for j in range(i + 2, len(nodes)):
            if np.hypot(*(xy[i] - xy[j])) < radius_m and clear(nodes[i], nodes[j]):
                edges.add((i, j))
    return tuple(sorted(edges))


def seen_clear(a: Node, b: Node, *, half_width_m: float = 0.3, step_m: float = 0.05) -> bool:
    """Whether nothing the robot saw stands between believed nodes `a` and `b`: in each
    node's model best aligned with the other, no stored 3D edge point lies within
    `half_width_m` of the straight line between them (the robot's half width) short of the
    other node. What a robot can judge from its own stereo models: an edge it never saw
    (a bare wall's middle) is not evidence, but a wall's junctions with the floor and its
    corners are, and so is any furniture's outline."""
    return _clear_from(a, b, half_width_m, step_m) and _clear_from(b, a, half_width_m, step_m)


def _clear_from(a: Node, b: Node, half_width_m: float, step_m: float) -> bool:
    dx, dy = b.pose.x_m - a.pose.x_m, b.pose.y_m - a.pose.y_m
    dist = math.hypot(dx, dy)
    view = a.best_aligned_view(math.atan2(dy, dx))
    segs = a.models[view].segments_cam_m.astype(np.float64)
    if len(segs) == 0:
        return False  # nothing seen that way: no evidence the line is clear
    # points along every stored segment, every `step_m` (camera frame: x right, z forward)
    n = np.maximum(1, np.ceil(np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1) / step_m))
    t = [np.linspace(0.0, 1.0, int(k) + 1) for k in n]
    pts = np.concatenate([s[0] + np.outer(tt, s[1] - s[0]) for s, tt in zip(segs, t,
                                                                              strict=True)])
    # the bearing of b from the optical axis (CCW in the world is -x in the camera)
    bearing = math.remainder(math.atan2(dy, dx) - a.view_direction_rad(view), math.tau)
    along = pts[:, 2] * math.cos(bearing) - pts[:, 0] * math.sin(bearing)
    across = pts[:, 2] * math.sin(bearing) + pts[:, 0] * math.cos(bearing)
    blocking = (along > 0.0) & (along < dist - half_width_m) & (np.abs(across) < half_width_m)
    return not bool(blocking.any())
