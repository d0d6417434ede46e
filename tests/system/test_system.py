"""The launched system end to end: router + every service as its own process, driven over REST.

One system serves the module's tests in order (each test leaves it working for the next):
a whole mission through the gateway in lockstep; garbage on every key a service listens on,
then a mission; a worker SIGKILLed during a mission; the router process SIGKILLed during a mission.
The map is a short stretch of the default world's corridor, so missions take seconds, and
the perturbation profile is `none`: these tests are about the plumbing (processes, bus,
failures), and the vision's accuracy under noise has its own tests and the evaluation.
"""

from __future__ import annotations

import os
import signal

import httpx
import numpy as np
import pytest
import zenoh

from services.cli.launcher import LocalSystem, SystemConfig
from shared.bus import keys
from shared.bus.session import free_tcp_port
from shared.sim.mapbuild import save_built
from tests.support.service_harness import corridor_stretch
from tests.support.wait import wait_goal_final, wait_until

ROBOT = "robot-1"
N_NODES = 4


@pytest.fixture(scope="module")
def corridor_map(tmp_path_factory, world0):
    path = tmp_path_factory.mktemp("map") / "corridor.snmap"
    save_built(corridor_stretch(world0, N_NODES, 2.4), path)
    return path


@pytest.fixture(scope="module")
def system(corridor_map, tmp_path_factory):
    yield from launched(corridor_map, tmp_path_factory, workers=3, start_nodes=[0])


def launched(corridor_map, tmp_path_factory, **config):
    """The system on the corridor map under `none` (`config`: SystemConfig's other fields),
    started; stopped after the module, every service with a clean exit."""
    config = SystemConfig(robots=1, port=free_tcp_port(),
                          zenoh_listen=f"tcp/127.0.0.1:{free_tcp_port()}",
                          map_path=str(corridor_map), log_dir=tmp_path_factory.mktemp("logs"),
                          profile="none", state_dir=tmp_path_factory.mktemp("state"), **config)
    sys_ = LocalSystem(config, N_NODES)
    sys_.start(ready_timeout_s=120)
    yield sys_
    codes = sys_.stop(grace_s=10)
    # every service unwinds on SIGTERM with a clean exit (the SIGKILLed worker was restarted)
    assert all(code == 0 for code in codes.values()), codes


def run_goal(http, target, during=None, timeout_s=120.0):
    r = http.post("/api/v1/goals", json={"robot_id": ROBOT, "target_node": target})
    assert r.status_code == 202, r.text
    goal = r.json()
    assert goal["state"] in ("queued", "active")
    goal_id, fired = goal["goal_id"], False

    def read() -> dict | None:
        nonlocal goal, fired
        r = http.get(f"/api/v1/goals/{goal_id}")
        if r.status_code == 503:  # the bus is down (router restart): the gateway says so
            assert "detail" in r.json()
            return None
        assert r.status_code == 200, r.text
        goal = r.json()
        if during and not fired and goal["state"] == "active" and goal.get("residuals"):
            during()  # once the first node is reached: a mission truly in flight
            fired = True
        return goal

    return wait_goal_final(read, timeout_s)


def assert_succeeded(goal, target):
    assert goal["state"] == "succeeded", goal.get("error")
    assert goal["path"][-1] == target and goal["nodes_remaining"] == 0
    assert [r["node"] for r in goal["residuals"]] == goal["path"][1:]
    for r in goal["residuals"]:  # simulation truth at every approached node
        assert abs(r["dx_cm"]) < 30 and abs(r["dy_cm"]) < 30 and abs(r["dtheta_deg"]) < 3


def test_ready_and_a_whole_mission_through_rest(system, http):
    ready = http.get("/api/v1/system")
    assert ready.status_code == 200
    # one liveliness token per instance: the three workers are counted, not just "some"
    assert ready.json()["services"]["recognition"] == 3
    assert httpx.get(f"{system.gateway_url}/api/v1/robots").status_code == 401  # no token
    assert system.token_path is not None and system.token_path.stat().st_mode & 0o077 == 0
    robot = wait_until(  # the base's first heartbeat
        lambda: (r := http.get(f"/api/v1/robots/{ROBOT}").json())["pose"] is not None and r,
        10.0, interval_s=0.1, message="no pose from the base")
    assert robot["robot_id"] == ROBOT and set(robot["pose"]) >= {"x_m", "y_m", "theta_rad"}
    assert robot["current_node"] == 0 and robot["state"] == "idle"  # nearest its start pose
    graph = http.get("/api/v1/map").json()
    assert len(graph["nodes"]) == N_NODES and {"a": 0, "b": 1} in graph["edges"]
    goal = run_goal(http, N_NODES - 1)
    assert_succeeded(goal, N_NODES - 1)
    assert http.get(f"/api/v1/robots/{ROBOT}").json()["current_node"] == N_NODES - 1
    listed = http.get("/api/v1/goals", params={"state": "succeeded", "robot_id": ROBOT}).json()
    assert goal["goal_id"] in [g["goal_id"] for g in listed["data"]]


def garbage_keys(worker_ids):
    ks = [keys.robot_capture(ROBOT), keys.robot_cmd(ROBOT), keys.sim_truth(ROBOT),
          keys.PLANNER_MAP, keys.PLANNER_NODES, keys.PLANNER_PLAN, keys.planner_node(0),
          keys.planner_model(0, 0), keys.CONTROLLER_GOAL_SUBMIT, keys.CONTROLLER_GOAL_CANCEL,
          keys.CONTROLLER_GOAL_PAUSE, keys.CONTROLLER_GOAL_RESUME, keys.CONTROLLER_GOAL_LIST,
          keys.CONTROLLER_GOAL_GET]
    return ks + [keys.recognition_job(w) for w in worker_ids]


def test_garbage_on_every_key_then_a_mission(system, http):
    rng = np.random.default_rng(0)
    payloads = [b"", b"\x00", b"\xc1\xc1\xc1", rng.bytes(64), rng.bytes(4096),
                b"\x81\xa1v\xcd\x03\xe7",  # a msgpack map with a wrong schema version
                b"\x92\x01\x02"]  # valid msgpack, not a map
    conf = system.bus_settings()
    from shared.bus.session import open_session

    answered = 0
    with open_session(conf) as s:
        alive = s.liveliness().get(keys.RECOGNITION_ALIVE_ALL, timeout=2.0)
        workers = [keys.worker_id_from_alive_key(str(r.ok.key_expr)) for r in alive if r.ok]
        assert len(workers) == 3
        for key in garbage_keys(workers):
            for p in payloads:
                s.put(key, p)  # a put on a queryable's key must be ignored too
                for reply in s.get(key, payload=p, timeout=3.0):
                    answered += 1
                    if p:  # an empty query is a valid request on the keys that take none
                        assert reply.err is not None, f"{key} accepted garbage {p!r}"
    assert answered >= len(payloads) * 10  # the services answered with errors, not silence
    assert http.get("/api/v1/system").status_code == 200
    assert_succeeded(run_goal(http, 0), 0)


def test_a_worker_killed_mid_mission_the_goal_still_succeeds_and_it_comes_back(system, http,
                                                                               caplog):
    killed = []

    def kill_a_worker():
        killed.append(system.kill("recognition-1", signal.SIGKILL))

    goal = run_goal(http, N_NODES - 1, during=kill_a_worker)
    assert_succeeded(goal, N_NODES - 1)
    assert killed and system.restarts("recognition-1") == 1
    # the supervisor restarted it: all three serve again
    wait_until(lambda: http.get("/api/v1/system").status_code == 200, 60.0, interval_s=0.2,
               message="/api/v1/system after the worker's restart")
    assert system.pid("recognition-1") not in (None, killed[0])
    assert http.get("/api/v1/system").json()["services"]["recognition"] == 3
    # the restart was logged, with the worker's last lines
    assert "recognition-1 exited (killed by SIGKILL)" in caplog.text
    assert "its last lines:" in caplog.text


def test_the_router_killed_mid_mission_is_restarted_and_every_client_reconnects(system, http,
                                                                               caplog):
    killed = []

    def kill_the_router():
        killed.append(system.kill("router", signal.SIGKILL))

    goal = run_goal(http, 0, during=kill_the_router, timeout_s=180)
    assert_succeeded(goal, 0)  # its last hops went through the restarted router
    assert killed and system.restarts("router") == 1
    assert system.pid("router") not in (None, killed[0])
    assert "router exited (killed by SIGKILL)" in caplog.text
    # every service's tokens are back on the new router
    wait_until(lambda: http.get("/api/v1/system").status_code == 200, 60.0, interval_s=0.2,
               message="/api/v1/system after the router's restart")
    services = http.get("/api/v1/system").json()["services"]
    assert services == {"planner": 1, "controller": 1, "sensor": 1, "base": 1,
                        "recognition": 3}, services
    from shared.bus.session import open_session

    with open_session(system.bus_settings()) as s:  # the queryables were declared anew
        replies = list(s.get(keys.PLANNER_NODES, timeout=5.0))
        assert [r.ok is not None for r in replies] == [True], replies
        workers = [r for r in s.liveliness().get(keys.RECOGNITION_ALIVE_ALL, timeout=2.0) if r.ok]
        assert len(workers) == 3


def test_unknown_robot_and_node_over_the_real_bus(system, http):
    assert http.post("/api/v1/goals", json={"robot_id": "nobody", "target_node": 1}
                     ).status_code == 404
    assert http.post("/api/v1/goals", json={"robot_id": ROBOT, "target_node": 99}
                     ).status_code == 404
    assert http.post("/api/v1/goals", content=b"{not json",
                     headers={"content-type": "application/json"}).status_code in (400, 422)
    assert http.get("/api/v1/goals/0123456789abcdef").status_code == 404
    assert os.getpid() > 0 and zenoh is not None


def test_two_robots_served_by_one_controller_planner_and_pool(corridor_map, tmp_path):
    """Each robot is a sensor/base pair; one controller, planner and pool serve them all."""
    config = SystemConfig(workers=2, robots=2, port=free_tcp_port(),
                          zenoh_listen=f"tcp/127.0.0.1:{free_tcp_port()}",
                          map_path=str(corridor_map), log_dir=tmp_path, start_nodes=[0, 3],
                          profile="none", state_dir=tmp_path / "state")
    with LocalSystem(config, N_NODES) as sys2, httpx.Client(
            base_url=sys2.gateway_url, headers=sys2.auth_headers(), timeout=10.0) as http:
        robots = http.get("/api/v1/robots").json()
        assert robots["count"] == 2
        assert {r["robot_id"] for r in robots["data"]} == {"robot-1", "robot-2"}
        # apart along the corridor: solid robots cannot swap ends of it (the traffic control
        # refuses the head-on edge; docs/fleet.md), so each drives one hop towards the other
        goals = [http.post("/api/v1/goals", json={"robot_id": rid, "target_node": t}).json()
                 for rid, t in (("robot-1", 1), ("robot-2", 2))]
        assert all(g["state"] in ("queued", "active") for g in goals)
        done = [wait_goal_final(lambda g=g: http.get(f"/api/v1/goals/{g['goal_id']}").json(),
                                180, interval_s=0.3) for g in goals]
        for d, (start, target) in zip(done, ((0, 1), (3, 2)), strict=True):
            assert d["state"] == "succeeded", d.get("error")
            assert d["path"][0] == start and d["path"][-1] == target
