"""A fleet on one map, driven kinematically: how traffic control does at the level of traffic
(issue #26 item 4, DESIGN §12).

Every robot drives the map's edges in a straight line at `speed_mps` between the true poses of
the nodes — no vision, no noise: this measures the right of way, not the navigation (a robot
of the full system takes its hops by visual servoing, `shared.experiments.table1`). Each
robot works through its share of `goals` random targets, one after another; with traffic
control it asks the reservation table (`shared.method.traffic`) before each hop, waits on its
node when refused (at most `wait_bound_s`, then re-plans around the refused edge), and the
table's deadlocks are broken by re-planning as the controller does. Without it the robots
drive their A* paths regardless.

The truth is checked at every step of `dt_s`: collisions (footprints overlapping,
`shared.sim.collision`) and node conflicts — two robots on one mutex group at once, a robot
being *on* a node within a footprint of it and *on* an edge strictly between its nodes.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from shared.method.astar import NoPathError, astar, edge_key
from shared.method.geometry import Pose2D
from shared.method.topomap import TopologicalMap
from shared.method.traffic import ReservationTable, Resource, TrafficGraph
from shared.sim.capture_truth import true_pose_of
from shared.sim.collision import FOOTPRINT_RADIUS_M, CollisionLog


@dataclass(frozen=True)
class FleetConfig:
    robots: int
    goals: int  #: in all, dealt to the robots in turn
    traffic: bool = True
    speed_mps: float = 0.5
    dt_s: float = 0.1
    wait_bound_s: float = 60.0
    max_time_s: float = 4 * 3600.0  #: simulated time after which the run stops
    seed: int = 0


@dataclass
class _Robot:
    rid: str
    node: int  # the node it stands on or last left
    xy: np.ndarray
    goals: list[int]
    path: list[int] = field(default_factory=list)  # still to drive, path[0] = node
    moving_to: int | None = None
    waiting_since: float | None = None
    blocked: set[tuple[int, int]] = field(default_factory=set)


def run_fleet(tmap: TopologicalMap, config: FleetConfig) -> dict:
    """Run the fleet; returns the issue's keys (`goals`, `succeeded`, `collisions`,
    `deadlocks`, `unresolved_deadlocks`, `node_conflicts`, `wait_s` {mean, p95},
    `throughput_goals_per_min`) and the simulated `time_s`."""
    rng = np.random.default_rng(config.seed)
    adj = tmap.adjacency()
    positions = tmap.positions_m()
    true_xy = {n.id: np.array([true_pose_of(n).x_m, true_pose_of(n).y_m]) for n in tmap.nodes}
    graph = TrafficGraph(positions, [(a, b) for a, bs in adj.items() for b in bs],
                         FOOTPRINT_RADIUS_M)
    table = ReservationTable(graph, lease_s=math.inf) if config.traffic else None
    nodes = sorted(n for n in adj if adj[n])
    starts = rng.choice(nodes, size=config.robots, replace=False)
    robots = [_Robot(f"robot-{k + 1}", int(s), true_xy[int(s)].copy(), []) for k, s in
              enumerate(starts)]
    for g in range(config.goals):  # random targets, dealt in turn
        r = robots[g % config.robots]
        last = r.goals[-1] if r.goals else r.node
        r.goals.append(int(rng.choice([n for n in nodes if n != last])))
    if table is not None:
        for r in robots:
            table.place(r.rid, r.node, 0.0)
    collisions = CollisionLog()
    conflicts: set[tuple[str, str]] = set()
    node_conflicts = 0
    waits: list[float] = []
    deadlocks = unresolved = succeeded = failed = 0
    seen_cycles: set[tuple[str, ...]] = set()
    t = 0.0
    step_m = config.speed_mps * config.dt_s
    while t < config.max_time_s and any(r.goals or r.path for r in robots):
        for r in robots:
            if r.moving_to is None and len(r.path) <= 1:  # at rest: the next goal
                r.path, r.blocked = [], set()
                while r.goals and not r.path:
                    target = r.goals.pop(0)
                    try:
                        r.path = astar(adj, r.node, target, positions)
                    except NoPathError:
                        failed += 1
                    if len(r.path) == 1:  # a failed goal left it on its next target
                        succeeded += 1
                        r.path = []
            if r.moving_to is None and len(r.path) > 1:
                if table is None or r.path[1] in table.holds[r.rid].route[1:2]:
                    r.moving_to = r.path[1]
                elif table.request(r.rid, r.path, t).granted:
                    if r.waiting_since is not None:
                        waits.append(t - r.waiting_since)
                        r.waiting_since = None
                    r.moving_to = r.path[1]
                else:
                    if r.waiting_since is None:
                        r.waiting_since = t
                    elif t - r.waiting_since >= config.wait_bound_s:
                        waits.append(t - r.waiting_since)
                        r.waiting_since = None
                        table.waiting_for.pop(r.rid, None)
                        r.blocked.add(edge_key(r.path[0], r.path[1]))
                        try:
                            r.path = astar(adj, r.node, r.path[-1], positions,
                                           blocked=r.blocked)
                        except NoPathError:
                            failed += 1
                            r.path = []
            if r.moving_to is not None:  # drive
                goal_xy = true_xy[r.moving_to]
                d = goal_xy - r.xy
                dist = float(np.hypot(*d))
                if dist <= step_m:
                    r.xy = goal_xy.copy()
                    r.node, r.moving_to = r.path[1], None
                    r.path = r.path[1:]
                    if table is not None:
                        table.passed(r.rid, r.node, t)
                    if len(r.path) == 1:
                        succeeded += 1
                else:
                    r.xy = r.xy + d * (step_m / dist)
        if table is not None:  # deadlocks: detected, broken by re-planning one robot
            cycle = table.deadlock()
            if cycle is not None and tuple(cycle) not in seen_cycles:
                seen_cycles.add(tuple(cycle))
                deadlocks += 1
                by_id = {r.rid: r for r in robots}
                choice = table.break_deadlock(cycle, {c: by_id[c].path for c in cycle})
                if choice is None:
                    unresolved += 1
                else:
                    chosen = by_id[choice[0]]
                    chosen.path = choice[1]
                    table.waiting_for.pop(chosen.rid, None)
            elif cycle is None:
                seen_cycles.clear()
        t += config.dt_s
        poses = {r.rid: _pose(r.xy) for r in robots}
        collisions.observe(poses, t)
        now = _conflicting_pairs(robots, graph, positions=true_xy)
        node_conflicts += len(now - conflicts)
        conflicts = now
    unresolved += sum(1 for r in robots if r.waiting_since is not None)
    return {
        "traffic_control": config.traffic, "robots": config.robots, "goals": config.goals,
        "succeeded": succeeded, "failed": failed + sum(len(r.goals) for r in robots),
        "collisions": len(collisions.collisions), "node_conflicts": node_conflicts,
        "deadlocks": deadlocks, "unresolved_deadlocks": unresolved,
        "wait_s": {"mean": float(np.mean(waits)) if waits else 0.0,
                   "p95": float(np.percentile(waits, 95)) if waits else 0.0,
                   "count": len(waits)},
        "time_s": round(t, 3),
        "throughput_goals_per_min": round(60.0 * succeeded / t, 3) if t > 0 else 0.0,
        "drive": "kinematic", "speed_mps": config.speed_mps,
    }


def _pose(xy: np.ndarray) -> Pose2D:
    return Pose2D(float(xy[0]), float(xy[1]), 0.0)


def occupied(r: _Robot, positions: dict[int, np.ndarray]) -> set[Resource]:
    """The resources a robot is on: a node within a footprint of it, else the edge it is on."""
    on = {Resource.node(n) for n in (r.node, r.moving_to) if n is not None
          and float(np.hypot(*(positions[n] - r.xy))) < FOOTPRINT_RADIUS_M}
    if not on and r.moving_to is not None:
        on.add(Resource.edge(r.node, r.moving_to))
    return on


def _conflicting_pairs(robots: list[_Robot], graph: TrafficGraph,
                       positions: dict[int, np.ndarray]) -> set[tuple[str, str]]:
    occ = {r.rid: occupied(r, positions) for r in robots}
    pairs = set()
    for a, b in itertools.combinations(sorted(occ), 2):
        if any(graph.conflicts(x) & occ[b] for x in occ[a]):
            pairs.add((a, b))
    return pairs
