"""Traffic control for a fleet on one map: a reservation table of nodes and edges (DESIGN §12).

What a fleet manager runs, free of the bus and of the simulator. The anchors:

- **VDA 5050**: a robot's route is split into a released *base* (it may drive it) and an
  unreleased *horizon*; the master releases more as the robot reports the nodes it has passed,
  and counts everything released as held until then. Here a robot asks (`request`) for its
  route; the table releases the base all at once, from the node it stands on up to the next
  node where it may wait at least `base_hops` ahead, or nothing at all (it then waits where it
  stands, which it holds). `passed` frees what lies behind the reported node.
- **Open-RMF mutex groups**: one robot at a time on any member of a group. A resource is a node
  or an (undirected) edge, so the two directions of an edge are one resource already; groups
  join what shares floor space for robots of two footprint radii: nodes closer than that,
  a node and an edge passing closer than that (not its own), and edges that cross or pass
  closer than that (sharing no node).
- **Leases**: a robot's holdings last `lease_s` after its controller last reported (request,
  passed, renew); `expire` frees those of a robot that went silent.
- **Deadlock**: avoided by never releasing a base that ends on a node where a robot may not wait
  (a corridor's inner nodes, say), and, if it happens all the same, *detected* as a cycle of the
  wait-for graph (`deadlock`) and broken by re-planning one robot of the cycle around the edges
  that lead it into the others' holdings (`break_deadlock`, A* with blocked edges).

Node ids are the map's; robot ids are strings. Time is in seconds of whatever clock the caller
uses (monotonic in the controller), passed in: the table never reads a clock.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from shared.method.astar import NoPathError, adjacency, astar, edge_key

LEASE_S = 30.0  #: holdings of a robot not heard from for this long are freed [s]
BASE_HOPS = 1  #: the base reaches at least this many hops ahead of the robot


@dataclass(frozen=True, order=True)
class Resource:
    """A node (`b` is None) or an undirected edge `a`-`b` (a < b)."""

    a: int
    b: int | None = None

    @staticmethod
    def node(n: int) -> Resource:
        return Resource(int(n))

    @staticmethod
    def edge(a: int, b: int) -> Resource:
        lo, hi = edge_key(a, b)
        return Resource(lo, hi)

    @property
    def is_node(self) -> bool:
        return self.b is None

    def __str__(self) -> str:
        return f"node {self.a}" if self.b is None else f"edge {self.a}-{self.b}"


def route_resources(route: Sequence[int]) -> list[Resource]:
    """The nodes of `route` and the edges between them, in driving order."""
    out = [Resource.node(route[0])] if route else []
    for a, b in itertools.pairwise(route):
        out += [Resource.edge(a, b), Resource.node(b)]
    return out


def _point_segment_m(p: tuple[float, float], a: tuple[float, float],
                     b: tuple[float, float]) -> float:
    """The distance from point `p` to segment a-b [m]."""
    ax, ay, bx, by = *a, *b
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    u = 0.0 if length2 == 0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy)
                                              / length2))
    return math.hypot(p[0] - ax - u * dx, p[1] - ay - u * dy)


def _segments_m(p: tuple[float, float], q: tuple[float, float],
                r: tuple[float, float], s: tuple[float, float]) -> float:
    """The distance between segments p-q and r-s [m] (0 where they cross)."""
    if _segments_cross(p, q, r, s):
        return 0.0
    return min(_point_segment_m(p, r, s), _point_segment_m(q, r, s),
               _point_segment_m(r, p, q), _point_segment_m(s, p, q))


def _segments_cross(p: tuple[float, float], q: tuple[float, float],
                    r: tuple[float, float], s: tuple[float, float]) -> bool:
    """Whether segments p-q and r-s intersect at a point inside both (proper crossing)."""
    def orient(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> float:
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    d1, d2 = orient(r, s, p), orient(r, s, q)
    d3, d4 = orient(p, q, r), orient(p, q, s)
    return d1 * d2 < 0 and d3 * d4 < 0


class TrafficGraph:
    """The map as traffic sees it: nodes at `positions_m` (id -> (x, y) m), undirected `edges`,
    the mutex groups they imply for robots of `footprint_radius_m`, and the nodes where a robot
    may wait (all but `no_waiting`)."""

    def __init__(
        self,
        positions_m: Mapping[int, tuple[float, float]],
        edges: Iterable[tuple[int, int]],
        footprint_radius_m: float,
        *,
        no_waiting: Iterable[int] = (),
    ) -> None:
        self.positions_m = {int(n): (float(x), float(y)) for n, (x, y) in positions_m.items()}
        self.edges = sorted({edge_key(a, b) for a, b in edges if a != b})
        self.adj = adjacency(self.edges, self.positions_m)
        self.footprint_radius_m = footprint_radius_m
        self.waiting = set(self.positions_m) - {int(n) for n in no_waiting}
        # every resource conflicts with itself; a mutex group adds its members to each other's
        self._conflicts: dict[Resource, set[Resource]] = {}
        self.mutex_groups: list[frozenset[Resource]] = []
        pos, reach_m = self.positions_m, 2 * footprint_radius_m
        for (n, pn), (m, pm) in itertools.combinations(sorted(pos.items()), 2):
            if math.dist(pn, pm) < reach_m:
                self._group([Resource.node(n), Resource.node(m)])
        # a robot standing on a node and one driving an edge that passes within reach of it
        for n, pn in sorted(pos.items()):
            for a, b in self.edges:
                if n not in (a, b) and _point_segment_m(pn, pos[a], pos[b]) < reach_m:
                    self._group([Resource.node(n), Resource.edge(a, b)])
        # two robots driving edges that cross, or pass within reach of each other
        for (a, b), (c, d) in itertools.combinations(self.edges, 2):
            if len({a, b, c, d}) == 4 and _segments_m(pos[a], pos[b], pos[c], pos[d]) < reach_m:
                self._group([Resource.edge(a, b), Resource.edge(c, d)])

    def _group(self, members: list[Resource]) -> None:
        self.mutex_groups.append(frozenset(members))
        for r in members:
            self._conflicts.setdefault(r, set()).update(members)

    def conflicts(self, r: Resource) -> set[Resource]:
        """The resources no other robot may hold while one holds `r` (`r` included)."""
        return self._conflicts.get(r, set()) | {r}


@dataclass(frozen=True)
class Hold:
    """What one robot holds: its released base `route` (the node it stands on first) and when
    its controller last reported."""

    route: tuple[int, ...]
    reported_s: float


@dataclass(frozen=True)
class Grant:
    """The answer to a request: the `base` released (empty when refused: the robot waits where
    it stands) and, when refused, the robots holding what it asked for."""

    base: tuple[int, ...]
    blocked_by: frozenset[str] = frozenset()

    @property
    def granted(self) -> bool:
        return bool(self.base)


class TrafficError(ValueError):
    """A request the table cannot take (a node off the map, a route not along edges, a node
    the robot does not hold)."""


class ReservationTable:
    """Who holds which nodes and edges, and who waits for whom. Not thread-safe: the
    controller serialises its calls."""

    def __init__(self, graph: TrafficGraph, *, base_hops: int = BASE_HOPS,
                 lease_s: float = LEASE_S) -> None:
        if base_hops < 1 or lease_s <= 0:
            raise ValueError("base_hops must be >= 1 and lease_s > 0")
        self.graph = graph
        self.base_hops, self.lease_s = base_hops, lease_s
        self.holds: dict[str, Hold] = {}
        self.waiting_for: dict[str, frozenset[str]] = {}

    # -- the robots' reports --
    def place(self, robot: str, node: int, now_s: float) -> frozenset[str]:
        """`robot` stands on `node` (it joins the fleet, or the controller restarted without
        its holdings): it holds that node. Returns the other robots whose holdings conflict
        with it (a robot cannot be refused the floor it stands on; the caller reports them)."""
        self._check_route([node])
        self.holds[robot] = Hold((int(node),), now_s)
        self.waiting_for.pop(robot, None)
        return self._holders_of(robot, route_resources([node]))

    def restore(self, robot: str, route: Sequence[int], now_s: float) -> None:
        """`robot` holds `route` (as a table kept before a restart says), with a fresh lease."""
        route = [int(n) for n in route]
        self._check_route(route)
        self.holds[robot] = Hold(tuple(route), now_s)

    def request(self, robot: str, route: Sequence[int], now_s: float) -> Grant:
        """Release `robot` the base of `route` (its first node the one it stands on, which it
        holds), all at once, or nothing. A robot with nothing to drive (a route of one node)
        is granted that node."""
        route = [int(n) for n in route]
        self._check_route(route)
        hold = self.holds.get(robot)
        if hold is None or hold.route[0] != route[0]:
            raise TrafficError(f"robot {robot} does not stand on node {route[0]} "
                               f"(it holds {list(hold.route) if hold else 'nothing'})")
        base = route[:self._base_end(route) + 1]
        # the node it stands on is not asked for: it is there (two robots placed on one node
        # by a careless start must still be able to drive apart)
        blockers = self._holders_of(robot, route_resources(base)[1:])
        if blockers:
            self.holds[robot] = Hold(hold.route, now_s)
            self.waiting_for[robot] = blockers
            return Grant((), blockers)
        self.holds[robot] = Hold(tuple(base), now_s)
        self.waiting_for.pop(robot, None)
        return Grant(tuple(base))

    def passed(self, robot: str, node: int, now_s: float) -> None:
        """`robot` reached `node` of its base: what lies behind it is freed."""
        hold = self.holds.get(robot)
        if hold is None or node not in hold.route:
            raise TrafficError(f"robot {robot} holds no node {node}")
        self.holds[robot] = Hold(hold.route[hold.route.index(node):], now_s)

    def renew(self, robot: str, now_s: float) -> None:
        """`robot`'s controller is still there (it holds on while it waits or drives)."""
        if robot in self.holds:
            self.holds[robot] = Hold(self.holds[robot].route, now_s)

    def release(self, robot: str) -> None:
        """`robot` leaves the fleet (or the table): all it held is free."""
        self.holds.pop(robot, None)
        self.waiting_for.pop(robot, None)

    def expire(self, now_s: float) -> list[str]:
        """Free the holdings of every robot not heard from for `lease_s`; returns them."""
        gone = sorted(r for r, h in self.holds.items() if now_s - h.reported_s > self.lease_s)
        for r in gone:
            self.release(r)
        return gone

    # -- what the fleet looks like --
    def held(self, robot: str) -> list[Resource]:
        hold = self.holds.get(robot)
        return route_resources(hold.route) if hold else []

    def deadlock(self) -> list[str] | None:
        """A cycle of the wait-for graph (robots in wait order, the smallest id first), or None."""
        for start in sorted(self.waiting_for):
            path, seen = [start], {start}
            # depth first over who waits for whom, deterministic by id
            stack = [iter(sorted(self.waiting_for.get(start, ())))]
            while stack:
                nxt = next(stack[-1], None)
                if nxt is None:
                    stack.pop()
                    seen.discard(path.pop())
                    continue
                if nxt == start:
                    return path[:]
                if nxt in seen or nxt < start:
                    continue  # a cycle through a smaller id was looked for from it already
                path.append(nxt)
                seen.add(nxt)
                stack.append(iter(sorted(self.waiting_for.get(nxt, ()))))
        return None

    def break_deadlock(self, cycle: Sequence[str], route_of: Mapping[str, Sequence[int]]
                       ) -> tuple[str, list[int]] | None:
        """Re-plan one robot of `cycle` around the others' holdings: the first (by id, from the
        last) with a way round to its goal (`route_of[robot][-1]`). A way round avoids every
        node the others hold but the goal; failing that for every robot, it avoids only the
        edges of its route that lead into their holdings (it will pass where they stand once
        they have moved on). Returns the robot and its new route, or None (an unresolved
        deadlock: the caller reports it; two robots swapping the ends of a corridor have no
        way round)."""
        for wide in (True, False):
            for robot in sorted(cycle, reverse=True):
                route = [int(n) for n in route_of[robot]]
                others = {c for o in self.holds if o != robot
                          for r in self.held(o) for c in self.graph.conflicts(r)}
                blocked = {edge_key(a, b) for a, b in itertools.pairwise(route)
                           if Resource.edge(a, b) in others or Resource.node(b) in others}
                if wide:
                    blocked |= {edge_key(a, b) for a, b in self.graph.edges
                                if Resource.edge(a, b) in others
                                or ({a, b} - {route[-1]}) & {r.a for r in others if r.is_node}}
                if not blocked:
                    continue
                try:
                    new = astar(self.graph.adj, route[0], route[-1], self.graph.positions_m,
                                blocked=blocked)
                except NoPathError:
                    continue
                return robot, new
        return None

    def base_of(self, route: Sequence[int]) -> list[int]:
        """The base `request` would release of `route`."""
        return [int(n) for n in route[:self._base_end(route) + 1]]

    # -- inside --
    def _base_end(self, route: Sequence[int]) -> int:
        """The index of the base's last node: the first node where a robot may wait at least
        `base_hops` ahead, or the route's end."""
        for k in range(min(self.base_hops, len(route) - 1), len(route)):
            if route[k] in self.graph.waiting:
                return k
        return len(route) - 1

    def _holders_of(self, robot: str, wanted: Iterable[Resource]) -> frozenset[str]:
        """The other robots holding anything that conflicts with `wanted`."""
        blocked = set().union(*(self.graph.conflicts(r) for r in wanted))
        return frozenset(o for o in self.holds
                         if o != robot and not blocked.isdisjoint(self.held(o)))

    def _check_route(self, route: Sequence[int]) -> None:
        if not route:
            raise TrafficError("an empty route")
        for n in route:
            if n not in self.graph.adj:
                raise TrafficError(f"node {n} is not on the map")
        for a, b in itertools.pairwise(route):
            if b not in self.graph.adj[a]:
                raise TrafficError(f"no edge {a}-{b} on the map")
