"""Parking and yielding (DESIGN §12, issue #26): robots at rest move off the ways the others
need, by ways the reservation table grants at once."""

from __future__ import annotations

from shared.method.parking import (
    back_off,
    floor_of,
    make_way,
    park_route,
    parking_nodes,
    through_way_score,
    yield_route,
)
from shared.method.traffic import ReservationTable, Resource, TrafficGraph

R_M = 0.36  # a footprint radius (the simulated robots')

# a corridor 0-1-2-3-4 along y = 0, 2 m between nodes, with two dead-end bays off node 2
# (5, 2 m north) and off node 1 (6, 2 m south)
CORRIDOR = {0: (0.0, 0.0), 1: (2.0, 0.0), 2: (4.0, 0.0), 3: (6.0, 0.0), 4: (8.0, 0.0),
            5: (4.0, 2.0), 6: (2.0, -2.0)}
CORRIDOR_EDGES = [(0, 1), (1, 2), (2, 3), (3, 4), (2, 5), (1, 6)]


def corridor() -> ReservationTable:
    return ReservationTable(TrafficGraph(CORRIDOR, CORRIDOR_EDGES, R_M))


def test_the_dead_ends_are_the_parking_nodes() -> None:
    graph = TrafficGraph(CORRIDOR, CORRIDOR_EDGES, R_M)
    assert through_way_score(graph, 5) == 1 and through_way_score(graph, 2) == 3
    # dead ends first (the bays and the corridor's ends), by id; then the through-way
    assert parking_nodes(graph, 4) == [0, 4, 5, 6]
    assert parking_nodes(graph, 100)[-2:] == [1, 2]


def test_a_robot_in_the_way_of_a_waiting_one_moves_into_a_bay_the_table_grants() -> None:
    t = corridor()
    t.place("a", 1, 0.0)
    t.place("b", 2, 0.0)  # b stands in the corridor, idle
    route = [1, 2, 3, 4]
    assert not t.request("a", route, 0.0).granted  # a's base 1-2 needs node 2
    moves = yield_route(t, "a", {"a": route, "b": [2]}, at_rest={"b"})
    assert moves == [("b", [2, 5])]  # the nearest node off a's route: bay 5, not bay 6
    assert t.request("b", [2, 5], 0.0).granted
    t.passed("b", 5, 1.0)
    assert t.request("a", route, 1.0).granted  # out of the way


def test_a_blocker_that_drives_is_not_moved_and_a_waiting_robot_is() -> None:
    t = corridor()
    t.place("a", 1, 0.0)
    t.place("b", 2, 0.0)
    t.request("a", [1, 2], 0.0)
    # b drives (not at rest): it frees the way itself
    assert yield_route(t, "a", {"a": [1, 2], "b": [2, 3, 4]}, at_rest=set()) == []
    # b waits itself: it steps off a's route (onward, here)
    assert yield_route(t, "a", {"a": [1, 2], "b": [2, 3, 4]}, at_rest={"b"}) == [
        ("b", [2, 3])]


def test_every_blocker_moves_or_none_does() -> None:
    t = corridor()
    t.place("a", 0, 0.0)
    t.place("b", 1, 0.0)
    t.place("c", 3, 0.0)
    route = [0, 1, 2, 3, 4]
    t.request("a", route, 0.0)
    assert t.waiting_for["a"] == {"b"}
    moves = yield_route(t, "a", {"a": route, "b": [1], "c": [3]}, at_rest={"b", "c"})
    assert moves == [("b", [1, 6])]  # off a's whole route; c will be asked when a gets there
    # c drives: it is not asked, b still is (c is not a's blocker)
    assert yield_route(t, "a", {"a": route, "b": [1], "c": [3, 4]}, at_rest={"b"}) == [
        ("b", [1, 6])]


def test_a_parked_robot_stays_and_one_in_the_way_drives_to_the_nearest_free_bay() -> None:
    t = corridor()
    parking = parking_nodes(t.graph, 4)
    t.place("a", 0, 0.0)
    t.place("b", 5, 0.0)
    assert park_route(t, "b", parking, {"a": [0, 1, 2, 3, 4]}) == [5]  # parked already
    t.release("b")
    t.place("b", 2, 0.0)
    # bay 5 is nearest; node 4 is on a's route, node 0 is a's
    assert park_route(t, "b", parking, {"a": [0, 1, 2, 3, 4]}) == [2, 5]
    t.place("c", 5, 0.0)  # bay 5 taken: bay 6, through node 1
    assert park_route(t, "b", parking, {"a": [0, 1, 2, 3, 4], "c": [5]}) == [2, 1, 6]


def test_a_robot_walled_in_by_an_idle_one_re_plans_round_it() -> None:
    # a square 0-1-2-3 and a second way 0-4-5-2 round it: c idle on 1, d idle on 3
    pos = {0: (0.0, 0.0), 1: (2.0, 0.0), 2: (2.0, 2.0), 3: (0.0, 2.0), 4: (-2.0, -2.0),
           5: (4.0, 4.0)}
    t = ReservationTable(TrafficGraph(
        pos, [(0, 1), (1, 2), (2, 3), (3, 0), (0, 4), (4, 5), (5, 2)], R_M))
    t.place("a", 0, 0.0)
    t.place("c", 1, 0.0)
    t.place("d", 3, 0.0)
    route = [0, 1, 2]
    assert not t.request("a", route, 0.0).granted
    routes = {"a": route, "c": [1], "d": [3]}
    assert t.waiting_for["a"] == {"c"}
    # c's ways off a's route lead through 2 to 3, d's, or to 5 (and 5 only by 2)...
    moves = make_way(t, "a", routes, at_rest={"c", "d"}, idle={"c", "d"})
    assert moves == [("c", [1, 2, 5])]  # ...so it steps aside to 5
    t.place("e", 5, 0.0)  # 5 taken as well: c cannot move, and a re-plans round it, not by 3
    routes["e"] = [5]
    assert yield_route(t, "a", routes, at_rest={"c", "d", "e"}) == []
    assert make_way(t, "a", routes, at_rest={"c", "d", "e"}, idle={"c", "d", "e"}) == []
    t.release("d")
    del routes["d"]
    assert make_way(t, "a", routes, at_rest={"c", "e"}, idle={"c", "e"}) == [("c", [1, 2, 3])]


def test_a_robot_whose_target_pocket_it_walls_off_steps_aside_first() -> None:
    # a wants bay 5, where b stands idle: b's only way out is node 2, a's node
    t = corridor()
    t.place("a", 2, 0.0)
    t.place("b", 5, 0.0)
    routes = {"a": [2, 5], "b": [5]}
    assert not t.request("a", [2, 5], 0.0).granted
    assert t.waiting_for["a"] == {"b"}
    # b cannot yield (walled in by a), and there is no way round it to the bay
    assert yield_route(t, "a", routes, at_rest={"a", "b"}) == []
    assert make_way(t, "a", routes, at_rest={"a", "b"}, idle={"b"}, may_back_off=False) == []
    # a steps aside off b's way out (5-2-1, to the nearest node off a's route), to node 3,
    # and b is given its way out, which it gets once a has left
    moves = make_way(t, "a", routes, at_rest={"a", "b"}, idle={"b"})
    assert moves == [("a", [2, 3]), ("b", [5, 2, 1])]
    assert t.request("a", [2, 3], 0.0).granted  # granted at once
    assert not t.request("b", [5, 2, 1], 0.0).granted
    t.passed("a", 3, 1.0)
    assert t.request("b", [5, 2, 1], 1.0).granted
    # a, aside, re-plans to its target and waits for b, which drives
    assert not t.request("a", [3, 2, 5], 1.0).granted
    assert back_off(t, "a", {"a": [3, 2, 5], "b": [5, 2, 1]}, at_rest={"a"}, idle=()) == []
    t.passed("b", 2, 2.0)
    assert t.request("b", [2, 1], 2.0).granted
    t.passed("b", 1, 3.0)
    assert t.request("a", [3, 2, 5], 3.0).granted  # on to the bay


def test_a_robot_does_not_step_aside_when_the_blocker_is_walled_in_by_others() -> None:
    # b in bay 5, a on 2 wanting it, c idle on 1 and d idle on 3: b's ways out (by 2) end on
    # nodes c and d hold or beyond them, so a stepping aside frees nothing
    t = corridor()
    for robot, node in (("a", 2), ("b", 5), ("c", 1), ("d", 3)):
        t.place(robot, node, 0.0)
    routes = {"a": [2, 5], "b": [5], "c": [1], "d": [3]}
    assert not t.request("a", [2, 5], 0.0).granted
    assert back_off(t, "a", routes, at_rest={"a", "b", "c", "d"}, idle={"b", "c", "d"}) == []


def test_a_robot_does_not_step_aside_for_a_blocker_with_work_of_its_own() -> None:
    # as above, but b in the bay waits itself (for a): it re-plans or yields, a stays
    t = corridor()
    t.place("a", 2, 0.0)
    t.place("b", 5, 0.0)
    routes = {"a": [2, 5], "b": [5, 2, 3]}
    assert not t.request("a", [2, 5], 0.0).granted
    assert back_off(t, "a", routes, at_rest={"a", "b"}, idle=()) == []
    # the same robots with b idle: a steps aside
    assert back_off(t, "a", routes, at_rest={"a", "b"}, idle={"b"}) == [
        ("a", [2, 3]), ("b", [5, 2, 1])]


def test_floor_of_a_route_holds_what_shares_its_floor() -> None:
    graph = TrafficGraph({0: (0.0, 0.0), 1: (2.0, 0.0), 2: (2.0, 0.5)}, [(0, 1), (1, 2)], R_M)
    floor = floor_of(graph, [[0, 1]])
    assert Resource.node(2) in floor  # 0.5 m from node 1: within two footprint radii
    assert Resource.edge(0, 1) in floor and Resource.node(0) in floor
