"""The controller's traffic control (issue #26): the right of way asked before each hop, nodes
passed reported, waits bounded, deadlocks left by one robot, leases, and the reservations kept
in the goal store across a controller restart."""

from __future__ import annotations

import sqlite3
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest

from services.common.goals.store import GoalStore, StateCorrupt, open_store
from services.controller.traffic import FleetTraffic, TrafficEvent, TrafficParams
from shared.method.navigation import Canceled, MissionEvents, NodeApproach
from shared.method.traffic import Resource, TrafficGraph
from tests.support.scripted_system import FAST, ROBOT, System
from tests.support.service_harness import WAIT_S

# a corridor 0-1-2-3 with a passing loop 1-4-2
POSITIONS = {0: (0.0, 0.0), 1: (2.0, 0.0), 2: (4.0, 0.0), 3: (6.0, 0.0), 4: (3.0, 2.0)}
EDGES = [(0, 1), (1, 2), (2, 3), (1, 4), (4, 2)]
QUICK = TrafficParams(wait_bound_s=0.5, poll_s=0.02)


def fleet(store: GoalStore, params: TrafficParams = QUICK, alive=lambda r: True,
          **kw) -> FleetTraffic:
    return FleetTraffic(TrafficGraph(POSITIONS, EDGES, params.footprint_radius_m), store,
                        params, alive=alive, **kw)


def never() -> bool:
    return False


def test_a_robot_waits_for_the_base_another_holds_until_that_one_passes() -> None:
    traffic = fleet(GoalStore(), TrafficParams(wait_bound_s=30.0, poll_s=0.02))
    events: list[TrafficEvent] = []
    traffic.listeners.append(events.append)
    assert traffic.may_hop("a", [1, 2, 3], never)
    granted = threading.Event()
    t = threading.Thread(target=lambda: traffic.may_hop("b", [0, 1, 2], never) and granted.set())
    t.start()
    try:
        assert not granted.wait(0.3)  # node 1 is a's
        assert traffic.snapshot()["waiting_for"] == {"b": ["a"]}
        traffic.passed("a", 2)
        assert granted.wait(10.0)
    finally:
        t.join(10.0)
    snap = traffic.snapshot()
    assert snap["holds"]["b"]["nodes"] == [0, 1] and snap["holds"]["a"]["nodes"] == [2]
    assert snap["waits_total"] == 1 and snap["wait_s_total"] > 0
    assert [(e.kind, e.robot_id) for e in events] == [
        ("granted", "a"), ("waiting", "b"), ("granted", "b")]
    assert events[1].others == ("a",)


def test_a_wait_is_bounded_and_a_stopped_mission_stops_waiting() -> None:
    traffic = fleet(GoalStore())
    assert traffic.may_hop("a", [1, 2], never)
    assert not traffic.may_hop("b", [0, 1], never)  # 0.5 s, then recovery re-plans
    assert traffic.snapshot()["waiting_for"] == {}
    with pytest.raises(Canceled):
        traffic.may_hop("b", [0, 1], lambda: True)
    assert traffic.table.held("b") == [Resource.node(0)]  # still where it stands, nothing more


def test_in_a_deadlock_one_robot_leaves_the_wait_at_once() -> None:
    traffic = fleet(GoalStore(), TrafficParams(wait_bound_s=30.0, poll_s=0.02))
    traffic.passed("a", 1)
    traffic.passed("b", 2)
    out: dict[str, bool] = {}
    t = threading.Thread(target=lambda: out.setdefault("a", traffic.may_hop("a", [1, 2, 3],
                                                                             never)))
    t.start()
    try:
        # b, wanting a's node, closes the cycle; the table re-plans b (round the loop)
        assert traffic.may_hop("b", [2, 1, 0], never) is False
        assert traffic.snapshot()["deadlocks_total"] == 1
        assert traffic.may_hop("b", [2, 4, 1, 0], never)
        traffic.passed("b", 4)
        t.join(10.0)
    finally:
        t.join(10.0)
    assert out == {"a": True}


def test_a_silent_robots_reservations_expire() -> None:
    now = [0.0]
    store = GoalStore()
    silent: set[str] = set()
    traffic = fleet(store, TrafficParams(lease_s=5.0, wait_bound_s=1.0, poll_s=0.01),
                    alive=lambda r: r not in silent, clock=lambda: now[0])
    assert traffic.may_hop("a", [1, 2], never)
    silent.add("a")
    now[0] = 4.0
    with pytest.raises(Canceled):  # refused: a's lease runs to 5 s (then b gives up)
        traffic.may_hop("b", [0, 1], lambda: True)
    assert traffic.snapshot()["holds"]["a"]["nodes"] == [1, 2]
    now[0] = 5.5
    assert traffic.may_hop("b", [0, 1], never)
    assert "a" not in traffic.snapshot()["holds"]
    assert store.traffic_holds() == {"b": (0, 1)}


def test_gate_asks_before_each_hop_and_reports_each_node_reached() -> None:
    traffic = fleet(GoalStore())
    seen: list[int] = []
    events = traffic.gate("a", MissionEvents(on_node_reached=lambda ap: seen.append(ap.node)),
                          never)
    assert events.on_plan is not None and events.may_hop is not None
    assert events.on_node_reached is not None
    events.on_plan([0, 1, 2, 3])
    assert events.may_hop(0, 1)
    assert traffic.table.holds["a"].route == (0, 1)
    events.on_node_reached(NodeApproach(1, 0, 10))
    assert seen == [1] and traffic.table.holds["a"].route == (1,)


def test_reservations_survive_a_controller_restart(tmp_path: Path) -> None:
    path = tmp_path / "goals.sqlite3"
    store = open_store(path)
    first = fleet(store)
    assert first.may_hop("a", [1, 2, 3], never)
    first.passed("b", 3)
    store.close()
    store = open_store(path)  # the next controller
    try:
        again = fleet(store)
        assert {r: h.route for r, h in again.table.holds.items()} == {"a": (1, 2), "b": (3,)}
        assert not again.may_hop("c", [0, 1], never)  # node 1 is still a's
        assert again.may_hop("b", [3, 2], never) is False  # and node 2
        again.passed("a", 2)
        assert again.may_hop("c", [0, 1], never)
    finally:
        store.close()


def test_a_reservation_off_the_new_map_is_dropped(tmp_path: Path) -> None:
    store = open_store(tmp_path / "goals.sqlite3")
    try:
        store.set_traffic_hold("a", (7, 8))
        store.set_traffic_hold("b", (0,))
        traffic = fleet(store)
        assert set(traffic.table.holds) == {"b"}
        assert store.traffic_holds() == {"b": (0,)}
    finally:
        store.close()


def test_a_corrupt_reservation_row_is_a_corrupt_store(tmp_path: Path) -> None:
    path = tmp_path / "goals.sqlite3"
    open_store(path).close()
    db = sqlite3.connect(path)
    db.execute("INSERT INTO traffic_holds VALUES ('a', 0, '\"not a route\"')")
    db.commit()
    db.close()
    with pytest.raises(StateCorrupt, match="reservation"):
        open_store(path)


def test_a_mission_waits_for_the_right_of_way_and_its_reservations_survive_a_restart(
        tmp_path: Path) -> None:
    # parking off: the robot stays on its target, whose reservation the restart keeps
    params = replace(FAST, traffic=TrafficParams(poll_s=0.05, parking=False))
    s = System(tmp_path, params=params, state_dir=tmp_path / "state")
    try:
        assert s.controller is not None and s.controller.missions.traffic is not None
        traffic = s.controller.missions.traffic
        events: list[TrafficEvent] = []
        waiting = threading.Event()

        def note(e: TrafficEvent) -> None:
            events.append(e)
            if e.kind == "waiting":
                waiting.set()
        traffic.listeners.append(note)
        traffic.passed("other", 1)  # another robot stands on node 1
        goal = s.submit(2)
        assert waiting.wait(WAIT_S)
        assert traffic.snapshot()["waiting_for"] == {ROBOT: ["other"]}
        traffic.passed("other", 3)  # it moves away (node 3 is off the corridor)
        done = s.status.wait(goal.goal_id, "succeeded")
        assert done.path_nodes == (0, 1, 2)
        mine = [(e.kind, e.nodes) for e in events if e.robot_id == ROBOT]
        assert mine[0] == ("waiting", (0, 1, 2)) and mine[1] == ("granted", (0, 1))
        assert traffic.snapshot()["holds"][ROBOT]["nodes"] == [2]

        s.ctl.stop()
        s.start_controller(params)
        assert s.controller.missions.traffic is not None
        kept = s.controller.missions.traffic.table.holds
        assert {r: h.route for r, h in kept.items()} == {ROBOT: (2,), "other": (3,)}
    finally:
        s.close()


def test_an_idle_robot_in_the_way_is_sent_aside_and_the_waiting_one_goes_on() -> None:
    moves: list[tuple[str, list[int]]] = []
    traffic = fleet(GoalStore(), TrafficParams(wait_bound_s=30.0, poll_s=0.02),
                    idle=lambda r: r == "b", on_move=lambda r, way: moves.append((r, way)))
    events: list[TrafficEvent] = []
    traffic.listeners.append(events.append)
    traffic.passed("b", 1)  # b stands on node 1 with nothing to do
    granted = threading.Event()
    t = threading.Thread(target=lambda: traffic.may_hop("a", [0, 1, 2, 3], never)
                         and granted.set())
    t.start()
    try:
        deadline = time.monotonic() + 10.0
        while not moves and time.monotonic() < deadline:
            time.sleep(0.02)
        # off a's route (the corridor) by a way free now: the passing loop's node 4
        assert moves == [("b", [1, 4])]
        assert not granted.is_set()
        traffic.passed("b", 4)  # b's mission drove it there
        assert granted.wait(10.0)
    finally:
        t.join(10.0)
    assert [e.kind for e in events if e.robot_id == "b"] == ["yield"]
    assert traffic.yields_total == 1


def test_a_robot_with_no_work_left_parks_off_the_others_route_and_not_when_alone() -> None:
    moves: list[tuple[str, list[int]]] = []
    everywhere = replace(QUICK, parking_share=1.0)  # every node may be parked on
    traffic = fleet(GoalStore(), everywhere, idle=lambda r: True,
                    on_move=lambda r, way: moves.append((r, way)))
    traffic.passed("b", 2)
    assert traffic.park("b") is None and moves == []  # alone: nobody to be in the way of
    assert traffic.may_hop("a", [0, 1, 2], never)  # a's route ends where b stands
    way = traffic.park("b")
    assert way == [2, 3] and moves == [("b", way)]  # the nearest node off a's route
    traffic.passed("b", 3)
    assert traffic.park("b") is None  # parked
    off = replace(QUICK, parking=False)
    quiet = fleet(GoalStore(), off, idle=lambda r: True, on_move=lambda r, w: moves.append(w))
    quiet.passed("b", 2)
    quiet.passed("a", 0)
    assert quiet.park("b") is None and len(moves) == 1
