"""Teaching a map (paper §3.1), the part a real robot runs: drive a path by odometry to the
node stops and join the taught nodes into a graph.

The robot follows a predefined path that covers most of the free space, stopping at
`n_nodes` points spaced uniformly along it. It drives by dead reckoning whose heading the
compass holds (`heading_reference`, DESIGN §9: `shared.method.compass_dead_reckoning`), so
the node poses it stores are its *beliefs*; at each stop the head pans through `views_per_node` directions and
a 3D stereo edge model is stored per direction. Edges join consecutive path nodes and nodes
within `edge_radius_m` that the map builder's :class:`~shared.method.ports.EdgeCheck` clears
(in a simulated world: a line of sight between their true capture positions).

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
    """Consecutive path nodes, plus nodes believed closer than `radius_m` whose true capture
    positions `clear` joins."""
    edges = {(k, k + 1) for k in range(len(nodes) - 1)}
    xy = np.array([[n.pose.x_m, n.pose.y_m] for n in nodes])
    true_xy = np.array([[n.true_pose.x_m, n.true_pose.y_m] for n in nodes])
    for i in range(len(nodes)):
        for j in range(i + 2, len(nodes)):
            if np.hypot(*(xy[i] - xy[j])) < radius_m and clear(true_xy[i], true_xy[j]):
                edges.add((i, j))
    return tuple(sorted(edges))
