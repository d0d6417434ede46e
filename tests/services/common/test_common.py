"""services.common: settings from the environment, serving queries robustly, the healthcheck."""

from __future__ import annotations

import subprocess
import threading

import pytest
import zenoh

from services.common import (
    ConfigError,
    MessageCounters,
    QueryServer,
    ServiceError,
    ServiceSettings,
    declare_service_token,
    decode_or_reject,
    healthcheck,
    request,
    service_rng,
)
from shared.bus import keys
from shared.bus.codec import decode, encode
from shared.bus.schemas import ErrorCode, ErrorReply, Plan, PlanRequest
from shared.bus.session import Router, open_session
from shared.method.geometry import Pose2D
from tests.support.service_harness import GARBAGE, PYTHON, REPO, WAIT_S, child_env, run_service

# --- settings -------------------------------------------------------------------------------


def test_defaults() -> None:
    s = ServiceSettings.from_env({}, service="base")
    assert (s.robot_id, s.map_path, s.world_seed, s.profile, s.clock, s.log_level) == (
        "robot-1", None, 0, "paper", "lockstep", "INFO"
    )
    assert s.start_node == 0 and s.start_pose is None
    assert s.bus.mode == "peer" and not s.bus.multicast_scouting
    keys.validate_id(s.instance)  # hostname-pid, key-safe


def test_values_are_read() -> None:
    s = ServiceSettings.from_env(
        {
            "STEREONAV_ROBOT_ID": "r2",
            "STEREONAV_MAP_PATH": "/maps/a.snmap",
            "STEREONAV_WORLD_SEED": "7",
            "STEREONAV_PROFILE": "Double",
            "STEREONAV_CLOCK": "realtime",
            "STEREONAV_LOG_LEVEL": "debug",
            "STEREONAV_INSTANCE": "w-3",
            "STEREONAV_START_NODE": "12",
            "STEREONAV_START_POSE": " 1.5, -2, 0.25 ",
            "STEREONAV_ZENOH_MODE": "client",
            "STEREONAV_ZENOH_CONNECT": "tcp/zenoh:7447",
        },
        service="sensor",
    )
    assert (s.robot_id, s.map_path, s.world_seed, s.profile, s.clock, s.log_level) == (
        "r2", "/maps/a.snmap", 7, "double", "realtime", "DEBUG"
    )
    assert (s.instance, s.start_node, s.start_pose) == ("w-3", 12, Pose2D(1.5, -2.0, 0.25))
    assert s.bus.connect == ("tcp/zenoh:7447",)


@pytest.mark.parametrize(
    ("name", "value", "accepted"),
    [
        ("STEREONAV_ROBOT_ID", "robot/1", "A-Z a-z 0-9"),
        ("STEREONAV_ROBOT_ID", "*", "A-Z a-z 0-9"),
        ("STEREONAV_WORLD_SEED", "-1", "integer >= 0"),
        ("STEREONAV_WORLD_SEED", "zero", "integer >= 0"),
        ("STEREONAV_PROFILE", "heavy", "none | paper | double"),
        ("STEREONAV_CLOCK", "fast", "lockstep | realtime"),
        ("STEREONAV_LOG_LEVEL", "loud", "DEBUG | INFO"),
        ("STEREONAV_INSTANCE", "a b", "A-Z a-z 0-9"),
        ("STEREONAV_START_NODE", "1.5", "integer >= 0"),
        ("STEREONAV_START_POSE", "1,2", "x,y,theta"),
        ("STEREONAV_START_POSE", "1,2,nan", "x,y,theta"),
        ("STEREONAV_ZENOH_MODE", "router", "peer, client"),
    ],
)
def test_bad_values_name_the_variable(name: str, value: str, accepted: str) -> None:
    with pytest.raises(ConfigError) as e:
        ServiceSettings.from_env({name: value}, service="base")
    message = str(e.value)
    assert accepted in message
    assert (name if not name.startswith("STEREONAV_ZENOH") else "STEREONAV_ZENOH_") in message


def test_service_rng_is_reproducible_per_robot_and_stream() -> None:
    a = ServiceSettings(service="base", robot_id="robot-1")
    b = ServiceSettings(service="sensor", robot_id="robot-2")

    def draw(s: ServiceSettings, stream: str) -> float:
        return float(service_rng(s, stream).random())

    assert draw(a, "base") == draw(a, "base")
    assert draw(a, "base") != draw(b, "base")
    assert draw(a, "base") != draw(a, "sensor")


def test_bad_config_exits_2_with_one_line_naming_the_variable() -> None:
    env = {"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "STEREONAV_CLOCK": "fast"}
    proc = run_service("base", env)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "STEREONAV_CLOCK" in lines[0] and "lockstep" in lines[0]


# --- decoding and serving -------------------------------------------------------------------


def test_decode_or_reject_counts() -> None:
    c = MessageCounters()
    good = encode(PlanRequest(start_node=0, target_node=1))
    assert decode_or_reject(good, PlanRequest, key="k", counters=c) == PlanRequest(
        start_node=0, target_node=1
    )
    assert decode_or_reject(b"\x00junk", PlanRequest, key="k", counters=c) is None
    assert decode_or_reject(good, Plan, key="k", counters=c) is None  # wrong type
    assert decode_or_reject(b"", None, key="n", counters=c) is None  # fine: no payload
    assert decode_or_reject(b"x", None, key="n", counters=c) is None  # payload where none goes
    assert c.snapshot() == {"received": {"k": 3, "n": 2}, "rejected": {"k": 2, "n": 1}}


def _bad_request(session: zenoh.Session, key: str, payload: bytes) -> ErrorReply:
    replies = list(session.get(key, payload=payload, timeout=5.0))
    assert len(replies) == 1 and replies[0].err is not None
    return decode(replies[0].err.payload.to_bytes(), expected=ErrorReply)


def test_query_server_answers_errors_and_survives_garbage(
    router: Router, session: zenoh.Session
) -> None:
    key = "stereonav/test/plan"

    def handler(req: PlanRequest, k: str) -> Plan:
        if req.target_node == 99:
            raise ServiceError(ErrorCode.NOT_FOUND, "no node 99")
        if req.target_node == 98:
            raise RuntimeError("boom")
        return Plan(start_node=req.start_node, target_node=req.target_node,
                    path_nodes=(req.start_node, req.target_node))

    server = QueryServer(session)
    server.add(key, PlanRequest, handler)
    stop = threading.Event()
    t = threading.Thread(target=server.serve, args=(stop,), daemon=True)
    t.start()
    try:
        with open_session(router.client_settings()) as client:
            for junk in GARBAGE:
                assert _bad_request(client, key, junk).code == ErrorCode.BAD_REQUEST
            with pytest.raises(ServiceError) as e:
                request(client, key, PlanRequest(start_node=0, target_node=99), Plan)
            assert (e.value.code, e.value.message) == (ErrorCode.NOT_FOUND, "no node 99")
            with pytest.raises(ServiceError) as e:
                request(client, key, PlanRequest(start_node=0, target_node=98), Plan)
            assert e.value.code == ErrorCode.HANDLER_ERROR and "boom" in e.value.message
            plan = request(client, key, PlanRequest(start_node=1, target_node=2), Plan)
            assert plan.path_nodes == (1, 2)
            with pytest.raises(ServiceError) as e:
                request(client, "stereonav/test/nobody", None, Plan, timeout_s=0.5)
            assert e.value.code == ErrorCode.TIMEOUT
    finally:
        stop.set()
        t.join(WAIT_S)
        server.close()
    assert server.counters.rejected[key] == len(GARBAGE)
    assert server.counters.received[key] == len(GARBAGE) + 3


def test_error_reply_sent_as_a_normal_reply_is_an_error_too(session: zenoh.Session) -> None:
    key = "stereonav/test/odd"
    q = session.declare_queryable(
        key, lambda query: query.reply(key, encode(ErrorReply(code="conflict", message="m")))
    )
    try:
        with pytest.raises(ServiceError) as e:
            request(session, key, None, Plan)
        assert e.value.code == "conflict"
    finally:
        q.undeclare()


# --- healthcheck ----------------------------------------------------------------------------


def test_healthcheck_sees_a_ready_service(router: Router, session: zenoh.Session) -> None:
    env = child_env(router)
    assert healthcheck.main(["planner", "--instance", "p-1", "--timeout-s", "0.5"], env) == 1
    token = declare_service_token(session, "planner", "p-1")
    try:
        assert healthcheck.main(["planner", "--instance", "p-1", "--timeout-s", "5"], env) == 0
        assert healthcheck.main(["planner", "--instance", "p-2", "--timeout-s", "0.5"], env) == 1
        assert healthcheck.main(["sensor", "--timeout-s", "0.5"], env) == 1
    finally:
        token.undeclare()
    assert healthcheck.main(["bad/name"], env) == 2
    # a robot's front end is named after its robot, as its sensor and base are
    token = declare_service_token(session, "frontend", "robot-2")
    try:
        robot2 = {**env, "STEREONAV_ROBOT_ID": "robot-2"}
        assert healthcheck.main(["frontend", "--timeout-s", "5"], robot2) == 0
        assert healthcheck.main(["frontend", "--timeout-s", "0.5"], env) == 1  # robot-1's
    finally:
        token.undeclare()


def test_healthcheck_without_a_router_fails() -> None:
    from shared.bus.session import free_tcp_port

    env = {"STEREONAV_ZENOH_MODE": "client",
           "STEREONAV_ZENOH_CONNECT": f"tcp/127.0.0.1:{free_tcp_port()}"}
    assert healthcheck.main(["planner", "--timeout-s", "0.5"], env) == 1



def test_forked_children_die_of_sigterm_as_by_default() -> None:
    """The planner's map build forks a pool after the stop handlers are installed."""
    script = (
        "import os, signal, threading, time\n"
        "from services.common import install_stop_handlers\n"
        "install_stop_handlers(threading.Event())\n"
        "r, w = os.pipe()\n"
        "pid = os.fork()\n"
        "if pid == 0:\n"
        "    os.write(w, b'up')\n"
        "    time.sleep(30)\n"
        "    os._exit(0)\n"
        "os.read(r, 2)\n"
        "os.kill(pid, signal.SIGTERM)\n"
        "_, status = os.waitpid(pid, 0)\n"
        "print(os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGTERM)\n"
    )
    proc = subprocess.run([PYTHON, "-c", script], cwd=REPO, capture_output=True, text=True,
                          env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"}, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "True"


def test_base_noise_and_the_crowded_profile_are_settings():
    s = ServiceSettings.from_env({"STEREONAV_BASE_NOISE": "white",
                                  "STEREONAV_PROFILE": "crowded"}, service="base")
    assert (s.base_noise, s.profile) == ("white", "crowded")
    assert ServiceSettings.from_env({}, service="base").base_noise == "biased"
    with pytest.raises(ConfigError, match="STEREONAV_BASE_NOISE"):
        ServiceSettings.from_env({"STEREONAV_BASE_NOISE": "pink"}, service="base")
