"""Pause and resume of a goal (issue #10) through the real controller on loopback Zenoh,
against the scripted robot and workers of :mod:`tests.scripted_system` (lockstep, small map)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import closing
from dataclasses import replace
from pathlib import Path

import pytest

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
from tests.scripted_system import FAST, System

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
