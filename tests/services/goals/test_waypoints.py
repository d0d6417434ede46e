"""Waypoint goals (issue #10): stored with their index and keyed by their route, and through
the real controller on loopback Zenoh, against the
scripted robot and workers of :mod:`tests.support.scripted_system` (lockstep, small map 0-1-2)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import closing
from pathlib import Path

import pytest

from services.common.goals.store import IdempotencyConflict, open_store
from shared.bus import keys
from shared.bus.codec import FieldError
from shared.bus.schemas import ErrorCode, GoalRequest, PauseRequest, ResumeRequest
from tests.services.goals.test_pause import PATIENT
from tests.support.scripted_system import ROBOT, System


@pytest.fixture
def system(tmp_path: Path) -> Iterator[System]:
    with closing(System(tmp_path, params=PATIENT)) as s:
        yield s


def _submit(system: System, waypoints: tuple[int, ...]):
    return system.ask(keys.CONTROLLER_GOAL_SUBMIT, GoalRequest(robot_id=ROBOT,
                                                               waypoints=waypoints))


def test_three_waypoints_are_visited_in_order_and_the_goal_succeeds_at_the_last(
        system: System) -> None:
    goal = _submit(system, (2, 0, 1))  # the robot starts at node 0
    assert (goal.target_node, goal.waypoints, goal.waypoint_index) == (1, (2, 0, 1), 0)
    done = system.status.wait(goal.goal_id, "succeeded")
    assert done.path_nodes == (0, 1, 2, 1, 0, 1)
    assert [r.node for r in done.residuals] == [1, 2, 1, 0, 1]
    assert (done.waypoint_index, done.current_node) == (3, 1)
    history = system.status.history(goal.goal_id)
    indices = [g.waypoint_index for g in history]
    assert indices == sorted(indices) and set(indices) == {0, 1, 2, 3}
    for before, after in zip(history, history[1:], strict=False):
        if after.waypoint_index != before.waypoint_index:  # it moves on only at a waypoint
            assert before.current_node == goal.waypoints[before.waypoint_index]
    # the next goal starts where the last waypoint left the robot
    back = system.submit(0)
    assert system.status.wait(back.goal_id, "succeeded").path_nodes == (1, 0)


def test_a_paused_waypoint_goal_goes_on_with_the_waypoint_it_was_on(system: System) -> None:
    system.script.scale = 0.9  # the first hop does not end while this holds
    goal = _submit(system, (1, 0))
    system.status.wait(goal.goal_id, "active")
    system.script.wait(lambda s: len(s.commands) >= 3)
    system.ask(keys.CONTROLLER_GOAL_PAUSE, PauseRequest(goal_id=goal.goal_id))
    system.script.scale = 1.0
    system.ask(keys.CONTROLLER_GOAL_RESUME, ResumeRequest(goal_id=goal.goal_id))
    done = system.status.wait(goal.goal_id, "succeeded")
    assert done.path_nodes == (0, 1, 0) and done.waypoint_index == 2


def test_waypoints_validation_on_the_bus(system: System) -> None:
    err = system.error_of(keys.CONTROLLER_GOAL_SUBMIT, GoalRequest(robot_id=ROBOT,
                                                                    waypoints=(1, 99, 2)))
    assert err.code == ErrorCode.NOT_FOUND and "unknown node 99" in err.message
    with pytest.raises(FieldError):
        GoalRequest(robot_id=ROBOT, target_node=1, waypoints=(1,))
    with pytest.raises(FieldError):
        GoalRequest(robot_id=ROBOT)


def test_waypoint_goals_are_stored_with_their_index_and_keyed_by_their_route(
        tmp_path: Path) -> None:
    from services.common.goals.wire import goal_from_wire, goal_to_wire

    path = tmp_path / "goals.sqlite3"
    store = open_store(path)
    goal, created = store.submit_once("k1", "r1", 1, (2, 0, 1))
    assert created and (goal.waypoints, goal.waypoint_index, goal.next_waypoint) == (
        (2, 0, 1), 0, 2)
    assert store.submit_once("k1", "r1", 1, (2, 0, 1)) == (goal, False)
    with pytest.raises(IdempotencyConflict):  # the same target without the waypoints
        store.submit_once("k1", "r1", 1)
    with pytest.raises(ValueError):  # the last waypoint is the target
        store.submit_once(None, "r1", 2, (2, 0, 1))
    store.activate("r1")
    moved = store.update_feedback(goal.goal_id, waypoint_index=3)
    assert moved.next_waypoint is None and goal_from_wire(goal_to_wire(moved)) == moved
    store.close()
    store = open_store(path)
    assert store.get(goal.goal_id) == moved
    store.close()
