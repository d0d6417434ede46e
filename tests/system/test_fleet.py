"""A fleet across hosts, on loopback: linked routers, and the secure bus carrying a mission.

Two routers (`stereonav router` processes) linked into one bus: the system on router A with no
workers of its own, two workers (`stereonav workers`) on router B. A goal succeeds through the
link; with router B gone the controller reports the workers missing (/api/v1/system names only
recognition); router B back, the workers return and the next goal succeeds.

And `stereonav up --secure-bus`: every service authenticated with its role's user and held to
its role's key expressions by the router; a whole mission still succeeds, and a session
without credentials is refused.
"""

from __future__ import annotations

import signal
import subprocess
import sys

import httpx
import pytest

from services.cli.launcher import LocalSystem, SystemConfig
from shared.bus.session import BusSettings, BusUnavailableError, free_tcp_port, open_session
from tests.support.wait import wait_until
from tests.system.test_system import N_NODES, assert_succeeded, corridor_map, run_goal

__all__ = ["corridor_map"]  # the fixture, shared with the system tests

WAIT_S = 60.0
GOAL_TIMEOUT_S = 240.0  # one hop: seconds on an idle machine, minutes on a loaded one


def router(listen: str, *connect: str, log) -> subprocess.Popen:
    args = [sys.executable, "-m", "services.cli", "router", "--listen", listen]
    for e in connect:
        args += ["--connect", e]
    return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def wait_ready_state(http: httpx.Client, ready: bool, timeout_s: float = WAIT_S) -> dict:
    last: list = [None]

    def reached() -> dict | None:
        r = http.get("/api/v1/system")
        last[0] = (r.status_code, r.json())
        return last[0][1] if (r.status_code == 200) == ready else None

    return wait_until(reached, timeout_s, interval_s=0.25, message=lambda: f"/api/v1/system still {last[0]}")


def test_workers_behind_a_second_router_serve_the_controller(corridor_map, tmp_path):
    a = f"tcp/127.0.0.1:{free_tcp_port()}"
    b = f"tcp/127.0.0.1:{free_tcp_port()}"
    log = open(tmp_path / "routers.log", "ab")  # noqa: SIM115 - closed at the end
    routers = {"a": router(a, log=log), "b": router(b, a, log=log)}
    workers = LocalSystem(SystemConfig(workers=2, workers_only=True, zenoh_connect=b,
                                       log_dir=tmp_path / "workers"), n_nodes=0)
    system = LocalSystem(SystemConfig(workers=0, zenoh_connect=a, port=free_tcp_port(),
                                      map_path=str(corridor_map), start_nodes=[0],
                                      profile="none", log_dir=tmp_path / "system",
                                      state_dir=tmp_path / "state"), N_NODES)
    try:
        workers.start(ready_timeout_s=WAIT_S)
        assert [c.name for c in workers.children] == ["recognition-1", "recognition-2"]
        system.start(ready_timeout_s=120)  # the system view needs a worker: B's, through the link
        assert not any(c.name.startswith("recognition") for c in system.children)
        with httpx.Client(base_url=system.gateway_url, headers=system.auth_headers(),
                          timeout=10.0) as http:
            assert_succeeded(run_goal(http, 1, timeout_s=GOAL_TIMEOUT_S), 1)

            routers["b"].send_signal(signal.SIGKILL)  # the link and the workers' router gone
            routers["b"].wait(timeout=10)
            body = wait_ready_state(http, ready=False)
            assert body["missing"] == ["recognition"], body

            routers["b"] = router(b, a, log=log)  # back on the same endpoint: workers return
            wait_ready_state(http, ready=True)
            assert_succeeded(run_goal(http, 0, timeout_s=GOAL_TIMEOUT_S), 0)
        assert workers.dead_children() == []  # the workers rode out their router's absence
    finally:
        system.stop()
        workers.stop()
        for p in routers.values():
            stop(p)
        log.close()


def test_a_secure_bus_carries_a_mission(corridor_map, tmp_path):
    config = SystemConfig(workers=1, port=free_tcp_port(), secure_bus=True,
                          zenoh_listen=f"tcp/127.0.0.1:{free_tcp_port()}",
                          map_path=str(corridor_map), start_nodes=[0], profile="none",
                          log_dir=tmp_path, state_dir=tmp_path / "state")
    with LocalSystem(config, N_NODES) as system:
        assert set(system.credentials) >= {"planner", "base", "sensor", "recognition",
                                           "controller", "gateway", "observer"}
        router_child = system.child("router")
        assert "--users-file" in router_child.args and system.pid("router") is not None
        assert all(c.env["STEREONAV_ZENOH_USER"] in system.credentials
                   for c in system.children if c is not router_child)
        with pytest.raises(BusUnavailableError):  # no credentials: refused
            open_session(BusSettings(mode="client", connect=(config.zenoh_listen,),
                                     connect_timeout_s=1.0))
        with httpx.Client(base_url=system.gateway_url, headers=system.auth_headers(),
                          timeout=10.0) as http:
            assert_succeeded(run_goal(http, 1, timeout_s=GOAL_TIMEOUT_S), 1)
    # the passwords never reach a log
    assert all(pw not in (tmp_path / f"{c.name}.log").read_text()
               for c in system.children for pw in system.credentials.values())


def test_router_and_fleet_settings_refuse_bad_values(capsys):
    from services.router.service import RouterSettings, main

    assert main(["--listen", "nowhere"]) == 2
    assert "configuration error" in capsys.readouterr().err
    assert main(["--connect", "tcp/host"], environ={}) == 2
    s = RouterSettings.from_args(["--connect", "tcp/a:1", "--connect", "tcp/b:2"],
                                 {"STEREONAV_ZENOH_LISTEN": "tcp/127.0.0.1:7999"})
    assert (s.listen, s.connect, s.users_file) == ("tcp/127.0.0.1:7999", ("tcp/a:1", "tcp/b:2"),
                                                   None)
    with pytest.raises(ValueError, match="router to connect to"):
        LocalSystem(SystemConfig(workers=2, workers_only=True), n_nodes=0)
    with pytest.raises(ValueError, match="secure bus"):
        LocalSystem(SystemConfig(secure_bus=True, zenoh_connect="tcp/127.0.0.1:7447"), 4)


def test_up_plans_its_router_first_unless_it_joins_one(tmp_path):
    listen = f"tcp/127.0.0.1:{free_tcp_port()}"
    kids = LocalSystem(SystemConfig(zenoh_listen=listen, state_dir=tmp_path), 4).plan_children()
    router_child = kids[0]
    assert router_child.name == "router" and router_child.stop_last
    assert router_child.args[-3:] == ["services.router", "--listen", listen]
    assert "STEREONAV_ZENOH_CONNECT" not in router_child.env  # it would link to itself
    assert all(k.env["STEREONAV_ZENOH_CONNECT"] == listen for k in kids[1:])
    joined = LocalSystem(SystemConfig(zenoh_connect="tcp/10.0.0.1:7447", state_dir=tmp_path),
                         4).plan_children()
    assert "router" not in [k.name for k in joined]
    assert all(k.env["STEREONAV_ZENOH_CONNECT"] == "tcp/10.0.0.1:7447" for k in joined)
