"""Parking and yielding: a robot at rest moves off the ways the others need (DESIGN §12).

A reservation table keeps two robots off one node, but a robot at rest holds the node it stands
on: one that has finished its work, or one that waits for a robot that waits for it, walls off
the others on a dense map. Fleet managers do not leave it there: Open-RMF sends an idle robot
to a parking spot and has a robot in the way of another's plan move aside (its *responsive
wait*); VDA 5050's master sends the same robot an order to a waiting position. Here:

- **Parking nodes** are the map's nodes where a robot may wait that lie most off the
  through-ways: fewest edges and fewest resources sharing their floor (`parking_nodes`).
- A robot with no work left **parks**: it drives to the nearest parking node whose floor is off
  every other robot's route and free now (`park_route`).
- A robot at rest (idle, or waiting itself) whose node another robot's route needs **yields**:
  it drives to the nearest node off that route (and the others'), by a way free now
  (`yield_route`); the one it blocked then gets its base. A yielding robot that has work
  re-plans to its target from where it stepped aside.

Every route returned here is one the table would grant now (no resource of it conflicts with
what another robot holds), so a robot asked to move can; pure functions of the table.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Collection, Iterable, Mapping, Sequence

from shared.method.astar import NoPathError, astar
from shared.method.traffic import ReservationTable, Resource, TrafficGraph, route_resources


def through_way_score(graph: TrafficGraph, node: int) -> int:
    """How much a robot standing on `node` is in the way: its edges plus the other resources
    sharing its floor (a dead end far from everything scores 1)."""
    return len(graph.adj[node]) + len(graph.conflicts(Resource.node(node))) - 1


def parking_nodes(graph: TrafficGraph, count: int) -> list[int]:
    """The `count` nodes where a robot may wait that are least in the way (lowest
    `through_way_score`, then lowest id), in that order; only nodes with an edge."""
    usable = [n for n in graph.waiting if graph.adj.get(n)]
    return sorted(usable, key=lambda n: (through_way_score(graph, n), n))[:max(0, count)]


def floor_of(graph: TrafficGraph, routes: Iterable[Sequence[int]]) -> set[Resource]:
    """Every resource that conflicts with some resource of `routes`."""
    out: set[Resource] = set()
    for route in routes:
        for r in route_resources(list(route)):
            out |= graph.conflicts(r)
    return out


def free_route(table: ReservationTable, robot: str, ends: Collection[int],
               avoid: set[Resource], through: Collection[str] = ()) -> list[int] | None:
    """The shortest route [m] from the node `robot` stands on to a node of `ends` whose floor is
    off `avoid`, through nodes and edges no other robot's holdings conflict with (the table
    would grant it now) — the holdings of the robots `through` aside (they are to move out of
    the way first); `[here]` when `here` is such a node; None when there is none."""
    hold = table.holds.get(robot)
    if hold is None:
        return None
    graph, here = table.graph, hold.route[0]
    taken = floor_of(graph, [h.route for o, h in table.holds.items()
                             if o != robot and o not in through])

    def good_end(n: int) -> bool:
        return n in ends and not graph.conflicts(Resource.node(n)) & avoid

    # Dijkstra over the free floor, by distance driven
    pos = graph.positions_m
    best = {here: 0.0}
    came: dict[int, int] = {}
    heap = [(0.0, here)]
    while heap:
        d, n = heapq.heappop(heap)
        if d > best[n]:
            continue
        if good_end(n):
            path = [n]
            while path[-1] != here:
                path.append(came[path[-1]])
            return path[::-1]
        for m in graph.adj[n]:
            if Resource.node(m) in taken or Resource.edge(n, m) in taken:
                continue
            dm = d + math.dist(pos[n], pos[m])
            if dm < best.get(m, math.inf):
                best[m], came[m] = dm, n
                heapq.heappush(heap, (dm, m))
    return None


def park_route(table: ReservationTable, robot: str, parking: Collection[int],
               routes: Mapping[str, Sequence[int]]) -> list[int] | None:
    """Where a robot with no work left goes: the nearest node of `parking` off the floor of
    every other robot's route (`routes`: robot -> route still to drive, its parking drive
    included) by a way free now; None when none is (it stays, and yields when asked)."""
    avoid = floor_of(table.graph, [r for o, r in routes.items() if o != robot])
    return free_route(table, robot, parking, avoid)


def yield_route(table: ReservationTable, waiting: str, routes: Mapping[str, Sequence[int]],
                at_rest: Collection[str]) -> list[tuple[str, list[int]]]:
    """The robots that move aside for `waiting` (refused its base), and their ways: every one
    of its blockers, when all of them are at rest (`at_rest`: idle, or waiting themselves) and
    each has a way free now to the nearest node off the floor of `waiting`'s route
    (`routes[waiting]`), of the routes of the robots driving, and of the ways of the blockers
    before it (by id) — or, where no node off the whole route is within reach, off the base it
    asked for (it moves on ahead, and yields again when the waiting robot gets there); else none (a blocker that drives frees the way itself, and moving some
    blockers of a robot that stays refused only sends them back and forth)."""
    blockers = sorted(table.waiting_for.get(waiting, ()))
    if not blockers or any(b not in at_rest or b not in table.holds for b in blockers):
        return []
    graph = table.graph
    route = list(routes.get(waiting, table.holds[waiting].route))
    mine = floor_of(graph, [route])
    base = floor_of(graph, [table.base_of(route)])
    driving = floor_of(graph, [r for o, r in routes.items()
                               if o not in blockers and o != waiting and o not in at_rest])
    ends = [n for n in graph.waiting if graph.adj.get(n)]
    out: list[tuple[str, list[int]]] = []
    for b in blockers:
        taken = mine | floor_of(graph, [w for _, w in out])
        way = free_route(table, b, ends, taken | driving)
        if way is None:  # no node off every route: off the waiting robot's is enough
            way = free_route(table, b, ends, taken)
        if way is None:
            way = free_route(table, b, ends, base | floor_of(graph, [w for _, w in out]))
        if way is None or len(way) < 2:
            return []
        out.append((b, way))
    return out


def back_off(table: ReservationTable, waiting: str, routes: Mapping[str, Sequence[int]],
             at_rest: Collection[str], idle: Collection[str]) -> list[tuple[str, list[int]]]:
    """`waiting` (refused its base) steps aside so that its blockers can move out of its way,
    when one of them, `idle`, is walled in by it (a target in a pocket whose only way out is
    the waiting robot's node) and all are at rest (one walled in that waits itself has work of
    its own: it re-plans or yields, and backing off for it only adds moves): `waiting`'s way,
    free now, to the nearest node off the floor of the blockers' ways out — off the routes of
    the robots driving too, where one is within reach — then every blocker's way out to the
    nearest node off the floor of `waiting`'s route, through what `waiting` holds (granted once
    it has left). Both or neither; [] when not needed or not possible. `waiting`, aside,
    re-plans to its target and waits for the blockers, which drive by then."""
    blockers = sorted(table.waiting_for.get(waiting, ()))
    if not blockers or any(b not in at_rest or b not in table.holds for b in blockers):
        return []
    graph = table.graph
    mine = floor_of(graph, [routes.get(waiting, table.holds[waiting].route)])
    ends = [n for n in graph.waiting if graph.adj.get(n)]
    outs: list[tuple[str, list[int]]] = []
    walled_in = False
    for b in blockers:
        off = mine | floor_of(graph, [w for _, w in outs])
        out = free_route(table, b, ends, off)
        if out is None:  # its only ways out lead through what the waiting robot holds
            if b not in idle:
                return []  # one waiting itself is on its way out: it re-plans or yields
            walled_in = True
            out = free_route(table, b, ends, off, through={waiting})
        if out is None or len(out) < 2:
            return []
        outs.append((b, out))
    if not walled_in:
        return []
    clear = floor_of(graph, [w for _, w in outs])
    driving = floor_of(graph, [r for o, r in routes.items()
                               if o not in blockers and o != waiting and o not in at_rest])
    way = (free_route(table, waiting, ends, clear | driving)
           or free_route(table, waiting, ends, clear))
    return [(waiting, way), *outs] if way is not None and len(way) > 1 else []


def make_way(table: ReservationTable, waiting: str, routes: Mapping[str, Sequence[int]],
             at_rest: Collection[str], idle: Collection[str] = (), *,
             may_back_off: bool = True) -> list[tuple[str, list[int]]]:
    """What lets `waiting` (refused its base) on: its blockers at rest moving aside
    (`yield_route`), or, when they cannot and all of them are `idle` (they will not move on
    their own), its own way round what they hold to its target (`routes[waiting][-1]`), or,
    when there is none and they are walled in by `waiting` itself, its stepping aside first
    (`back_off`, with its blockers' ways out; `may_back_off=False` leaves that out): a move of
    `waiting` itself is told from a way round by its end, which is not the target. [] when
    none is possible (it waits on)."""
    moves = yield_route(table, waiting, routes, at_rest)
    if moves:
        return moves
    around = _round_the_idle(table, waiting, routes, idle)
    if around:
        return around
    return back_off(table, waiting, routes, at_rest, idle) if may_back_off else []


def _round_the_idle(table: ReservationTable, waiting: str, routes: Mapping[str, Sequence[int]],
                    idle: Collection[str]) -> list[tuple[str, list[int]]]:
    """`waiting`'s way round what its blockers hold, when all of them are `idle`; [] when
    there is none."""
    route = routes.get(waiting)
    blockers = table.waiting_for.get(waiting, frozenset())
    if route is None or len(route) < 2 or not blockers or not blockers <= set(idle):
        return []
    # round every node and edge whose floor another robot holds (the goal's node aside: a
    # way through a robot that will not move is no way)
    graph = table.graph
    taken = floor_of(graph, [h.route for o, h in table.holds.items() if o != waiting])
    blocked = [(a, b) for a, b in graph.edges if Resource.edge(a, b) in taken
               or any(Resource.node(n) in taken for n in {a, b} - {route[-1]})]
    try:
        new = astar(graph.adj, route[0], route[-1], graph.positions_m, blocked=blocked)
    except NoPathError:
        return []
    return [] if new == list(route) else [(waiting, new)]

