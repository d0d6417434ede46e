"""Traffic control in the controller (issue #26, DESIGN §12): the mission threads ask the fleet's
reservation table (`shared.method.traffic`) for the right of way before every hop and report
every node passed; the table is kept in the goal store and restored by a restarted controller.

A robot refused its base waits on the node it stands on (which it holds), asking again at
every release, for at most `wait_bound_s`; then the hop counts as a node not reached, and the
mission's recovery tries the edge once more and then re-plans around it (DESIGN §8). A
deadlock (a cycle of robots waiting for each other) ends the wait of the robot the table picks
to re-plan at once. A robot's holdings are renewed while its base is alive; a base gone
silent for `lease_s` loses them.

Parking and yielding (`shared.method.parking`): a robot refused its base by robots that are
idle (no goal running or queued) has them move aside — the table asks each to drive to the
nearest node off the waiting robot's route and the others', by a way free now
(``on_move(robot, way)``: the mission runner queues it a goal there) — or, when they cannot,
it leaves the wait to re-plan round them once (as out of a deadlock). A robot whose goal ended
with no work left parks (`park`): it is sent to the nearest parking node (fewest edges and least
shared floor) off the others' routes.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from services.common.goals.store import GoalStore
from services.common.telemetry import DurationHistogram
from shared.bus.schemas import TrafficHold, TrafficState, TrafficWait
from shared.method.navigation import Canceled, MissionEvents, NodeApproach
from shared.method.parking import make_way, park_route, parking_nodes
from shared.method.topomap import TopologicalMap
from shared.method.traffic import (
    BASE_HOPS,
    LEASE_S,
    ReservationTable,
    TrafficError,
    TrafficGraph,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrafficParams:
    enabled: bool = True
    #: the robots' footprint radius: the simulated robots' (`shared.sim.collision`) [m]
    footprint_radius_m: float = 0.36
    base_hops: int = BASE_HOPS
    lease_s: float = LEASE_S
    #: how long a robot refused its base waits before the hop counts as not reached [s]
    wait_bound_s: float = 60.0
    #: how often a waiting robot asks again without hearing of a release [s]
    poll_s: float = 0.5
    #: idle robots park off the through-ways and move aside for a waiting robot
    parking: bool = True
    #: the nodes parking chooses from: this share of the map's nodes, least in the way first
    parking_share: float = 0.25


@dataclass(frozen=True)
class TrafficEvent:
    """Something the traffic control did: `kind` is granted, waiting, deadlock, replan, gave_up
    or expired; `nodes` the base concerned; `others` the robots it waits for."""

    kind: str  #: granted, waiting, deadlock, replan, gave_up, expired, yield or park
    robot_id: str
    nodes: tuple[int, ...] = ()
    others: tuple[str, ...] = ()


def traffic_graph(tmap: TopologicalMap, params: TrafficParams) -> TrafficGraph:
    edges = [(a, b) for a, nbrs in tmap.adjacency().items() for b in nbrs]
    return TrafficGraph(tmap.positions_m(), edges, params.footprint_radius_m)


class FleetTraffic:
    """The reservation table of every robot the controller drives; thread-safe.

    ``alive(robot)``: whether its base still reports (its lease is renewed while it does).
    ``idle(robot)``: whether it has no goal running or queued (it may be asked to move aside).
    ``on_move(robot, way)``: send an idle robot along `way` (parking, or moving aside).
    ``clock``: monotonic seconds. Listeners get every TrafficEvent, in the thread that made
    it, with the table's lock held: they must be quick (a Zenoh put, a counter)."""

    def __init__(self, graph: TrafficGraph, store: GoalStore, params: TrafficParams, *,
                 alive: Callable[[str], bool], clock: Callable[[], float] = time.monotonic,
                 wait_times: DurationHistogram | None = None,
                 idle: Callable[[str], bool] = lambda robot: False,
                 on_move: Callable[[str, list[int]], None] | None = None) -> None:
        self.params, self._store, self._alive, self._clock = params, store, alive, clock
        self._idle, self.on_move = idle, on_move
        self.wait_times = wait_times  #: every wait's length, for /metrics
        self.table = ReservationTable(graph, base_hops=params.base_hops, lease_s=params.lease_s)
        self._changed = threading.Condition()
        self._routes: dict[str, list[int]] = {}  # each robot's route still to drive
        self.listeners: list[Callable[[TrafficEvent], None]] = []
        self.waits_total = 0
        self.wait_s_total = 0.0
        self.deadlocks_total = 0
        self.yields_total = 0
        self._moving: set[str] = set()  # idle robots sent on a way, until they report a node
        self._rerouted: set[str] = set()  # waiting robots that left a wait to re-plan round idle
        count = round(params.parking_share * len(graph.adj))
        self.parking = set(parking_nodes(graph, count)) if params.parking else set()
        now = clock()
        for robot, route in store.traffic_holds().items():
            try:
                self.table.restore(robot, route, now)
            except TrafficError as e:  # the map changed under the kept table
                log.warning("dropping robot %s's kept reservation %s: %s", robot, route, e)
                store.set_traffic_hold(robot, None)
        if self.table.holds:
            log.info("traffic: restored the reservations of %s", sorted(self.table.holds))

    # -- the mission's side --
    def gate(self, robot: str, events: MissionEvents,
             should_stop: Callable[[], bool]) -> MissionEvents:
        """`events` with the right of way asked before each hop of the mission's plan, and
        every node reached reported."""
        plan: list[int] = []
        on_plan, on_reached = events.on_plan, events.on_node_reached

        def planned(path: list[int]) -> None:
            plan[:] = path
            if on_plan:
                on_plan(path)

        def reached(approach: NodeApproach) -> None:
            self.passed(robot, approach.node)
            if on_reached:
                on_reached(approach)

        def may_hop(here: int, there: int) -> bool:
            rest = plan[plan.index(here):] if here in plan else [here, there]
            return self.may_hop(robot, rest, should_stop)

        return replace(events, on_plan=planned, on_node_reached=reached, may_hop=may_hop)

    def may_hop(self, robot: str, route: Sequence[int], should_stop: Callable[[], bool]
                ) -> bool:
        """Wait until the base of `route` (route[0] the node the robot stands on) is released
        to `robot` (True), or `wait_bound_s` has passed or the table picked it to re-plan out
        of a deadlock (False). Raises Canceled when `should_stop` says so while it waits."""
        route = [int(n) for n in route]
        p = self.params
        with self._changed:
            self._routes[robot] = route
            hold = self.table.holds.get(robot)
            if hold is None or hold.route[0] != route[0]:
                self._stand(robot, route[0])  # a first goal, or recovery put it elsewhere
            elif len(route) > 1 and route[1] in self.table.holds[robot].route[1:2]:
                return True  # the next node is released already
            t0 = self._clock()
            waited = False
            while True:
                now = self._clock()
                self._expire(now)
                grant = self.table.request(robot, route, now)
                if grant.granted:
                    self._rerouted.discard(robot)
                    self._keep(robot)
                    if waited:
                        self._waited(now - t0)
                    self._emit(TrafficEvent("granted", robot, grant.base))
                    return True
                if not waited:
                    waited = True
                    self.waits_total += 1
                    self._emit(TrafficEvent("waiting", robot, tuple(route),
                                            tuple(sorted(grant.blocked_by))))
                if (self._deadlocked_and_mine(robot) or self._made_way(robot)
                        or now - t0 >= p.wait_bound_s):
                    self._waited(now - t0)
                    self.table.waiting_for.pop(robot, None)
                    if now - t0 >= p.wait_bound_s:
                        self._emit(TrafficEvent("gave_up", robot, tuple(route),
                                                tuple(sorted(grant.blocked_by))))
                    return False
                if should_stop():
                    self._waited(now - t0)
                    self.table.waiting_for.pop(robot, None)
                    raise Canceled(f"robot {robot} stopped waiting for the right of way")
                self._changed.wait(p.poll_s)

    def passed(self, robot: str, node: int) -> None:
        """`robot` reached `node`: what lies behind it is free."""
        with self._changed:
            self._moving.discard(robot)
            hold = self.table.holds.get(robot)
            if hold is not None and node in hold.route:
                self.table.passed(robot, node, self._clock())
                self._keep(robot)
            else:  # not released to it (driven back by recovery): it stands there all the same
                self._stand(robot, node)
            self._changed.notify_all()

    def park(self, robot: str) -> list[int] | None:
        """`robot` has no work left: the way to the parking node it is sent to (by
        ``on_move``), or None when it stays (it stands on one, none is free, parking is off,
        or it is alone)."""
        with self._changed:
            hold = self.table.holds.get(robot)
            if (not self.parking or self.on_move is None or hold is None
                    or len(self.table.holds) < 2):
                return None
            routes = {r: self._routes.get(r, list(h.route)) for r, h in self.table.holds.items()
                      if r != robot}
            way = park_route(self.table, robot, self.parking, routes)
            if way is None or len(way) < 2:
                return None
            self._moving.add(robot)
            self._emit(TrafficEvent("park", robot, tuple(way)))
            self.on_move(robot, way)
            return way

    # -- what is seen --
    def snapshot(self) -> dict:
        """Who holds what and who waits for whom (`GET /api/v1/traffic`)."""
        with self._changed:
            now = self._clock()
            return {
                "holds": {r: {"nodes": list(h.route),
                              "resources": [str(x) for x in self.table.held(r)],
                              "reported_s_ago": round(now - h.reported_s, 3)}
                          for r, h in sorted(self.table.holds.items())},
                "waiting_for": {r: sorted(o) for r, o in sorted(self.table.waiting_for.items())},
                "deadlock": self.table.deadlock(),
                "waits_total": self.waits_total,
                "wait_s_total": round(self.wait_s_total, 3),
                "deadlocks_total": self.deadlocks_total,
            }

    def to_wire(self) -> TrafficState:
        snap = self.snapshot()
        return TrafficState(
            enabled=True,
            holds=tuple(TrafficHold(robot_id=r, nodes=tuple(h["nodes"]),
                                    resources=tuple(h["resources"]),
                                    reported_s_ago=max(0.0, h["reported_s_ago"]))
                        for r, h in snap["holds"].items()),
            waits=tuple(TrafficWait(robot_id=r, waits_for=tuple(o))
                        for r, o in snap["waiting_for"].items()),
            deadlock=tuple(snap["deadlock"] or ()), waits_total=snap["waits_total"],
            wait_s_total=snap["wait_s_total"], deadlocks_total=snap["deadlocks_total"])

    # -- inside (the lock held) --
    def _stand(self, robot: str, node: int) -> None:
        others = self.table.place(robot, node, self._clock())
        if others:  # nothing to refuse: it is there; say so
            log.warning("traffic: robot %s stands on node %d, which conflicts with what %s "
                        "hold", robot, node, sorted(others))
        self._keep(robot)

    def _deadlocked_and_mine(self, robot: str) -> bool:
        cycle = self.table.deadlock()
        if cycle is None or robot not in cycle:
            return False
        choice = self.table.break_deadlock(cycle, {r: self._routes.get(r, [
            self.table.holds[r].route[0]]) for r in cycle})
        if choice is None:
            return False  # no way round: wait out the bound (then recovery re-plans)
        if choice[0] != robot:
            return False  # that robot's thread sees the same cycle and leaves it
        self.deadlocks_total += 1
        log.warning("traffic: deadlock %s: robot %s re-plans (%s)", cycle, robot, choice[1])
        self._emit(TrafficEvent("deadlock", robot, tuple(choice[1]), tuple(cycle)))
        return True

    def _made_way(self, robot: str) -> bool:
        """Idle robots in `robot`'s way are sent aside (it waits on: True only when it is to
        re-plan round them instead, once a goal's leg)."""
        if not self.parking or self.on_move is None:
            return False
        holders = self.table.waiting_for.get(robot, frozenset())
        idle = {r for r in self.table.holds if r != robot and r not in self._moving
                and r not in self.table.waiting_for and self._idle(r)}
        if not holders or not holders <= idle:
            return False  # a robot that drives or waits itself frees the way on its own
        if robot in self._rerouted:
            idle = set()
        routes = {r: self._routes.get(r, list(h.route)) for r, h in self.table.holds.items()}
        # not stepping aside itself (`may_back_off`): its mission would have to drive off its
        # route and come back, which a waiting mission thread cannot yet
        moves = make_way(self.table, robot, routes, idle, idle, may_back_off=False)
        for other, way in moves:
            if other == robot:
                self._rerouted.add(robot)
                log.info("traffic: robot %s re-plans round the idle %s", robot, sorted(holders))
                self._emit(TrafficEvent("replan", robot, tuple(way), tuple(sorted(holders))))
                return True
            self.yields_total += 1
            self._moving.add(other)
            log.info("traffic: idle robot %s moves aside for %s along %s", other, robot, way)
            self._emit(TrafficEvent("yield", other, tuple(way), (robot,)))
            self.on_move(other, way)
        return False

    def _expire(self, now: float) -> None:
        for r in list(self.table.holds):
            if self._alive(r):
                self.table.renew(r, now)
        for r in self.table.expire(now):
            log.warning("traffic: robot %s's base went silent: its reservations are freed", r)
            self._store.set_traffic_hold(r, None)
            self._emit(TrafficEvent("expired", r))
            self._changed.notify_all()

    def _waited(self, wait_s: float) -> None:
        self.wait_s_total += wait_s
        if self.wait_times is not None:
            self.wait_times.observe(wait_s)

    def _keep(self, robot: str) -> None:
        hold = self.table.holds.get(robot)
        self._store.set_traffic_hold(robot, None if hold is None else hold.route)

    def _emit(self, event: TrafficEvent) -> None:
        for listener in list(self.listeners):
            try:
                listener(event)
            except Exception:  # a viewer's feed never stops the fleet
                log.exception("traffic listener failed on %s", event)
