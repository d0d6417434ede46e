"""Pause and resume of a goal (issue #10): in the goal store (held across a reopen), and
through the real controller on loopback Zenoh, against the scripted robot and workers of :mod:`tests.support.scripted_system` (lockstep, small map)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import closing
from dataclasses import replace
from pathlib import Path

import pytest

from services.common.goals.model import (
    GoalFinalError,
    GoalState,
    InvalidTransition,
    RobotBusy,
)
from services.common.goals.store import open_store
from shared.bus import keys
from shared.bus.schemas import (
    CancelRequest,
    ErrorCode,
    GoalGetRequest,
    PauseRequest,
    ResumeRequest,
    VelocityCommand,
)
from shared.method.navigation import NavigationParams
from tests.support.scripted_system import FAST, System

#: the robot may spend long on a node: a paused goal is stopped by the pause, not the budget
PATIENT = replace(FAST, navigation=NavigationParams(max_steps_per_node=100_000))


def _zero(c: VelocityCommand) -> bool:
    return (c.vx_mps, c.vy_mps, c.omega_radps) == (0.0, 0.0, 0.0)


@pytest.fixture
def system(tmp_path: Path) -> Iterator[System]:
    with closing(System(tmp_path, params=PATIENT, state_dir=tmp_path / "state")) as s:
        yield s


def test_pause_stops_the_robot_holds_its_queue_and_resume_reaches_the_target(
        system: System) -> None:
    system.script.scale = 0.9  # node 1 is not reached while this holds
    first = system.submit(2)
    system.status.wait(first.goal_id, "active")
    system.script.wait(lambda s: len(s.commands) >= 3)
    paused = system.ask(keys.CONTROLLER_GOAL_PAUSE, PauseRequest(goal_id=first.goal_id))
    assert paused.state == "paused"
    second = system.submit(1)  # waits behind the paused goal
    # the mission sees the pause at its next step and stops the robot
    system.script.wait(lambda s: s.commands and _zero(s.commands[-1]))
    n_paused = len(system.script.commands)
    err = system.error_of(keys.CONTROLLER_GOAL_PAUSE, PauseRequest(goal_id=first.goal_id))
    assert err.code == ErrorCode.CONFLICT and "paused" in err.message
    err = system.error_of(keys.CONTROLLER_GOAL_RESUME, ResumeRequest(goal_id=second.goal_id))
    assert err.code == ErrorCode.CONFLICT and "queued" in err.message
    assert system.ask(keys.CONTROLLER_GOAL_GET,
                      GoalGetRequest(goal_id=second.goal_id)).state == "queued"
    assert len(system.script.commands) == n_paused  # nothing drives while paused

    system.script.scale = 1.0
    resumed = system.ask(keys.CONTROLLER_GOAL_RESUME, ResumeRequest(goal_id=first.goal_id))
    assert resumed.state == "active"
    done = system.status.wait(first.goal_id, "succeeded")
    assert done.path_nodes == (0, 1, 2) and done.current_node == 2
    assert [r.node for r in done.residuals] == [1, 2]
    assert [g.state for g in system.status.history(first.goal_id)].count("paused") == 1
    after = system.status.wait(second.goal_id, "succeeded")  # then the queue goes on
    started = next(g for g in system.status.history(second.goal_id) if g.state == "active")
    assert started.updated_at_s >= done.updated_at_s
    assert after.path_nodes == (2, 1)
    for request in (PauseRequest, ResumeRequest):  # from a final state; unknown goal
        err = system.error_of(keys.CONTROLLER_GOAL_PAUSE if request is PauseRequest
                              else keys.CONTROLLER_GOAL_RESUME, request(goal_id=first.goal_id))
        assert err.code == ErrorCode.CONFLICT and "succeeded" in err.message
    err = system.error_of(keys.CONTROLLER_GOAL_RESUME, ResumeRequest(goal_id="nope"))
    assert err.code == ErrorCode.NOT_FOUND


def test_a_paused_goal_stays_paused_across_a_controller_restart(system: System) -> None:
    system.script.scale = 0.9
    goal = system.submit(1)
    system.status.wait(goal.goal_id, "active")
    system.script.wait(lambda s: len(s.commands) >= 3)
    system.ask(keys.CONTROLLER_GOAL_PAUSE, PauseRequest(goal_id=goal.goal_id))
    system.script.wait(lambda s: s.commands and _zero(s.commands[-1]))
    system.ctl.stop()
    system.start_controller(PATIENT)
    got = system.ask(keys.CONTROLLER_GOAL_GET, GoalGetRequest(goal_id=goal.goal_id))
    assert got.state == "paused"
    system.script.scale = 1.0
    system.ask(keys.CONTROLLER_GOAL_RESUME, ResumeRequest(goal_id=goal.goal_id))
    assert system.status.wait(goal.goal_id, "succeeded").path_nodes == (0, 1)


def test_a_paused_goal_cancels_and_frees_its_robot(system: System) -> None:
    system.script.scale = 0.9
    first = system.submit(1)
    system.status.wait(first.goal_id, "active")
    system.ask(keys.CONTROLLER_GOAL_PAUSE, PauseRequest(goal_id=first.goal_id))
    second = system.submit(1)
    canceled = system.ask(keys.CONTROLLER_GOAL_CANCEL, CancelRequest(goal_id=first.goal_id))
    assert canceled.state == "canceled"
    system.script.scale = 1.0
    assert system.status.wait(second.goal_id, "succeeded").current_node == 1


def test_pause_holds_the_robot_and_its_queue_until_resume_and_survives_a_reopen(
        tmp_path: Path) -> None:
    path = tmp_path / "goals.sqlite3"
    store = open_store(path)
    first, second = store.submit("r1", 2), store.submit("r1", 1)
    with pytest.raises(InvalidTransition):  # only an active goal pauses
        store.pause(first.goal_id)
    assert store.wait_for_work("r1", timeout=0).goal_id == first.goal_id
    paused = store.pause(first.goal_id)
    assert paused.state is GoalState.PAUSED and paused.revision == first.revision + 2
    with pytest.raises(RobotBusy):  # the paused goal holds the robot
        store.activate("r1")
    assert store.wait_for_work("r1", timeout=0.05) is None  # nor is its queue work
    with pytest.raises(InvalidTransition):
        store.pause(first.goal_id)
    assert store.robots_with_work() == ["r1"]
    store.close()

    store = open_store(path)  # a restart keeps it paused
    assert store.get(first.goal_id).state is GoalState.PAUSED
    assert store.wait_for_work("r1", timeout=0.05) is None
    assert store.resume(first.goal_id).state is GoalState.ACTIVE
    with pytest.raises(InvalidTransition):  # resume of a goal that is not paused
        store.resume(first.goal_id)
    assert store.wait_for_work("r1", timeout=0).goal_id == first.goal_id
    store.pause(first.goal_id)
    assert store.cancel(first.goal_id).state is GoalState.CANCELED  # a paused goal cancels
    with pytest.raises(GoalFinalError):
        store.resume(first.goal_id)
    with pytest.raises(GoalFinalError):
        store.pause(first.goal_id)
    assert store.wait_for_work("r1", timeout=0).goal_id == second.goal_id  # the queue goes on
    store.close()
