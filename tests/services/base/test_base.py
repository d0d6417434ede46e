"""The base service against a real loopback router: lockstep stepping, realtime safety stop,
start pose from the planner, bad payloads, SIGTERM."""

from __future__ import annotations

import dataclasses
import math
import queue
import signal
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest
import zenoh

from services import base as base_service
from services.base import sim_state
from services.base.sim_state import BaseState
from services.common import (
    QueryServer,
    ServiceError,
    ServiceSettings,
    StartupError,
    request,
    service_rng,
)
from shared.bus import keys
from shared.bus.codec import decode, encode
from shared.bus.schemas import (
    CaptureTruths,
    Compass,
    ErrorCode,
    ErrorReply,
    NodeInfo,
    Odometry,
    TruthPose,
    VelocityCommand,
)
from shared.bus.session import Router
from shared.method.geometry import Pose2D
from shared.method.topomap import map_fingerprint
from shared.sim.base import BaseParams, HolonomicBase
from shared.sim.mapbuild import save_built
from tests.method.test_topomap import small_map
from tests.support.service_harness import (
    GARBAGE,
    WAIT_S,
    ServiceThread,
    child_env,
    running,
    service_process,
    settings_for,
    wait_ready,
)

START = Pose2D(1.0, 2.0, 0.5)


def cmd(seq: int, vx: float = 0.0, vy: float = 0.0, omega: float = 0.0) -> VelocityCommand:
    return VelocityCommand(vx_mps=vx, vy_mps=vy, omega_radps=omega, stamp_s=0.1 * seq, seq=seq)


def subscribe(session: zenoh.Session, key: str, kind: type) -> tuple[queue.Queue, object]:
    q: queue.Queue = queue.Queue()
    sub = session.declare_subscriber(
        key, lambda s: q.put(decode(s.payload.to_bytes(), expected=kind))
    )
    return q, sub


def test_lockstep_each_command_is_one_control_period(router: Router, session: zenoh.Session
                                                     ) -> None:
    settings = settings_for(router, "base", start_pose=START, world_seed=3)
    commands = [cmd(1, 0.3), cmd(2, 0.2, 0.1, 0.3), cmd(3, 1.0, 1.0, -2.0), cmd(4)]
    # the oracle: a HolonomicBase seeded as the service seeds its own
    oracle = HolonomicBase(service_rng(settings, "base"), BaseParams(), START, world_seed=3)
    oracle.compass_rad()  # the service publishes one compass reading at start
    odom_q, odom_sub = subscribe(session, keys.robot_odom("robot-1"), Odometry)
    compass_q, compass_sub = subscribe(session, keys.robot_compass("robot-1"), Compass)
    truth_q, truth_sub = subscribe(session, keys.sim_truth("robot-1"), TruthPose)
    with running(session, base_service.run, settings):
        for k, c in enumerate(commands, start=1):
            reply = request(session, keys.robot_cmd("robot-1"), c, Odometry)
            applied = oracle.command(c.vx_mps, c.vy_mps, c.omega_radps)
            compass = oracle.compass_rad()
            assert reply.cmd_seq == c.seq
            assert reply.stamp_s == pytest.approx(0.1 * k, abs=1e-12)
            assert (reply.x_m, reply.y_m, reply.theta_rad) == (
                oracle.odometry.x_m, oracle.odometry.y_m, oracle.odometry.theta_rad
            )
            assert reply.compass_theta_rad == compass
            truth = request(session, keys.sim_truth("robot-1"), None, TruthPose)
            assert (truth.x_m, truth.y_m, truth.theta_rad) == (
                oracle.true_pose.x_m, oracle.true_pose.y_m, oracle.true_pose.theta_rad
            )
            assert truth.stamp_s == reply.stamp_s
            if k == 3:  # saturated: 0.4 m/s planar, 0.5 rad/s
                assert math.hypot(applied.vx_mps, applied.vy_mps) == pytest.approx(0.4)
                assert applied.omega_radps == -0.5
        # a zero command: one more period passes, nothing moves
        assert reply.stamp_s == pytest.approx(0.4)
        # the streams: the start state, then one sample per command
        odoms = [odom_q.get(timeout=WAIT_S) for _ in range(len(commands) + 1)]
        compasses = [compass_q.get(timeout=WAIT_S) for _ in range(len(commands) + 1)]
        truths = [truth_q.get(timeout=WAIT_S) for _ in range(len(commands) + 1)]
    for s in (odom_sub, compass_sub, truth_sub):
        s.undeclare()
    assert [o.stamp_s for o in odoms] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    assert (odoms[0].x_m, odoms[0].y_m, odoms[0].theta_rad) == (START.x_m, START.y_m,
                                                                START.theta_rad)
    assert odoms[-1].x_m == reply.x_m and odoms[-1].cmd_seq == 4
    assert compasses[-1].theta_rad == reply.compass_theta_rad
    assert truths[-1].x_m == oracle.true_pose.x_m
    # the truth drifts from odometry by the actuation noise, a few millimetres
    gap = math.hypot(truths[-1].x_m - odoms[-1].x_m, truths[-1].y_m - odoms[-1].y_m)
    assert 0 < gap < 0.01


def test_lockstep_runs_are_reproducible(router: Router, session: zenoh.Session) -> None:
    def drive() -> list[tuple[float, float, float]]:
        settings = settings_for(router, "base", start_pose=START, world_seed=5)
        with running(session, base_service.run, settings):
            out = []
            for k in range(1, 6):
                request(session, keys.robot_cmd("robot-1"), cmd(k, 0.3, 0.05, 0.2), Odometry)
                t = request(session, keys.sim_truth("robot-1"), None, TruthPose)
                out.append((t.x_m, t.y_m, t.theta_rad))
        return out

    assert drive() == drive()


def test_realtime_stops_without_commands(router: Router, session: zenoh.Session) -> None:
    settings = settings_for(router, "base", start_pose=START, clock="realtime")
    odom_q, odom_sub = subscribe(session, keys.robot_odom("robot-1"), Odometry)
    with running(session, base_service.run, settings):
        reply = request(session, keys.robot_cmd("robot-1"), cmd(1, 0.2), Odometry)
        assert reply.cmd_seq == 1
        # wait for samples well past the 0.5 s hold (events, bounded by WAIT_S)
        late: list[Odometry] = []
        while len(late) < 3:
            o = odom_q.get(timeout=WAIT_S)
            if o.stamp_s > reply.stamp_s + 0.8:
                late.append(o)
        truth = request(session, keys.sim_truth("robot-1"), None, TruthPose)
    odom_sub.undeclare()
    # odometry integrates the saturated command without noise: exactly 0.2 m/s for 0.5 s
    moved = (late[0].x_m - reply.x_m, late[0].y_m - reply.y_m)
    assert math.hypot(*moved) == pytest.approx(0.1, abs=1e-9)
    assert math.atan2(moved[1], moved[0]) == pytest.approx(START.theta_rad, abs=1e-9)
    # and then it stays put
    assert all((o.x_m, o.y_m, o.theta_rad) == (late[0].x_m, late[0].y_m, late[0].theta_rad)
               for o in late)
    # the truth moved about as far (2 % actuation noise)
    assert math.hypot(truth.x_m - START.x_m, truth.y_m - START.y_m) == pytest.approx(0.1, rel=0.1)


def test_start_pose_is_the_true_pose_of_the_start_node(router: Router, session: zenoh.Session,
                                                       tmp_path: Path) -> None:
    """The planner's node holds the believed pose only; the true capture pose is the
    simulator's (the map's truth sidecar), which the base also serves for the residuals.
    Without a sidecar the robot starts on the believed pose and no truth is served."""
    node = NodeInfo(node_id=4, x_m=3.0, y_m=1.0, theta_rad=0.2)
    tmap = small_map(n_nodes=6)  # node 4 truly at (4.81, 0.38, 0.201)
    save_built(tmap, tmp_path / "m.snmap")
    server = QueryServer(session)

    def on_node(_: None, key: str) -> NodeInfo:
        if keys.parse_planner_node(key) != 4:
            raise ServiceError(ErrorCode.NOT_FOUND, "no such node")
        return node

    stop = threading.Event()
    t = threading.Thread(target=server.serve, args=(stop,), daemon=True)
    try:
        # the base waits for the planner: start it first, the fake planner after
        svc = ServiceThread(base_service.run, settings_for(
            router, "base", start_node=4, map_path=str(tmp_path / "m.snmap")))
        server.add(keys.PLANNER_NODE_ALL, None, on_node)
        t.start()
        wait_ready(session, svc)
        truth = request(session, keys.sim_truth("robot-1"), None, TruthPose)
        true4 = tmap.node(4).true_pose
        assert (truth.x_m, truth.y_m, truth.theta_rad) == (true4.x_m, true4.y_m,
                                                           true4.theta_rad)
        captures = request(session, keys.SIM_CAPTURE_TRUTH, None, CaptureTruths)
        assert captures.x_m == tuple(n.true_pose.x_m for n in tmap.nodes)
        assert captures.map_fingerprint == map_fingerprint(tmap)
        svc.stop()
        # a map without its truth: the believed pose, and no capture truth to serve
        (tmp_path / "m.snmap.truth.json").unlink()
        svc = ServiceThread(base_service.run, settings_for(
            router, "base", start_node=4, map_path=str(tmp_path / "m.snmap")))
        wait_ready(session, svc)
        truth = request(session, keys.sim_truth("robot-1"), None, TruthPose)
        assert (truth.x_m, truth.y_m, truth.theta_rad) == (3.0, 1.0, 0.2)
        with pytest.raises(ServiceError) as err:
            request(session, keys.SIM_CAPTURE_TRUTH, None, CaptureTruths)
        assert err.value.code == ErrorCode.NOT_FOUND
        svc.stop()
        # a start node the map lacks stops the service at start
        bad = ServiceThread(base_service.run, settings_for(router, "base", start_node=9))
        assert bad.done.wait(WAIT_S)
        assert isinstance(bad.error, StartupError) and "start node 9" in str(bad.error)
    finally:
        stop.set()
        t.join(WAIT_S)
        server.close()


def test_garbage_on_every_key_is_rejected_and_the_base_still_answers(
    router: Router, session: zenoh.Session
) -> None:
    settings = settings_for(router, "base", start_pose=START)
    listened = [keys.robot_cmd("robot-1"), keys.sim_truth("robot-1")]
    with running(session, base_service.run, settings):
        for key in listened:
            for junk in GARBAGE:
                replies = list(session.get(key, payload=junk, timeout=5.0))
                assert len(replies) == 1 and replies[0].err is not None
                err = decode(replies[0].err.payload.to_bytes(), expected=ErrorReply)
                assert err.code == ErrorCode.BAD_REQUEST
        # a message that decodes but is of the wrong type is rejected too
        wrong = list(session.get(listened[0], payload=encode(TruthPose(
            x_m=0.0, y_m=0.0, theta_rad=0.0, stamp_s=0.0)), timeout=5.0))
        assert wrong[0].err is not None
        reply = request(session, keys.robot_cmd("robot-1"), cmd(1, 0.1), Odometry)
        assert reply.cmd_seq == 1 and reply.x_m > START.x_m


def test_sigterm_stops_the_subprocess_cleanly(router: Router, session: zenoh.Session) -> None:
    env = child_env(router, STEREONAV_START_POSE="0,0,0", STEREONAV_INSTANCE="base-sub")
    with service_process("base", env, stdout=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        ready = threading.Event()
        sub = session.liveliness().declare_subscriber(
            keys.service_alive("base", "base-sub"), lambda s: ready.set(), history=True
        )
        assert ready.wait(WAIT_S), "the base subprocess did not become ready"
        sub.undeclare()
        odom = request(session, keys.robot_cmd("robot-1"), cmd(1, 0.1), Odometry)
        assert odom.cmd_seq == 1
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "SIGTERM received" in err and "base stopped" in err


def test_simulated_base_realtime_integration_with_a_fake_clock() -> None:
    """Partial periods: the command holds until it expires, then the base rests."""
    now = [100.0]
    settings = ServiceSettings(service="base", clock="realtime")
    sim = base_service.SimulatedBase(settings, Pose2D(0.0, 0.0, 0.0),
                                     params=BaseParams.noise_free(), clock=lambda: now[0])
    now[0] += 0.25
    sim.command(cmd(1, 0.4))  # arrives at 0.25 s: nothing moved before it
    assert sim.base.odometry.x_m == 0.0 and sim.time_s == pytest.approx(0.25)
    now[0] += 0.2
    sim.advance()
    assert sim.base.odometry.x_m == pytest.approx(0.08)
    now[0] += 1.0
    sim.advance()  # held until 0.75 s, then rest
    assert sim.base.odometry.x_m == pytest.approx(0.2)
    assert sim.time_s == pytest.approx(1.45)
    assert np.isclose(sim.base.true_pose.x_m, 0.2)



def test_a_resent_command_is_applied_once() -> None:
    """The controller re-sends a command whose reply was lost (a bus outage): same seq and
    stamp is the same command, and lockstep time must advance one period, not two."""
    settings = ServiceSettings(service="base", clock="lockstep")
    sim = base_service.SimulatedBase(settings, Pose2D(0.0, 0.0, 0.0),
                                     params=BaseParams.noise_free())
    first = cmd(1, 0.4)
    sim.command(first)
    sim.command(first)
    assert sim.commands == 1 and sim.time_s == pytest.approx(0.1)
    assert sim.base.odometry.x_m == pytest.approx(0.04)
    sim.command(cmd(2, 0.4))
    assert sim.commands == 2 and sim.base.odometry.x_m == pytest.approx(0.08)


def test_a_robots_base_and_sensor_are_named_after_the_robot() -> None:
    env = {"STEREONAV_ROBOT_ID": "r7"}
    assert ServiceSettings.from_env(env, service="base").instance == "r7"
    assert ServiceSettings.from_env(env, service="sensor").instance == "r7"
    assert ServiceSettings.from_env(env, service="planner").instance != "r7"


def test_the_base_noise_follows_its_settings():
    def base(**kw) -> HolonomicBase:
        return base_service.SimulatedBase(ServiceSettings(service="base", **kw), START).base

    biased, white = base(world_seed=4), base(world_seed=4, base_noise="white")
    assert biased.biased and biased.field is not None and biased.drift_bias_radps != 0.0
    assert not white.biased and white.field is None
    # the compass field is the world's: another world, another field
    assert base(world_seed=5).compass_distortion_rad() != biased.compass_distortion_rad()
    # double doubles the base's noise too
    assert base(profile="double").params.heading_drift_radps == pytest.approx(0.004)
    assert base(profile="crowded").params == BaseParams()


# -- a restarted base resumes its robot (STEREONAV_SIM_STATE) -------------------------------------
# so a base killed mid-mission neither teleports its robot nor re-applies a command


def test_sim_state_roundtrip_and_refusals(tmp_path: Path) -> None:
    path = tmp_path / "base.json"
    assert sim_state.load(path, "robot-1") is None  # no file yet: start at the start node
    state = BaseState("robot-1", Pose2D(1.5, -2.0, 3.0), Pose2D(1.4, -2.1, 2.9), 12.3, (7, 0.7), 7)
    sim_state.save(path, state)
    assert sim_state.load(path, "robot-1") == state
    assert [p.name for p in tmp_path.iterdir()] == ["base.json"]  # no temporary left
    with pytest.raises(StartupError, match="robot-1"):
        sim_state.load(path, "robot-2")
    for bad in ("{", '{"version": 9}', path.read_text().replace("12.3", "NaN")):
        path.write_text(bad)
        with pytest.raises(StartupError, match=str(path)):
            sim_state.load(path, "robot-1")


def _truth(session: zenoh.Session) -> Pose2D:
    t = request(session, keys.sim_truth("robot-1"), None, TruthPose)
    return Pose2D(t.x_m, t.y_m, t.theta_rad)


def test_a_restarted_base_resumes_its_robot(router: Router, session: zenoh.Session,
                                            tmp_path: Path) -> None:
    settings: ServiceSettings = settings_for(router, "base", start_pose=START,
                                             sim_state_path=tmp_path / "base.json")
    moves = [VelocityCommand(vx_mps=0.3, vy_mps=0.1, omega_radps=0.2, stamp_s=0.1 * k, seq=k)
             for k in range(1, 6)]
    with running(session, base_service.run, settings):
        for c in moves:
            last = request(session, keys.robot_cmd("robot-1"), c, Odometry)
        before = _truth(session)
    assert before != START
    # each run under its own instance name: the readiness wait must not see the last one's token
    settings = dataclasses.replace(settings, instance="base-again")
    with running(session, base_service.run, settings):  # a new process would do the same
        assert _truth(session) == before  # not back at its start pose
        # the last command re-sent (its reply was lost): answered, not applied twice
        again = request(session, keys.robot_cmd("robot-1"), moves[-1], Odometry)
        assert (again.x_m, again.y_m, again.stamp_s) == (last.x_m, last.y_m, last.stamp_s)
        nxt = VelocityCommand(vx_mps=0.3, vy_mps=0.0, omega_radps=0.0, stamp_s=0.6, seq=6)
        moved = request(session, keys.robot_cmd("robot-1"), nxt, Odometry)
        assert moved.stamp_s == pytest.approx(0.6) and moved.x_m != last.x_m
    plain = settings_for(router, "base", start_pose=START, instance="base-plain")  # no file
    with running(session, base_service.run, plain):
        assert _truth(session) == START
