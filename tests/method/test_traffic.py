"""The reservation table (DESIGN §12): bases released all at once up to a waiting node, mutex
groups for crossings and near nodes, leases, and deadlocks detected and broken."""

from __future__ import annotations

import pytest

from shared.method.traffic import (
    Grant,
    ReservationTable,
    Resource,
    TrafficError,
    TrafficGraph,
    route_resources,
)

R_M = 0.36  # a footprint radius (the simulated robots')


def table(positions, edges, **kw) -> ReservationTable:
    no_waiting = kw.pop("no_waiting", ())
    return ReservationTable(TrafficGraph(positions, edges, R_M, no_waiting=no_waiting), **kw)


def drive(t: ReservationTable, robot: str, route: list[int], now_s: float = 0.0) -> Grant:
    """Request `route` and, if granted, report every node of the base passed."""
    g = t.request(robot, route, now_s)
    for n in g.base[1:]:
        t.passed(robot, n, now_s)
    return g


def test_two_robots_crossing_edges_take_turns() -> None:
    # an X: edges 0-1 and 2-3 cross at the origin, where there is no node
    t = table({0: (-2, 0), 1: (2, 0), 2: (0, -2), 3: (0, 2)}, [(0, 1), (2, 3)])
    assert t.graph.mutex_groups == [frozenset({Resource.edge(0, 1), Resource.edge(2, 3)})]
    t.place("a", 0, 0.0)
    t.place("b", 2, 0.0)
    assert t.request("a", [0, 1], 0.0).base == (0, 1)
    refused = t.request("b", [2, 3], 0.0)
    assert not refused.granted and refused.blocked_by == {"a"}
    assert t.waiting_for == {"b": {"a"}}
    t.passed("a", 1, 1.0)  # a is across: the crossing is free
    assert t.held("a") == [Resource.node(1)]
    assert t.request("b", [2, 3], 1.0).base == (2, 3)
    assert t.waiting_for == {}


def test_the_base_is_released_up_to_the_next_waiting_node_not_the_horizon() -> None:
    line = {n: (2.0 * n, 0.0) for n in range(6)}
    t = table(line, [(n, n + 1) for n in range(5)], no_waiting=[1, 2])
    t.place("a", 0, 0.0)
    g = t.request("a", [0, 1, 2, 3, 4, 5], 0.0)
    assert g.base == (0, 1, 2, 3)  # 1 and 2 are no place to stop: all at once up to 3
    assert t.held("a") == route_resources([0, 1, 2, 3])
    t.place("b", 5, 0.0)
    assert t.request("b", [5, 4], 0.0).base == (5, 4)  # 4 is horizon, never released to a


def test_head_on_on_one_edge_only_one_robot_enters_and_the_other_is_replanned() -> None:
    # a corridor 0-1-2-3 with a passing loop 1-4-2
    pos = {0: (0, 0), 1: (2, 0), 2: (4, 0), 3: (6, 0), 4: (3, 2)}
    t = table(pos, [(0, 1), (1, 2), (2, 3), (1, 4), (4, 2)])
    routes = {"a": [0, 1, 2, 3], "b": [3, 2, 1, 0]}
    t.place("a", 0, 0.0)
    t.place("b", 3, 0.0)
    assert drive(t, "a", routes["a"]).base == (0, 1)
    assert drive(t, "b", routes["b"]).base == (3, 2)
    routes["a"], routes["b"] = routes["a"][1:], routes["b"][1:]
    # each now wants the edge 1-2 into the node the other stands on
    assert not t.request("a", routes["a"], 1.0).granted
    assert not t.request("b", routes["b"], 1.0).granted
    assert Resource.edge(1, 2) not in t.held("a") + t.held("b")
    assert t.deadlock() == ["a", "b"]
    robot, new_route = t.break_deadlock(["a", "b"], routes)
    assert (robot, new_route) == ("b", [2, 4, 1, 0])  # round the loop
    routes["b"] = new_route
    assert drive(t, "b", routes["b"], 2.0).base == (2, 4)
    assert t.deadlock() is None
    assert drive(t, "a", routes["a"], 3.0).base == (1, 2)  # b left node 2
    assert drive(t, "b", [4, 1, 0], 4.0).base == (4, 1)  # a left node 1
    assert drive(t, "a", [2, 3], 5.0).base == (2, 3)
    assert drive(t, "b", [1, 0], 6.0).base == (1, 0)


def test_two_robots_swapping_ends_of_a_corridor_never_enter_it_and_the_deadlock_is_reported(
) -> None:
    line = {n: (2.0 * n, 0.0) for n in range(4)}
    t = table(line, [(0, 1), (1, 2), (2, 3)], no_waiting=[1, 2])
    t.place("a", 0, 0.0)
    t.place("b", 3, 0.0)
    routes = {"a": [0, 1, 2, 3], "b": [3, 2, 1, 0]}
    assert t.request("a", routes["a"], 0.0).blocked_by == {"b"}
    assert t.request("b", routes["b"], 0.0).blocked_by == {"a"}
    assert t.held("a") == [Resource.node(0)] and t.held("b") == [Resource.node(3)]
    assert t.deadlock() == ["a", "b"]
    assert t.break_deadlock(["a", "b"], routes) is None  # no way round: unresolved


def test_a_three_robot_cycle_is_detected_and_broken() -> None:
    # a triangle 0-1-2 round a hub 3; each robot wants the node the next one stands on
    pos = {0: (0, 0), 1: (4, 0), 2: (2, 3.5), 3: (2, 1.2)}
    t = table(pos, [(0, 1), (1, 2), (2, 0), (3, 0), (3, 1), (3, 2)])
    routes = {"a": [0, 1], "b": [1, 2], "c": [2, 0]}
    for robot, route in routes.items():
        t.place(robot, route[0], 0.0)
    for robot, route in routes.items():
        assert not t.request(robot, route, 0.0).granted
    assert t.waiting_for == {"a": {"b"}, "b": {"c"}, "c": {"a"}}
    assert t.deadlock() == ["a", "b", "c"]
    robot, new_route = t.break_deadlock(t.deadlock() or [], routes)
    assert (robot, new_route) == ("c", [2, 3, 0])
    assert drive(t, "c", new_route, 1.0).base == (2, 3)
    assert t.deadlock() is None
    # the cycle unwinds: b into 2, a into 1, c into 0
    assert drive(t, "b", [1, 2], 2.0).granted
    assert drive(t, "a", [0, 1], 3.0).granted
    assert drive(t, "c", [3, 0], 4.0).granted
    assert {r: t.held(r) for r in "abc"} == {
        "a": [Resource.node(1)], "b": [Resource.node(2)], "c": [Resource.node(0)]}


def test_a_lease_expires_when_a_robots_controller_stops_reporting() -> None:
    t = table({0: (0, 0), 1: (2, 0), 2: (4, 0)}, [(0, 1), (1, 2)], lease_s=10.0)
    t.place("a", 1, 0.0)
    t.place("b", 0, 0.0)
    assert not t.request("b", [0, 1, 2], 5.0).granted
    t.renew("a", 8.0)
    assert t.expire(14.0) == []
    assert t.holds["b"].reported_s == 5.0
    t.renew("b", 14.0)
    assert t.expire(17.0) == []  # a reported at 8 s: held until 18 s
    assert t.expire(18.5) == ["a"]  # b, renewed at 14 s, holds on
    assert t.held("a") == []
    assert t.request("b", [0, 1, 2], 18.5).base == (0, 1)


def test_nodes_closer_than_a_footprint_are_one_mutex_group() -> None:
    # two branches whose ends 2 and 4 are 0.5 m apart (< 2 x 0.36 m): one robot at a time
    pos = {0: (0, 0), 1: (2, 1), 2: (4, 0.25), 3: (2, -1), 4: (4, -0.25)}
    t = table(pos, [(0, 1), (1, 2), (0, 3), (3, 4)])
    assert frozenset({Resource.node(2), Resource.node(4)}) in t.graph.mutex_groups
    t.place("a", 2, 0.0)
    t.place("b", 3, 0.0)
    assert t.request("b", [3, 4], 0.0).blocked_by == {"a"}
    assert t.request("b", [3, 0], 0.0).granted  # elsewhere is free
    t.place("b", 3, 1.0)
    t.request("a", [2, 1], 1.0)
    t.passed("a", 1, 2.0)
    assert t.request("b", [3, 4], 2.0).base == (3, 4)


def test_robots_placed_on_one_node_can_drive_apart() -> None:
    t = table({0: (0, 0), 1: (2, 0), 2: (-2, 0)}, [(0, 1), (0, 2)])
    t.place("a", 0, 0.0)
    assert t.place("b", 0, 0.0) == {"a"}  # reported, not refused: b is there
    assert t.request("a", [0, 1], 0.0).base == (0, 1)
    assert not t.request("b", [0, 1], 0.0).granted  # but not onto a's way
    assert t.request("b", [0, 2], 0.0).base == (0, 2)


def test_an_edge_passing_near_a_node_or_another_edge_shares_its_floor() -> None:
    # edge 0-1 runs 0.5 m beside node 4, and edge 2-3 runs 0.5 m beside it, longer both ways
    pos = {0: (0, 0), 1: (4, 0), 2: (-3, 0.5), 3: (7, 0.5), 4: (2, -0.5), 5: (2, -3)}
    t = table(pos, [(0, 1), (2, 3), (4, 5)])
    groups = t.graph.mutex_groups
    assert frozenset({Resource.node(4), Resource.edge(0, 1)}) in groups
    assert frozenset({Resource.edge(0, 1), Resource.edge(2, 3)}) in groups
    assert frozenset({Resource.node(0), Resource.edge(2, 3)}) in groups
    assert frozenset({Resource.node(5), Resource.edge(0, 1)}) not in groups  # 3 m away
    t.place("a", 4, 0.0)
    t.place("b", 0, 0.0)
    t.place("c", 2, 0.0)
    assert t.request("b", [0, 1], 0.0).blocked_by == {"a"}  # a stands beside the way
    t.request("a", [4, 5], 0.0)
    t.passed("a", 5, 1.0)
    assert t.request("b", [0, 1], 1.0).granted
    assert t.request("c", [2, 3], 1.0).blocked_by == {"b"}  # side by side: one at a time
    t.passed("b", 1, 2.0)
    assert t.request("c", [2, 3], 2.0).blocked_by == {"b"}  # b stands beside it, at node 1


def test_bad_requests_are_refused_and_leave_the_table_as_it_was() -> None:
    t = table({0: (0, 0), 1: (2, 0), 2: (4, 0)}, [(0, 1), (1, 2)])
    t.place("a", 0, 0.0)
    before = dict(t.holds)
    for robot, route in [("a", [0, 2]), ("a", [0, 9]), ("a", []), ("a", [1, 2]), ("x", [0, 1])]:
        with pytest.raises(TrafficError):
            t.request(robot, route, 1.0)
    with pytest.raises(TrafficError):
        t.passed("a", 2, 1.0)
    assert t.holds == before and t.waiting_for == {}
