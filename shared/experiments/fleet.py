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
from shared.method.parking import make_way, park_route, parking_nodes
from shared.method.topomap import TopologicalMap
from shared.method.traffic import ReservationTable, Resource, TrafficGraph
from shared.sim.capture_truth import true_pose_of
from shared.sim.collision import FOOTPRINT_RADIUS_M, CollisionLog

#: a robot waiting on the same node for the same target has the same robots moved the same
#: ways at most this often (then they are in a livelock, and it waits out its bound)
SAME_MOVES_MAX = 3


@dataclass(frozen=True)
class FleetConfig:
    robots: int
    goals: int  #: in all, dealt to the robots in turn
    traffic: bool = True
    #: with traffic control: robots at rest park and yield (`shared.method.parking`)
    parking: bool = True
    #: with parking: a robot whose blockers it walls in steps aside first (`make_way`)
    back_off: bool = True
    speed_mps: float = 0.5
    dt_s: float = 0.1
    wait_bound_s: float = 60.0
    max_time_s: float = 4 * 3600.0  #: simulated time after which the run stops
    seed: int = 0
    #: each robot's start and targets, instead of drawn ones (`robots`, `goals` must agree)
    assigned: tuple[tuple[int, tuple[int, ...]], ...] | None = None


@dataclass
class _Robot:
    rid: str
    node: int  # the node it stands on or last left
    xy: np.ndarray
    goals: list[int]
    target: int | None = None  # the goal it works on; None: idle
    path: list[int] = field(default_factory=list)  # still to drive, path[0] = node
    moving_to: int | None = None
    waiting_since: float | None = None
    blocked: set[tuple[int, int]] = field(default_factory=set)
    parked: bool = False  # idle and parked (or found nowhere better to be)
    way_made: bool = False  # others moved aside for it, or it re-planned, in this wait
    rerouted_for: int | None = None  # the target it re-planned round idle robots for
    #: the targets it stepped aside for, with the blockers it stepped aside for
    backed_off_for: set[tuple[int, frozenset[str]]] = field(default_factory=set)
    #: how often each move was made for it in its waits, with its target and node: one made
    #: again and again is a livelock (two robots pushing each other along a corridor)
    ways_made: dict[tuple, int] = field(default_factory=dict)


class _Fleet:
    """The run's state and its counts; `step` advances it by `dt_s`."""

    def __init__(self, tmap: TopologicalMap, config: FleetConfig) -> None:
        rng = np.random.default_rng(config.seed)
        self.config = config
        self.adj = tmap.adjacency()
        self.positions = tmap.positions_m()
        self.true_xy = {n.id: np.array([true_pose_of(n).x_m, true_pose_of(n).y_m])
                        for n in tmap.nodes}
        self.graph = TrafficGraph(self.positions,
                                  [(a, b) for a, bs in self.adj.items() for b in bs],
                                  FOOTPRINT_RADIUS_M)
        self.table = (ReservationTable(self.graph, lease_s=math.inf) if config.traffic
                      else None)
        nodes = sorted(n for n in self.adj if self.adj[n])
        self.parking = (set(parking_nodes(self.graph, max(2 * config.robots, len(nodes) // 4)))
                        if config.traffic and config.parking else set())
        if config.assigned is not None:
            self.robots = [_Robot(f"robot-{k + 1}", s, self.true_xy[s].copy(), list(g))
                           for k, (s, g) in enumerate(config.assigned)]
        else:
            starts = rng.choice(nodes, size=config.robots, replace=False)
            self.robots = [_Robot(f"robot-{k + 1}", int(s), self.true_xy[int(s)].copy(), [])
                           for k, s in enumerate(starts)]
            for g in range(config.goals):  # random targets, dealt in turn
                r = self.robots[g % config.robots]
                last = r.goals[-1] if r.goals else r.node
                r.goals.append(int(rng.choice([n for n in nodes if n != last])))
        if self.table is not None:
            for r in self.robots:
                self.table.place(r.rid, r.node, 0.0)
        self.collisions = CollisionLog()
        self.conflicts: set[tuple[str, str]] = set()
        self.node_conflicts = self.deadlocks = self.unresolved = 0
        self.succeeded = self.failed = self.yields = self.parks = self.reroutes = 0
        self.back_offs = 0
        self.waits: list[float] = []
        self.seen_cycles: set[tuple[str, ...]] = set()
        self.t = 0.0

    @property
    def busy(self) -> bool:
        return any(r.goals or r.target is not None for r in self.robots)

    def step(self) -> None:
        for r in self.robots:
            if r.moving_to is None and len(r.path) <= 1:
                self._next_work(r)
            if r.moving_to is None and len(r.path) > 1:
                self._ask(r)
            if r.moving_to is not None:
                self._drive(r)
        if self.table is not None:
            if self.parking:
                self._yield()
            self._deadlocks()
        self.t += self.config.dt_s
        self.collisions.observe({r.rid: _pose(r.xy) for r in self.robots}, self.t)
        now = _conflicting_pairs(self.robots, self.graph, positions=self.true_xy)
        self.node_conflicts += len(now - self.conflicts)
        self.conflicts = now

    def _plan(self, r: _Robot, target: int) -> list[int]:
        try:
            return astar(self.adj, r.node, target, self.positions, blocked=r.blocked)
        except NoPathError:
            self.failed += 1
            r.target, r.blocked = None, set()
            return []

    def _next_work(self, r: _Robot) -> None:
        """At rest: on to its target (after stepping aside), else the next goal, else park."""
        r.path = []
        if r.target is not None and r.node != r.target:
            r.path = self._plan(r, r.target)
            return
        r.target, r.blocked = None, set()
        while r.goals and not r.path:
            r.target = r.goals.pop(0)
            r.path = self._plan(r, r.target)
            r.parked = False
            if len(r.path) == 1:  # a failed goal left it on its next target
                self.succeeded += 1
                r.target, r.path = None, []
        if r.target is None and self.parking and not r.parked and self.table is not None:
            r.parked = True
            way = park_route(self.table, r.rid, self.parking, self._routes())
            if way is not None and len(way) > 1:
                self.parks += 1
                r.path = way

    def _ask(self, r: _Robot) -> None:
        table, t = self.table, self.t
        if table is None or r.path[1] in table.holds[r.rid].route[1:2]:
            r.moving_to = r.path[1]
        elif table.request(r.rid, r.path, t).granted:
            self._end_wait(r)
            r.moving_to = r.path[1]
        elif r.waiting_since is None:
            r.waiting_since = t
        elif t - r.waiting_since >= self.config.wait_bound_s:
            self._end_wait(r)
            table.waiting_for.pop(r.rid, None)
            if r.target is None:  # a parking drive: it stays where it is
                r.path = []
                return
            r.blocked.add(edge_key(r.path[0], r.path[1]))
            r.path = self._plan(r, r.target)

    def _end_wait(self, r: _Robot) -> None:
        r.way_made = False
        if r.waiting_since is not None:
            self.waits.append(self.t - r.waiting_since)
            r.waiting_since = None

    def _drive(self, r: _Robot) -> None:
        assert r.moving_to is not None
        goal_xy = self.true_xy[r.moving_to]
        d = goal_xy - r.xy
        dist = float(np.hypot(*d))
        step_m = self.config.speed_mps * self.config.dt_s
        if dist > step_m:
            r.xy = r.xy + d * (step_m / dist)
            return
        r.xy = goal_xy.copy()
        r.node, r.moving_to = r.path[1], None
        r.path = r.path[1:]
        if self.table is not None:
            self.table.passed(r.rid, r.node, self.t)
        if len(r.path) == 1 and r.node == r.target:
            self.succeeded += 1
            r.target = None

    def _routes(self) -> dict[str, list[int]]:
        return {r.rid: r.path if len(r.path) > 1 else [r.node] for r in self.robots}

    def _yield(self) -> None:
        """A robot refused its base: the robots at rest in its way move aside, or it re-plans
        round them, or it steps aside for them, once a wait (`shared.method.parking.make_way`)."""
        assert self.table is not None
        by_id = {r.rid: r for r in self.robots}
        for w in sorted(self.table.waiting_for):
            if by_id[w].way_made:
                continue
            # at rest: idle, or refused its base itself (one between two hops drives on)
            at_rest = {r.rid for r in self.robots if r.moving_to is None and (
                r.waiting_since is not None or (r.target is None and len(r.path) <= 1))}
            idle = {r.rid for r in self.robots if r.target is None and len(r.path) <= 1}
            if by_id[w].rerouted_for == by_id[w].target:
                idle = set()  # it re-planned round the idle once for this goal: no more
            # stepping aside itself, once a goal and blockers (they then yield)
            blockers = self.table.waiting_for.get(w, frozenset())
            may_back_off = (self.config.back_off and by_id[w].target is not None
                            and (by_id[w].target, blockers) not in by_id[w].backed_off_for)
            moves = make_way(self.table, w, self._routes(), at_rest, idle,
                             may_back_off=may_back_off)
            seen = (by_id[w].target, by_id[w].node,
                    tuple((rid, tuple(way)) for rid, way in moves))
            if moves and by_id[w].ways_made.get(seen, 0) >= SAME_MOVES_MAX:
                by_id[w].way_made = True  # not again: it waits out its bound, then re-plans
                continue
            by_id[w].ways_made[seen] = by_id[w].ways_made.get(seen, 0) + 1
            by_id[w].way_made = bool(moves)
            for rid, way in moves:
                b = by_id[rid]
                if rid != w:
                    self._end_wait(b)
                    b.parked = True
                    self.yields += 1
                elif way[-1] == b.target:
                    self.reroutes += 1
                    b.rerouted_for = b.target
                else:  # it steps aside, and re-plans to its target from there
                    self.back_offs += 1
                    assert b.target is not None
                    b.backed_off_for.add((b.target, blockers))
                self.table.waiting_for.pop(b.rid, None)
                b.path = way

    def _deadlocks(self) -> None:
        """Deadlocks: detected, broken by re-planning one robot."""
        assert self.table is not None
        cycle = self.table.deadlock()
        if cycle is None:
            self.seen_cycles.clear()
            return
        if tuple(cycle) in self.seen_cycles:
            return
        self.seen_cycles.add(tuple(cycle))
        self.deadlocks += 1
        by_id = {r.rid: r for r in self.robots}
        choice = self.table.break_deadlock(cycle, {c: by_id[c].path or [by_id[c].node]
                                                   for c in cycle})
        if choice is None:
            self.unresolved += 1
        else:
            chosen = by_id[choice[0]]
            chosen.path = choice[1]
            self.table.waiting_for.pop(chosen.rid, None)


def run_fleet(tmap: TopologicalMap, config: FleetConfig) -> dict:
    """Run the fleet; returns the issue's keys (`goals`, `succeeded`, `collisions`,
    `deadlocks`, `unresolved_deadlocks`, `node_conflicts`, `wait_s` {mean, p95},
    `throughput_goals_per_min`), the simulated `time_s`, and the `parks` and `yields` driven."""
    fleet = _Fleet(tmap, config)
    while fleet.t < config.max_time_s and fleet.busy:
        fleet.step()
    waits, t = fleet.waits, fleet.t
    unresolved = fleet.unresolved + sum(1 for r in fleet.robots if r.waiting_since is not None
                                        and r.target is not None)
    return {
        "traffic_control": config.traffic, "parking": bool(fleet.parking),
        "robots": config.robots, "goals": config.goals,
        "succeeded": fleet.succeeded,
        "failed": fleet.failed + sum(len(r.goals) + (r.target is not None)
                                     for r in fleet.robots),
        "collisions": len(fleet.collisions.collisions), "node_conflicts": fleet.node_conflicts,
        "deadlocks": fleet.deadlocks, "unresolved_deadlocks": unresolved,
        "parks": fleet.parks, "yields": fleet.yields, "reroutes": fleet.reroutes,
        "back_offs": fleet.back_offs,
        "wait_s": {"mean": float(np.mean(waits)) if waits else 0.0,
                   "p95": float(np.percentile(waits, 95)) if waits else 0.0,
                   "count": len(waits)},
        "time_s": round(t, 3),
        "throughput_goals_per_min": round(60.0 * fleet.succeeded / t, 3) if t > 0 else 0.0,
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
