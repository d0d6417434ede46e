"""The controller over real in-process Zenoh on loopback.

Most tests drive the real controller and the real planner (on a small synthetic map) against
a scripted robot and scripted recognition workers (:mod:`tests.support.scripted_system`), so the
mission logic runs in a few control steps with known answers: the residual at every node is
the offset the scripted truth puts the robot at. Two tests run the real sensor, base and
recognition services on a short explored corridor map.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator
from contextlib import closing
from dataclasses import replace
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from services import controller
from services.common import declare_service_token, request
from services.common.goals.model import GoalState, Residual
from services.common.goals.store import GoalStore
from services.common.goals.wire import goal_from_wire, goal_to_wire
from services.controller import ControllerParams
from services.controller.adapters import PoolLocalNavigator
from services.controller.maps import fetch_map
from shared.bus import keys
from shared.bus.codec import decode, encode
from shared.bus.pool import WorkerPool
from shared.bus.schemas import (
    MISSION_STATES,
    CancelRequest,
    ErrorCode,
    ErrorReply,
    GoalGetRequest,
    GoalListRequest,
    GoalRequest,
    GoalStatus,
    GoalStatusList,
    VelocityCommand,
)
from shared.bus.session import Router, open_session, start_router
from shared.method.local_navigation import LocalNavigator
from shared.method.navigation import NavigationParams
from tests.support.scripted_system import (
    OFFSET,
    ROBOT,
    Script,
    ScriptedRobot,
    StatusLog,
    System,
    real_services,
)
from tests.support.service_harness import GARBAGE, WAIT_S, running, settings_for, wait_ready
from tests.support.wait import wait_until


@pytest.fixture
def system(tmp_path: Path) -> Iterator[System]:
    with closing(System(tmp_path)) as s:
        yield s


# --- wire -----------------------------------------------------------------------------------


def test_goal_round_trips_through_the_wire_message() -> None:
    store = GoalStore(clock=lambda: 1.7e9)
    g = store.submit(ROBOT, 2)
    store.activate(ROBOT)
    store.update_feedback(g.goal_id, path=[0, 1, 2], current_node=1, next_node=2,
                          nodes_remaining=1, distance_remaining_m=1.0, eta_s=3.5,
                          residual=Residual(1, -1.5, 0.5, 0.25))
    goal = store.fail(g.goal_id, "node_not_reached", "node 2 not reached within 600 steps")
    back = goal_from_wire(decode(encode(goal_to_wire(goal)), expected=GoalStatus))
    assert back == goal


class SteppedClock:
    """Stands in for the adapters' `time`: it moves only when slept on, so the pacing is
    read off exactly (a wall-clock gap between stamps also holds the scheduler's jitter)."""

    def __init__(self) -> None:
        self.t_s, self.slept_s = 1000.0, []

    def monotonic(self) -> float:
        return self.t_s

    time = monotonic

    def perf_counter(self) -> float:
        return self.t_s

    def sleep(self, dt_s: float) -> None:
        self.slept_s.append(dt_s)
        self.t_s += dt_s


def test_realtime_base_paces_commands_at_the_control_period(monkeypatch) -> None:
    from services.controller import adapters

    script = Script()
    clock = SteppedClock()
    with start_router() as router, open_session(router.client_settings()) as session:
        robot = ScriptedRobot(session, script)
        def ask_until_answered(session, what, key, msg, expected, timeout_s, window_s=0.0,
                               stop=None):
            # The pacing under test is BusBase's own. A command the bus was too slow to
            # answer (a loaded machine, the robot's queryable not yet routed) is asked again
            # on the real clock: `ask_retrying`'s 0.5 s back-off slept on the stepped clock
            # and moved the stamps the test reads (the flaky pacing assertion of issue #22).
            def answer():
                try:
                    return adapters.ask(session, what, key, msg, expected, timeout_s)
                except adapters.ServiceMissing:
                    return None

            return wait_until(answer, WAIT_S, message=f"{what} never answered")

        try:
            monkeypatch.setattr(adapters, "time", clock)
            monkeypatch.setattr(adapters, "ask_retrying", ask_until_answered)
            base = adapters.BusBase(session, ROBOT, realtime=True, period_s=0.1)
            for k in range(4):
                base.command(0.1 * k, 0.0, 0.0)
                if k == 1:
                    clock.t_s += 0.25  # a late caller: the next slot is not caught up
        finally:
            monkeypatch.undo()
            robot.close()
    stamps = [c.stamp_s for c in script.commands]  # the clock at sending
    assert [c.vx_mps for c in script.commands] == pytest.approx([0.0, 0.1, 0.2, 0.3])
    assert np.diff(stamps) == pytest.approx([0.1, 0.25, 0.1])
    assert clock.slept_s == pytest.approx([0.1, 0.1])  # waited for the slot, not after lateness
    assert base.compass_rad() == pytest.approx(0.0)


# --- missions -------------------------------------------------------------------------------


def test_goal_runs_queued_active_succeeded_with_feedback_and_residuals(system: System) -> None:
    goal = system.submit(2)
    assert goal.state == "queued" and goal.target_node == 2
    final = system.status.wait(goal.goal_id, "succeeded")
    assert final.path_nodes == (0, 1, 2)  # the robot starts at the node nearest its odometry
    assert (final.current_node, final.next_node, final.nodes_remaining) == (2, None, 0)
    assert final.distance_remaining_m == 0.0 and final.eta_s == 0.0
    assert [r.node for r in final.residuals] == [1, 2]
    for r in final.residuals:  # the scripted truth's offset, in report units
        assert r.dx_cm == pytest.approx(100 * OFFSET.x_m, abs=1e-6)
        assert r.dy_cm == pytest.approx(100 * OFFSET.y_m, abs=1e-6)
        assert r.dtheta_deg == pytest.approx(math.degrees(OFFSET.theta_rad), abs=1e-6)

    history = system.status.history(goal.goal_id)
    assert [g.revision for g in history] == list(range(len(history)))  # every change published
    assert [g.state for g in history][:2] == ["queued", "active"]
    feedback = [(g.current_node, g.next_node, g.nodes_remaining, g.distance_remaining_m)
                for g in history if g.path_nodes]
    assert feedback[0] == (0, 1, 2, pytest.approx(2.0))
    assert feedback[1] == (1, 2, 1, pytest.approx(1.0))
    eta_after_first = next(g.eta_s for g in history if g.current_node == 1)
    assert eta_after_first is not None and eta_after_first > 0
    # per hop: dead reckoning to the standoff, then four control steps (three commands, all
    # zero with the scripted results: the robot is where the model says). Reached without
    # moving, right after the hop, is doubted: the rest of the standoff open loop, and the
    # four steps again, whose declaration stands. A stop around it all
    nav = NavigationParams()
    v = nav.approach_speed_mps * nav.period_s
    reckon = math.ceil((1.0 - nav.approach_standoff_m) / v)
    creep = math.ceil(nav.approach_standoff_m / v)
    cmds = [(c.vx_mps, c.vy_mps, c.omega_radps) for c in system.script.commands]
    zero = (0.0, 0.0, 0.0)
    hop = ([pytest.approx((0.7 / reckon / nav.period_s, 0.0, 0.0))] * reckon + [zero] * 3
           + [pytest.approx((0.3 / creep / nav.period_s, 0.0, 0.0))] * creep + [zero] * 3)
    assert cmds == [zero, *hop, *hop, zero]

    got = system.ask(keys.CONTROLLER_GOAL_GET, GoalGetRequest(goal_id=goal.goal_id))
    assert got == final
    listed = system.ask(keys.CONTROLLER_GOAL_LIST, GoalListRequest(), GoalStatusList)
    assert [g.goal_id for g in listed.goals] == [goal.goal_id]

    # the next mission starts where this one ended, not at the odometry's nearest node
    back = system.submit(0)
    assert system.status.wait(back.goal_id, "succeeded").path_nodes == (2, 1, 0)


def test_second_goal_queues_and_cancel_works_on_active_and_queued(system: System) -> None:
    system.script.scale = 0.9  # never reached: the first goal stays active
    params_steps = 8
    first = system.submit(1)
    system.status.wait(first.goal_id, "active")
    second = system.submit(2)
    third = system.submit(1)
    assert (second.state, third.state) == ("queued", "queued")
    queued = system.ask(keys.CONTROLLER_GOAL_LIST, GoalListRequest(state="queued", order="oldest"),
                        GoalStatusList)
    assert [g.goal_id for g in queued.goals] == [second.goal_id, third.goal_id]

    # cancel the queued third: it never runs
    canceled = system.ask(keys.CONTROLLER_GOAL_CANCEL, CancelRequest(goal_id=third.goal_id))
    assert canceled.state == "canceled" and canceled.error.code == "canceled"
    # cancel the active first once it has driven a little: the robot gets a zero command
    system.script.wait(lambda s: len(s.commands) >= 3)
    system.ask(keys.CONTROLLER_GOAL_CANCEL, CancelRequest(goal_id=first.goal_id))
    system.status.wait(first.goal_id, "canceled")
    # the second goal then runs, and fails on its step budget (scale never right)
    failed = system.status.wait(second.goal_id, "failed", timeout_s=WAIT_S)
    assert failed.error.code == "node_not_reached"
    assert f"within {params_steps} control steps" in failed.error.message
    assert "active" not in [g.state for g in system.status.history(third.goal_id)]

    # a canceled goal's mission stopped the robot before the next one started
    def zero(c: VelocityCommand) -> bool:
        return (c.vx_mps, c.vy_mps, c.omega_radps) == (0.0, 0.0, 0.0)

    cmds = system.script.commands
    assert any(c.vx_mps != 0.0 for c in cmds)
    assert zero(cmds[-1])
    # cancelling an ended goal is a conflict; an unknown goal is not found
    err = system.error_of(keys.CONTROLLER_GOAL_CANCEL, CancelRequest(goal_id=first.goal_id))
    assert err.code == ErrorCode.CONFLICT
    err = system.error_of(keys.CONTROLLER_GOAL_CANCEL, CancelRequest(goal_id="nope"))
    assert err.code == ErrorCode.NOT_FOUND
    err = system.error_of(keys.CONTROLLER_GOAL_GET, GoalGetRequest(goal_id="nope"))
    assert err.code == ErrorCode.NOT_FOUND


def test_unknown_node_or_robot_is_not_found_and_bad_input_rejected(system: System) -> None:
    err = system.error_of(keys.CONTROLLER_GOAL_SUBMIT, GoalRequest(robot_id=ROBOT,
                                                                    target_node=99))
    assert err.code == ErrorCode.NOT_FOUND and "unknown node 99" in err.message
    err = system.error_of(keys.CONTROLLER_GOAL_SUBMIT, GoalRequest(robot_id="robot-9",
                                                                    target_node=1))
    assert err.code == ErrorCode.NOT_FOUND and "robot-9" in err.message
    bad_id = msgpack.packb({"v": 1, "type": "goal_request",
                            "body": {"robot_id": "a/*", "target_node": 1}})
    replies = list(system.client.get(keys.CONTROLLER_GOAL_SUBMIT, payload=bad_id, timeout=5))
    assert len(replies) == 1 and replies[0].err is not None
    assert decode(replies[0].err.payload.to_bytes(), expected=ErrorReply).code == "bad_request"
    listed = system.ask(keys.CONTROLLER_GOAL_LIST, GoalListRequest(), GoalStatusList)
    assert listed.goals == ()


def test_unreachable_target_fails(system: System) -> None:
    goal = system.submit(3)
    failed = system.status.wait(goal.goal_id, "failed")
    assert failed.error.code == "unreachable"
    assert "node 3 is not reachable from node 0" in failed.error.message


def test_garbage_on_every_controller_key_is_counted_and_the_controller_still_serves(
    system: System,
) -> None:
    query_keys = (keys.CONTROLLER_GOAL_SUBMIT, keys.CONTROLLER_GOAL_CANCEL,
                  keys.CONTROLLER_GOAL_LIST, keys.CONTROLLER_GOAL_GET)
    wrong_type = encode(ErrorReply(code="x", message="not a request"))
    bad = (*GARBAGE, None, wrong_type)
    for key in query_keys:
        for payload in bad:
            replies = list(system.client.get(key, payload=payload, timeout=5))
            assert len(replies) == 1 and replies[0].err is not None, key
            err = decode(replies[0].err.payload.to_bytes(), expected=ErrorReply)
            assert err.code == ErrorCode.BAD_REQUEST
    assert system.controller is not None
    rejected = system.controller.counters.snapshot()["rejected"]
    assert {k: rejected.get(k) for k in query_keys} == dict.fromkeys(query_keys, len(bad))
    goal = system.submit(1)
    assert system.status.wait(goal.goal_id, "succeeded").current_node == 1


def test_no_workers_fails_with_service_missing(tmp_path: Path) -> None:
    s = System(tmp_path, workers=0)
    try:
        goal = s.submit(1)
        failed = s.status.wait(goal.goal_id, "failed")
        assert failed.error.code == "service_missing"
        assert "no recognition worker" in failed.error.message
        # the controller keeps serving
        assert s.ask(keys.CONTROLLER_GOAL_GET, GoalGetRequest(goal_id=goal.goal_id)).state == \
            "failed"
    finally:
        s.close()


def test_missing_sensor_or_base_fails_with_service_missing(tmp_path: Path) -> None:
    s = System(tmp_path, sensor=False)
    try:
        goal = s.submit(1)
        failed = s.status.wait(goal.goal_id, "failed")
        assert failed.error.code == "service_missing"
        assert "sensor of robot-1" in failed.error.message
        s.robot.token.undeclare()  # the base goes away: the robot is known but not alive
        with s.script.cond:
            n_cmds = len(s.script.commands)
        assert s.controller is not None
        assert s.controller.robots.wait_until(ROBOT, alive=False, timeout_s=WAIT_S)
        goal = s.submit(1)
        failed = s.status.wait(goal.goal_id, "failed")
        assert failed.error.code == "service_missing" and "base" in failed.error.message
        assert len(s.script.commands) == n_cmds  # it did not command a base it thinks gone
        s.robot.token = declare_service_token(s.robot_session, "base", ROBOT)
    finally:
        s.close()


def test_controller_waits_for_the_planner_then_serves(tmp_path: Path) -> None:
    from services import planner as planner_service

    s = System(tmp_path, planner=False)
    try:
        assert not s.ctl.done.is_set()
        token_seen = threading.Event()
        sub = s.client.liveliness().declare_subscriber(
            keys.service_alive_all("controller"), lambda _: token_seen.set(), history=True)
        assert not token_seen.wait(0.3)  # no map yet: not ready
        s.start_planner(planner_service.run)
        wait_ready(s.client, s.ctl)
        sub.undeclare()
        goal = s.submit(2)
        assert s.status.wait(goal.goal_id, "succeeded").path_nodes == (0, 1, 2)
    finally:
        s.close()


# --- against the real sensor, base and recognition services ---------------------------------




@pytest.fixture
def real_system(corridor_map: Path, world0) -> Iterator[tuple[Router, zenoh.Session]]:
    """The real services; the sensor without noise, so that a mission takes few steps."""
    with real_services(corridor_map, world0, "none") as system:
        yield system


def real_mission(router: Router, client: zenoh.Session, targets: list[int],
                 timeout_s: float) -> tuple[list[GoalStatus], controller.Controller]:
    """Submit goals to `targets` back to back; their final statuses once all ended."""
    holder: dict = {}
    with running(client, controller.run, settings_for(router, "controller"),
                 params=replace(ControllerParams(), job_timeout_s=30.0),
                 on_ready=lambda c: holder.setdefault("c", c)):
        status = StatusLog(client)
        goals = [request(client, keys.CONTROLLER_GOAL_SUBMIT,
                         GoalRequest(robot_id=ROBOT, target_node=t), GoalStatus)
                 for t in targets]
        assert [g.state for g in goals] == ["queued"] * len(goals)
        finals = [status.wait(g.goal_id, "succeeded", timeout_s=timeout_s) for g in goals]
        status.sub.undeclare()
    return finals, holder["c"]


def test_pool_step_equals_the_in_process_step(real_system) -> None:
    """The three angles on the two workers (one job each), combined here ==
    LocalNavigator.step in process."""
    router, client = real_system
    from services.controller.adapters import BusSensor, planner_model_fetcher

    scene = BusSensor(client, ROBOT).capture()
    fetch = planner_model_fetcher(client)
    with WorkerPool(client, grace_s=5.0) as pool:
        pool.wait_for_workers(2)
        remote = PoolLocalNavigator(pool, fetch)
        local = LocalNavigator()
        node = fetch_map(client).node(1)  # as the controller sees it: views without segments
        assert node.models[0].n_segments == 0
        remote.begin(node, 0)
        local.set_model(fetch(1, 0), key=(1, 0))
        for _ in range(3):  # coarse-to-fine state advances identically
            a, b = remote.step(scene), local.step(scene)
            assert (a.vx_mps, a.vy_mps, a.omega_radps, a.reached) == \
                (b.vx_mps, b.vy_mps, b.omega_radps, b.reached)
            assert a.state == b.state
        assert pool.stats.sent == 6 and len(pool.stats.per_worker) == 2


def test_real_mission_reaches_the_next_node_with_small_residuals(real_system) -> None:
    (final,), ctl = real_mission(*real_system, [1], timeout_s=60.0)
    assert final.path_nodes == (0, 1)
    assert len(final.residuals) == 1
    r = final.residuals[0]
    assert abs(r.dx_cm) < 10 and abs(r.dy_cm) < 10 and abs(r.dtheta_deg) < 1.0
    assert ctl.bus.queries["job"] == 2 * ctl.bus.queries["capture"]  # a job per worker


@pytest.mark.slow
def test_real_missions_under_paper_noise_one_after_the_other(corridor_map: Path, world0) -> None:
    """Two queued goals with the paper perturbations: 0 → 1, then 1 → 3 (eastward: going
    west, node 1's model of the corridor's end wall 1.6 m ahead is not approached, in
    process alike)."""
    with real_services(corridor_map, world0, "paper") as (router, client):
        first, second = real_mission(router, client, [1, 3], timeout_s=120.0)[0]
    assert first.path_nodes == (0, 1) and second.path_nodes == (1, 3)
    residuals = first.residuals + second.residuals
    assert [r.node for r in residuals] == [1, 3]
    for r in residuals:
        assert abs(r.dx_cm) < 10 and abs(r.dy_cm) < 10 and abs(r.dtheta_deg) < 1.0


def test_goal_wire_state_names_match_the_store() -> None:
    assert [s.value for s in GoalState] == list(MISSION_STATES)
