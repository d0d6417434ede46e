"""A controller restarted on its state directory (in process, scripted robot and workers, see
test_controller.py): a stopped controller leaves its goals as they were, the next one resumes
the active goal and then runs the queue; a goal that cannot resume fails with
``controller_restarted``; a state file it cannot use stops it naming the path. The SIGKILLed
process: test_durable_goals.py."""

from __future__ import annotations

import math
import threading
from dataclasses import replace
from pathlib import Path

import pytest

from services import controller
from services.common import ServiceSettings, StartupError, declare_service_token
from services.common.goals.store import RobotAnchor, open_store
from services.controller.adapters import BaseReading
from services.controller.mission import return_to_anchor
from shared.bus import keys
from shared.bus.schemas import GoalGetRequest, GoalListRequest, GoalStatusList
from shared.method.geometry import Pose2D
from shared.method.navigation import NavigationParams
from tests.support.scripted_system import FAST, MAP, ROBOT, System

#: a node is never reached (scale 0.9) within a budget this large: the goal stays active
PATIENT = replace(FAST, navigation=replace(FAST.navigation, max_steps_per_node=100_000))


@pytest.fixture
def system(tmp_path: Path):
    s = System(tmp_path, params=PATIENT, state_dir=tmp_path / "state")
    try:
        yield s
    finally:
        s.close()


def _active_and_queued(s: System) -> tuple[str, str]:
    s.script.scale = 0.9  # never reached: the first goal stays active
    first = s.submit(1)
    s.status.wait(first.goal_id, "active")
    second = s.submit(2)
    # it drives, and has looked for node 1 (the scripted odometry then believes it there: the
    # first commands, the compass turn and the hop, come before any recognition job)
    s.script.wait(lambda sc: len(sc.commands) >= 3 and sc.last_job is not None)
    return first.goal_id, second.goal_id


def test_a_stopped_controller_leaves_its_goals_and_the_next_resumes_them(system: System) -> None:
    first, second = _active_and_queued(system)
    system.ctl.stop()
    store = open_store(system.controller_settings.state_dir / "goals.sqlite3")
    states = {g.goal_id: g.state for g in store.goals()}
    store.close()
    assert states == {first: "active", second: "queued"}  # nothing failed for the stop

    system.script.scale = 1.0
    system.start_controller(FAST)
    done = system.status.wait(first, "succeeded")
    assert done.path_nodes == (0, 1) and [r.node for r in done.residuals] == [1]
    after = system.status.wait(second, "succeeded")
    assert after.path_nodes == (1, 2)
    listed = system.ask(keys.CONTROLLER_GOAL_LIST, GoalListRequest(), GoalStatusList)
    assert [g.goal_id for g in listed.goals] == [second, first] and listed.total == 2


def test_a_goal_whose_base_does_not_come_back_fails_controller_restarted(
    system: System,
) -> None:
    first, second = _active_and_queued(system)
    system.ctl.stop()
    system.robot.token.undeclare()  # the robot's base is gone across the restart
    system.start_controller(replace(FAST, resume_wait_s=0.3))
    failed = system.status.wait(first, "failed")
    assert failed.error.code == "controller_restarted"
    assert f"the base of robot {ROBOT!r} did not come back" in failed.error.message
    # the queued goal is kept; it fails like any goal of a robot whose base is gone
    assert system.status.wait(second, "failed").error.code == "service_missing"
    got = system.ask(keys.CONTROLLER_GOAL_GET, GoalGetRequest(goal_id=first))
    assert got.state == "failed" and got.path_nodes == (0, 1)
    system.robot.token = declare_service_token(system.robot_session, "base", ROBOT)


def _stop_and_move_anchor(system: System, tmp_path: Path, **changes) -> RobotAnchor:
    """Stop the controller and change the robot's anchor in its store; the anchor it had."""
    system.ctl.stop()
    store = open_store(tmp_path / "state" / "goals.sqlite3")
    try:
        anchor = store.anchor(ROBOT)
        assert anchor is not None
        store.set_anchor(ROBOT, replace(anchor, **changes))
    finally:
        store.close()
    return anchor


def test_a_goal_whose_robot_stood_on_another_map_fails_controller_restarted(
    system: System, tmp_path: Path,
) -> None:
    first, second = _active_and_queued(system)
    anchor = _stop_and_move_anchor(system, tmp_path, map_fingerprint="another-map")
    assert anchor.node == 0
    system.script.scale = 1.0
    system.start_controller(FAST)
    failed = system.status.wait(first, "failed")
    assert failed.error.code == "controller_restarted" and "another map" in failed.error.message
    # the queued goal runs: from the node nearest the odometry (node 1, where the scripted
    # odometry believes the robot), as a robot new to this map
    assert system.status.wait(second, "succeeded").path_nodes == (1, 2)


def test_a_goal_whose_robot_is_out_of_sight_of_its_anchor_fails_controller_restarted(
    system: System, tmp_path: Path,
) -> None:
    first, second = _active_and_queued(system)
    node2 = MAP.node(2).pose  # 1.9 m from the robot, but no line of sight from node 0
    _stop_and_move_anchor(system, tmp_path, node=2, view=0, odometry=node2)
    system.script.scale, system.script.last_job = 1.0, None  # the odometry: near node 0
    n_cmds = len(system.script.commands)
    system.start_controller(FAST)
    failed = system.status.wait(first, "failed")
    assert failed.error.code == "controller_restarted"
    assert "1.90 m from where it stood on node 2, nearest node 0" in failed.error.message
    # not driven anywhere blind; the queued goal starts afresh from the nearest node
    assert system.status.wait(second, "succeeded").path_nodes == (0, 1, 2)
    assert all(c.vy_mps == 0.0 for c in system.script.commands[n_cmds:])


def test_an_unusable_state_file_stops_the_controller_naming_it(tmp_path: Path) -> None:
    state = tmp_path / "state"
    state.mkdir()
    (state / "goals.sqlite3").write_bytes(b"not a database" * 64)
    # the store is refused before the bus is ever opened
    settings = ServiceSettings(service="controller", instance="c-test", state_dir=state)
    with pytest.raises(StartupError, match=str(state / "goals.sqlite3")):
        controller.run(settings, threading.Event())
    blocked = tmp_path / "a-file"
    blocked.write_text("")
    with pytest.raises(StartupError, match="cannot be created"):
        controller.run(replace(settings, state_dir=blocked / "state"), threading.Event())


class IntegratingBase:
    """A holonomic base: commands integrate exactly over 0.1 s in the robot frame."""

    def __init__(self, pose: Pose2D) -> None:
        self.pose = pose

    def command(self, vx: float, vy: float, omega: float) -> None:
        p, dt = self.pose, 0.1
        c, s = math.cos(p.theta_rad), math.sin(p.theta_rad)
        self.pose = Pose2D(p.x_m + dt * (c * vx - s * vy), p.y_m + dt * (s * vx + c * vy),
                           p.theta_rad + dt * omega)

    def compass_rad(self) -> float:
        return self.pose.theta_rad


def test_return_to_anchor_drives_back_by_odometry_and_turns_to_the_anchor_heading() -> None:
    anchor = RobotAnchor(1, 3, Pose2D(2.0, 1.0, 0.4), 0.4, "m")
    base = IntegratingBase(Pose2D(2.3, 1.25, 1.1))  # a canceled hop: moved and turned
    reading = BaseReading(base.pose, base.pose.theta_rad, 0.0)
    driven = return_to_anchor(base, anchor, reading, NavigationParams())  # type: ignore[arg-type]
    assert driven == pytest.approx(math.hypot(0.3, 0.25))
    assert (base.pose.x_m, base.pose.y_m) == (pytest.approx(2.0, abs=1e-9),
                                              pytest.approx(1.0, abs=1e-9))
    assert abs(math.remainder(base.pose.theta_rad - 0.4, math.tau)) < \
        NavigationParams().turn_tolerance_rad
