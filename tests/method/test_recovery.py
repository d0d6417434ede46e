"""Recovery instead of failure (issue #10): back off, relocalise, retry once, block the edge
and re-plan; the goal fails only when no path is left.

The policy (`shared.method.recovery`) with scripted drive / recover ports; then through the real
controller, planner and gateway against the scripted robot and workers of
:mod:`tests.support.scripted_system` on `LOOP_MAP` (0-1-2, and the detour 0-3-4-2), where a node in
``Script.unreachable`` is never reached — an obstacle across the edge to it.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import closing
from pathlib import Path

import pytest

from services.common import ServiceError, request
from services.common.goals.store import RobotAnchor
from services.gateway.zenoh_backend import ZenohBackend
from shared.bus import keys
from shared.bus.codec import FieldError
from shared.bus.schemas import ErrorCode, Plan, PlanRequest
from shared.method.astar import NoPathError, astar
from shared.method.navigation import NodeApproach, NodeNotReached
from shared.method.recovery import (
    RecoveryParams,
    RecoveryState,
    navigate_with_recovery,
    relocalise_step,
)
from shared.method.relocalisation import Localisation
from tests.services.gateway.test_gateway import OPERATOR_TOKEN, client_of
from tests.support.scripted_system import LOOP_MAP, System

# --- the policy, with scripted ports ---------------------------------------------------------


class Ports:
    """drive / recover that fail at the nodes of `walls` (reached from any side), and log."""

    def __init__(self, walls: set[int], recover_fails: bool = False) -> None:
        self.walls, self.recover_fails = walls, recover_fails
        self.log: list[tuple] = []

    def drive(self, path, view, driven):
        self.log.append(("drive", tuple(path), view, driven))
        done = []
        for here, there in zip(path, path[1:], strict=False):
            if there in self.walls:
                raise NodeNotReached(f"node {there}", done, node=there, from_node=here)
            done.append(NodeApproach(there, there + 10, 4))
        return done

    def recover(self, node, view, failed):
        self.log.append(("recover", node, view, failed))
        if self.recover_fails:
            raise NodeNotReached(f"node {node} not reached again", node=node)
        return node, view


def test_an_edge_is_retried_once_then_blocked_and_the_path_goes_around_it() -> None:
    ports, seen = Ports({1}), []
    nodes, approaches = navigate_with_recovery(
        LOOP_MAP, 0, 2, drive=ports.drive, recover=ports.recover, start_view=5,
        on_recovery=lambda st: seen.append((st.recoveries, list(st.blocked_edges))))
    assert ports.log == [
        ("drive", (0, 1, 2), 5, ()),
        ("recover", 0, 5, 1),
        ("drive", (0, 1, 2), 5, ()),  # the same edge once more
        ("recover", 0, 5, 1),
        ("drive", (0, 3, 4, 2), 5, ()),  # then around it
    ]
    assert seen == [(1, []), (2, [(0, 1)])]
    assert nodes == [0, 3, 4, 2]
    assert [a.node for a in approaches] == [3, 4, 2]


def test_a_failure_after_nodes_reached_backs_off_to_the_last_of_them() -> None:
    # 0-3-4-2 with node 2 walled from 4 only: the robot reached 3 and 4 before
    ports = Ports(set())
    walls = {(4, 2)}

    def drive(path, view, driven):
        ports.log.append(("drive", tuple(path), view, driven))
        done = []
        for here, there in zip(path, path[1:], strict=False):
            if (here, there) in walls:
                raise NodeNotReached("wall", done, node=there, from_node=here)
            done.append(NodeApproach(there, there + 10, 4))
        return done

    state = RecoveryState(blocked_edges=[(0, 1)])  # a goal's earlier leg blocked (0, 1)
    with pytest.raises(NoPathError):  # (1, 2) is left, but only through (0, 1) or (4, 2)
        navigate_with_recovery(LOOP_MAP, 0, 2, drive=drive, recover=ports.recover,
                               state=state)
    assert ports.log == [
        ("drive", (0, 3, 4, 2), None, ()),
        ("recover", 4, 14, 2),  # back onto node 4, reached on its model 14
        ("drive", (4, 2), 14, (0, 3)),  # the retry starts there; 0 and 3 were passed
        ("recover", 4, 14, 2),
    ]
    assert state.recoveries == 2 and state.blocked_edges == [(0, 1), (2, 4)]


def test_no_path_left_is_unreachable_with_the_recoveries_counted() -> None:
    ports = Ports({1, 3})
    state = RecoveryState()
    with pytest.raises(NoPathError):
        navigate_with_recovery(LOOP_MAP, 0, 2, drive=ports.drive, recover=ports.recover,
                               state=state)
    assert state.recoveries == 4 and state.blocked_edges == [(0, 1), (0, 3)]
    assert [e[0] for e in ports.log].count("drive") == 4


def test_a_robot_that_cannot_get_back_fails_node_not_reached_and_budgets_hold() -> None:
    ports = Ports({1}, recover_fails=True)
    with pytest.raises(NodeNotReached, match="node 0 not reached again"):
        navigate_with_recovery(LOOP_MAP, 0, 2, drive=ports.drive, recover=ports.recover)
    ports = Ports({1, 3})  # max_recoveries bounds the recoveries of a leg
    with pytest.raises(NodeNotReached, match="after 1 recoveries"):
        navigate_with_recovery(LOOP_MAP, 0, 2, drive=ports.drive, recover=ports.recover,
                               params=RecoveryParams(max_recoveries=1))
    with pytest.raises(ValueError):
        RecoveryParams(attempts_per_edge=0)


def test_a_robot_relocalised_onto_another_node_replans_from_that_node() -> None:
    # the re-approach of node 0 failed and the global relocalisation found the robot on
    # node 3 (on its model 13): the next drive starts there, node 0 counted as passed
    ports = Ports({1})
    found = iter([(3, 13)])

    def recover(node, view, failed):
        ports.log.append(("recover", node, view, failed))
        return next(found)

    state = RecoveryState()
    nodes, approaches = navigate_with_recovery(LOOP_MAP, 0, 2, drive=ports.drive,
                                               recover=recover, start_view=5, state=state)
    assert ports.log == [
        ("drive", (0, 1, 2), 5, ()),
        ("recover", 0, 5, 1),
        ("drive", (3, 4, 2), 13, (0,)),  # planned from node 3, on the model it stands on
    ]
    assert nodes == [0, 3, 4, 2] and [a.node for a in approaches] == [4, 2]
    assert state.recoveries == 1 and state.blocked_edges == []  # one failure: not blocked


def test_a_robot_relocalised_onto_its_target_is_done() -> None:
    ports = Ports({1})
    nodes, approaches = navigate_with_recovery(
        LOOP_MAP, 0, 2, drive=ports.drive, recover=lambda node, view, failed: (2, 12))
    assert nodes == [0, 2] and approaches == []
    assert [e[0] for e in ports.log] == ["drive"]  # no second drive


def test_relocalise_step_falls_back_to_the_global_relocalisation() -> None:
    calls: list[str] = []

    def reapproach_ok():
        calls.append("reapproach")
        return 7

    def reapproach_fails():
        calls.append("reapproach")
        raise NodeNotReached("node 0: budget spent", node=0)

    def localize(place):
        def run():
            calls.append("localize")
            return place
        return run

    # the visual re-approach works: no global relocalisation (a turn on the spot) is spent
    assert relocalise_step(0, reapproach_ok, localize((5, 1))) == (0, 7)
    assert calls == ["reapproach"]
    calls.clear()
    # it fails: the node relocalisation names, another one here
    assert relocalise_step(0, reapproach_fails, localize((4, 2))) == (4, 2)
    assert calls == ["reapproach", "localize"]
    # the robot is lost: no node is guessed, the recovery fails
    with pytest.raises(NodeNotReached, match="lost") as e:
        relocalise_step(0, reapproach_fails, localize(None))
    assert e.value.node == 0


def test_astar_plans_around_blocked_edges_in_either_direction() -> None:
    adj = LOOP_MAP.adjacency()
    assert astar(adj, 0, 2) == [0, 1, 2]
    assert astar(adj, 0, 2, blocked=[(1, 0)]) == [0, 3, 4, 2]
    assert astar(adj, 2, 0, blocked=[(0, 1)]) == [2, 4, 3, 0]
    with pytest.raises(NoPathError):
        astar(adj, 0, 2, blocked=[(0, 1), (3, 4)])


# --- through the controller, the planner and the gateway -------------------------------------


@pytest.fixture
def system(tmp_path: Path) -> Iterator[System]:
    with closing(System(tmp_path, tmap=LOOP_MAP)) as s:
        yield s


def test_a_blocked_edge_is_recovered_from_and_the_goal_reaches_its_target_around_it(
        system: System) -> None:
    system.script.unreachable = {1}
    backend = ZenohBackend(system.client, timeout_s=5.0)
    try:
        with client_of(backend) as client:
            r = client.post("/api/v1/goals", json={"robot_id": "robot-1", "target_node": 2},
                            headers={"Authorization": f"Bearer {OPERATOR_TOKEN}"})
            assert r.status_code in (200, 201, 202), r.text
            goal_id = r.json()["goal_id"]
            done = system.status.wait(goal_id, "succeeded")
            assert done.recoveries == 2 and done.blocked_edges == ((0, 1),)
            assert done.path_nodes == (0, 3, 4, 2)
            assert [res.node for res in done.residuals] == [3, 4, 2]
            # each recovery was counted as it happened, before the detour was planned
            counts = [(g.recoveries, g.blocked_edges) for g in system.status.history(goal_id)]
            assert (1, ()) in counts and counts.index((1, ())) < counts.index((2, ((0, 1),)))
            body = client.get(f"/api/v1/goals/{goal_id}").json()
            assert body["recoveries"] == 2 and body["blocked_edges"] == [{"a": 0, "b": 1}]
            schema = client.get("/openapi.json").json()["components"]["schemas"]["GoalPublic"]
            assert {"recoveries", "blocked_edges"} <= set(schema["properties"])
    finally:
        backend.close()
    # node 1 twice, each time backed off and relocalised on node 0, then the detour
    servoed = [n for k, n in enumerate(system.script.jobs) if k == 0 or system.script.jobs[k - 1] != n]
    assert servoed == [1, 0, 1, 0, 3, 4, 2]
    # the next goal is not bound by this one's blocked edge (the obstacle may have gone)
    system.script.unreachable = set()
    back = system.submit(0)
    after = system.status.wait(back.goal_id, "succeeded")
    assert after.blocked_edges == () and after.recoveries == 0
    assert after.path_nodes == (2, 1, 0)


def test_a_failed_reapproach_relocalises_globally_and_replans_from_the_node_found(
        system: System, monkeypatch: pytest.MonkeyPatch) -> None:
    """Node 1 is walled off and node 0 cannot be re-approached either (the robot is not where
    its odometry says): recovery asks the global relocalisation (`MissionRunner.localize`,
    scripted here: it finds the robot on node 3, as the real one sets the robot's anchor), and
    the mission re-plans from node 3 rather than from node 0."""
    missions = system.controller.missions
    asked: list[str] = []

    def localize(robot_id, *, base=None, sensor=None, should_cancel=None):
        asked.append(robot_id)
        reading = base.stop()
        missions.store.set_anchor(robot_id, RobotAnchor(3, 0, reading.odometry,
                                                        reading.compass_rad,
                                                        missions.fingerprint))
        return Localisation(3, 0, 0.9, False, (0.0, 0.0))

    monkeypatch.setattr(missions, "localize", localize)
    system.script.unreachable = {0, 1}
    goal = system.submit(2)
    done = system.status.wait(goal.goal_id, "succeeded")
    assert asked == ["robot-1"]
    assert done.recoveries == 1 and done.blocked_edges == ()  # one failure: not blocked
    assert done.path_nodes == (0, 3, 4, 2)
    servoed = [n for k, n in enumerate(system.script.jobs)
               if k == 0 or system.script.jobs[k - 1] != n]
    assert servoed == [1, 0, 4, 2]  # node 1, node 0 again (failed), then on from node 3


def test_no_path_left_around_the_blocked_edges_fails_unreachable(system: System) -> None:
    system.script.unreachable = {1, 3}
    goal = system.submit(2)
    failed = system.status.wait(goal.goal_id, "failed")
    assert failed.error.code == "unreachable"
    assert "blocked for this goal" in failed.error.message
    assert failed.recoveries == 4 and failed.blocked_edges == ((0, 1), (0, 3))


def test_the_planner_takes_blocked_edges_and_refuses_bad_ones(system: System) -> None:
    def plan(**kw):
        return request(system.client, keys.PLANNER_PLAN, PlanRequest(**kw), Plan, timeout_s=5.0)

    assert plan(start_node=0, target_node=2).path_nodes == (0, 1, 2)
    assert plan(start_node=0, target_node=2, blocked_edges=((1, 0),)).path_nodes == (0, 3, 4, 2)
    with pytest.raises(ServiceError) as e:
        plan(start_node=0, target_node=2, blocked_edges=((0, 2),))
    assert e.value.code == ErrorCode.BAD_REQUEST and "not an edge" in str(e.value)
    with pytest.raises(ServiceError) as e:
        plan(start_node=0, target_node=2, blocked_edges=((0, 1), (3, 4)))
    assert e.value.code == ErrorCode.UNREACHABLE
    with pytest.raises(FieldError):
        PlanRequest(start_node=0, target_node=2, blocked_edges=((0, 1, 2),))
    # the planner still answers after the refusals
    assert plan(start_node=2, target_node=0).path_nodes == (2, 1, 0)


def test_a_goal_canceled_during_its_recoverys_relocalisation_leaves_the_robot_not_lost(
        system: System, monkeypatch: pytest.MonkeyPatch) -> None:
    """Node 1 is walled off and node 0 cannot be re-approached: recovery asks the global
    relocalisation (`Localizer.run`), and the goal is canceled while it runs (scripted: the
    relocalisation cancels the goal, then stops as `should_cancel` tells it, with Canceled,
    as the real turn and approach do). The robot was not found lost — it was stopped: its
    state is the one it had before (none), and its next goal is driven, not failed `lost`."""
    from services.controller import localize as localize_module
    from shared.bus.schemas import CancelRequest
    from shared.method.navigation import Canceled

    missions = system.controller.missions
    seen: list[bool] = []
    stopped = threading.Event()

    def locate(*args, should_cancel=None, **kwargs):
        goal = missions.store.active("robot-1")
        system.ask(keys.CONTROLLER_GOAL_CANCEL, CancelRequest(goal_id=goal.goal_id))
        seen.append(bool(should_cancel and should_cancel()))
        stopped.set()
        raise Canceled("relocalisation canceled")

    monkeypatch.setattr(localize_module, "locate", locate)
    system.script.unreachable = {0, 1}
    goal = system.submit(2)
    system.status.wait(goal.goal_id, "canceled")
    assert stopped.wait(10.0) and seen == [True]
    system.script.unreachable = set()
    after = system.submit(2)  # (runs once the canceled goal's mission has ended)
    done = system.status.wait(after.goal_id, "succeeded")
    assert done.path_nodes[-1] == 2
    assert missions.localizer.states.get("robot-1") is None  # as before: never lost


def test_an_abandoned_relocalisation_gives_the_robot_its_state_from_before() -> None:
    """`Localisations`: a relocalisation asked for (``localizing``), then run (``localizing``
    again), then stopped, gives back the state from before the first — a robot localised on
    node 7 is so again; one without a state has none; a finished one keeps its result."""
    from services.controller.localize import LOCALIZED, LOCALIZING, LOST, Localisations

    states = Localisations()
    states.set("r", LOCALIZED, node=7, view=2, confidence=0.9)
    states.set("r", LOCALIZING)
    states.set("r", LOCALIZING)
    back = states.abandon("r")
    assert back is not None and states.get("r") == back
    assert (back.state, back.node, back.view) == (LOCALIZED, 7, 2)
    states.set("new", LOCALIZING)
    assert states.abandon("new") is None and states.get("new") is None
    states.set("r", LOCALIZING)
    states.set("r", LOST, error="lost: no evidence")
    assert states.abandon("r").state == LOST  # nothing under way: the result stands


def _named(node: int) -> Localisation:
    """An answer naming `node`, the robot estimated on its pose."""
    pose = LOOP_MAP.node(node).pose
    return Localisation(node, 0, 0.9, False, (pose.x_m, pose.y_m), message=f"node {node}")


def test_a_relocalisation_whose_node_is_not_reached_looks_again_and_reaches_the_next(
        system: System, monkeypatch: pytest.MonkeyPatch) -> None:
    """`Localizer.run`: the first look names node 1, which the loops cannot reach (scripted:
    its scale reads 0.9 for ever); the robot looks again from where they left it, and the
    node the second look names (3) is approached and becomes its anchor. With no look after
    a miss (`looks_after_miss` 0) the same first answer leaves the robot lost, saying
    why — never localised on a node it could not reach."""
    from dataclasses import replace

    from services.controller import localize as localize_module
    from services.controller.localize import LOCALIZED, LOST

    missions = system.controller.missions
    answers: list[int] = []

    def locate(*args, **kwargs):
        answers.append(1 if not answers or answers[-1] == 3 else 3)
        return _named(answers[-1])

    monkeypatch.setattr(localize_module, "locate", locate)
    system.script.unreachable = {1}
    loc = missions.localize("robot-1")
    assert answers == [1, 3] and not loc.lost and loc.node == 3
    state = missions.localizer.states.get("robot-1")
    assert state is not None and (state.state, state.node) == (LOCALIZED, 3)
    anchor = missions.store.anchor("robot-1")
    assert anchor is not None and anchor.node == 3

    answers.clear()
    missions.localizer.reloc = replace(missions.localizer.reloc, looks_after_miss=0)
    loc = missions.localize("robot-1")
    assert answers == [1] and loc.lost and loc.node is None
    state = missions.localizer.states.get("robot-1")
    assert state is not None and state.state == LOST
    assert state.error is not None and "named node 1 but could not reach it" in state.error
    anchor = missions.store.anchor("robot-1")
    assert anchor is not None and anchor.node == 3  # untouched by the lost attempt


def test_a_relocalisation_canceled_during_its_approach_leaves_the_robot_as_it_was(
        system: System, monkeypatch: pytest.MonkeyPatch) -> None:
    """A cancel that comes while the robot servos onto the node it named (the goal whose
    recovery asked was canceled, the controller stops) is a stop, not a failure to reach
    the node: Canceled passes through and the robot's state is the one from before (none),
    not ``lost``, and no second look is taken."""
    from services.controller import localize as localize_module
    from shared.method.navigation import Canceled

    missions = system.controller.missions
    stop = threading.Event()
    looks: list[int] = []

    def locate(*args, **kwargs):
        looks.append(2)
        stop.set()  # (the cancel arrives once the look has answered)
        return _named(2)

    monkeypatch.setattr(localize_module, "locate", locate)
    with pytest.raises(Canceled):
        missions.localize("robot-1", should_cancel=stop.is_set)
    assert looks == [2]
    assert missions.localizer.states.get("robot-1") is None
