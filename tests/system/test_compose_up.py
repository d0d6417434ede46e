"""`docker compose up` for real (`make compose-test`, run by .ci/run after `make test`).

The deployment of docker-compose.yml on a real Docker engine, started the way a user starts it
(`deploy/compose.sh up`, what `make compose-up` runs: image built offline when missing, the API
token kept in the state volume, every container healthy): a goal over REST succeeds; a
recognition worker that crashes (its process SIGKILLed) is brought back by the restart policy
and the next goal succeeds; `--scale recognition=3` while idle gives 3 workers on the bus; a
restarted controller loses no goal. Then everything is removed, volumes too.

Its traffic stays on this machine: the gateway is published on 127.0.0.1 only and the bus is
the project's own bridge network. The map is a 4-node stretch of the default world's corridor
(profile `none`), mounted into the planner, and every goal is one hop (0 -> 1 -> 0 ...), so
the goals take seconds on an idle machine. With no engine (no
dockerd, or not root to start it) every test here skips, saying why. Deselected from the
default suite by its `compose` marker.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import shlex
import signal
import subprocess
from pathlib import Path

import httpx
import pytest

from shared.bus.session import free_tcp_port
from shared.sim.mapbuild import save_built
from tests.support.service_harness import corridor_stretch
from tests.support.wait import wait_goal_final, wait_until

pytestmark = [pytest.mark.compose, pytest.mark.timeout(600)]

ROOT = Path(__file__).resolve().parents[2]
ROBOT = "robot-1"
N_NODES = 4
GOAL_TIMEOUT_S = 240.0
HEALTHY_TIMEOUT_S = 240.0


@pytest.fixture(scope="module")
def engine() -> None:
    out = subprocess.run(["bash", "deploy/engine.sh"], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    if out.returncode != 0:
        pytest.skip(f"no Docker engine on this machine, compose test NOT run: "
                    f"{out.stderr.strip()}")


@pytest.fixture(scope="module")
def deployment(engine, world0, tmp_path_factory):
    """The stack up with 2 workers; yields (env, gateway URL, token); down -v afterwards."""
    tmp = tmp_path_factory.mktemp("compose")
    save_built(corridor_stretch(world0, N_NODES, 2.4), tmp / "corridor.snmap")
    (tmp / "corridor.snmap").chmod(0o644)  # the services run as an unprivileged user
    override = tmp / "compose.test.yml"
    override.write_text(json.dumps({  # YAML is a superset of JSON
        "version": "3.8",
        "services": {"planner": {"volumes": [f"{tmp / 'corridor.snmap'}:/maps/corridor.snmap:ro"]}},
    }))
    port = free_tcp_port()
    env = {**os.environ,
           "COMPOSE_PROJECT_NAME": f"stereonav-test-{secrets.token_hex(3)}",
           "STEREONAV_GATEWAY_ADDR": "127.0.0.1", "STEREONAV_GATEWAY_PORT": str(port),
           "STEREONAV_PROFILE": "none", "STEREONAV_MAP_PATH": "/maps/corridor.snmap",
           "STEREONAV_COMPOSE_FILES": f"-f {override}",
           "STEREONAV_COMPOSE_WAIT_S": str(int(HEALTHY_TIMEOUT_S))}
    env.pop("STEREONAV_API_TOKEN", None)  # the one compose.sh keeps in the state volume
    try:
        up = subprocess.run(["bash", "deploy/compose.sh", "up", "2"], cwd=ROOT, env=env,
                            capture_output=True, text=True, timeout=540)
        assert up.returncode == 0, f"{up.stdout}\n{up.stderr}\n{logs(env)}"
        print(up.stdout)
        token = re.search(r"^API token: (\S+)$", up.stdout, re.M)
        assert token, up.stdout
        yield env, f"http://127.0.0.1:{port}", token.group(1)
    finally:
        subprocess.run(["bash", "deploy/compose.sh", "down", "-v"], cwd=ROOT, env=env,
                       capture_output=True, timeout=120)


def compose(env, *args: str, timeout: float = 120) -> str:
    files = subprocess.run(["bash", "deploy/compose.sh", "files"], cwd=ROOT, env=env,
                           capture_output=True, text=True, check=True).stdout.split()
    out = subprocess.run(["docker-compose", *files, *args], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, f"docker-compose {shlex.join(args)}: {out.stderr}"
    return out.stdout


def logs(env) -> str:
    try:
        return compose(env, "logs", "--no-color", "--tail", "25")
    except (AssertionError, subprocess.SubprocessError) as e:
        return f"(no logs: {e})"


def inspect(container: str, fmt: str) -> str:
    return subprocess.run(["docker", "inspect", "-f", fmt, container], capture_output=True,
                          text=True, check=True).stdout.strip()


def wait_healthy(env) -> None:
    out = subprocess.run(["bash", "deploy/compose.sh", "wait"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=HEALTHY_TIMEOUT_S + 30)
    assert out.returncode == 0, f"{out.stderr}\n{logs(env)}"


@pytest.fixture
def http(deployment):
    _, url, token = deployment
    with httpx.Client(base_url=url, timeout=10.0,
                      headers={"Authorization": f"Bearer {token}"}) as client:
        yield client


def wait_ready(http, timeout_s: float = 60.0) -> dict:
    last = [""]

    def ready() -> dict | None:
        try:
            r = http.get("/api/v1/system")
            if r.status_code == 200:
                return r.json()
            last[0] = r.text
        except httpx.HTTPError as e:
            last[0] = str(e)
        return None

    return wait_until(ready, timeout_s, interval_s=0.5, message=lambda: f"/api/v1/system: {last[0]}")


def run_goal(http, target: int, env=None) -> dict:
    r = http.post("/api/v1/goals", json={"robot_id": ROBOT, "target_node": target})
    assert r.status_code == 202, r.text
    goal_id = r.json()["goal_id"]
    goal = wait_goal_final(lambda: http.get(f"/api/v1/goals/{goal_id}").json(), GOAL_TIMEOUT_S,
                           interval_s=0.5, context=lambda: logs(env) if env else "")
    assert goal["state"] == "succeeded", f"{goal}\n{logs(env) if env else ''}"
    assert goal["path"][-1] == target
    return goal


def workers_on_the_bus(env) -> int:
    """Recognition workers' liveliness tokens, counted from inside the gateway's container."""
    script = ("import zenoh, os\n"
              "from shared.bus import keys\n"
              "from shared.bus.session import BusSettings, open_session\n"
              "with open_session(BusSettings.from_env(os.environ)) as s:\n"
              "    print(sum(1 for r in s.liveliness().get(keys.RECOGNITION_ALIVE_ALL,"
              " timeout=3.0) if r.ok))\n")
    return int(compose(env, "exec", "-T", "gateway", "python", "-c", script).split()[-1])


def wait_workers(env, n: int, timeout_s: float = 30.0) -> None:
    seen = [0]

    def counted() -> bool:  # each count waits 3 s for the tokens
        seen[0] = workers_on_the_bus(env)
        return seen[0] == n

    wait_until(counted, timeout_s, interval_s=0.0,
               message=lambda: f"{seen[0]} workers on the bus, not {n}")


def ready_count(body: dict, service: str) -> int | None:
    """The instances /api/v1/system reports for ``service``, when it reports counts (not just bools)."""
    value = body.get("services", {}).get(service)
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def test_a_goal_over_rest_succeeds(deployment, http) -> None:
    env, _, _ = deployment
    wait_ready(http)
    wait_workers(env, 2)
    run_goal(http, 1, env)


def test_a_crashed_worker_is_restarted_and_the_next_goal_succeeds(deployment, http) -> None:
    # A crash, as the engine sees one: the container's process dies of SIGKILL. (`docker kill`
    # would not do: Docker 20.10 counts it as a manual stop and applies no restart policy.)
    env, _, _ = deployment
    victim = compose(env, "ps", "-q", "recognition").split()[0]
    restarts = int(inspect(victim, "{{.RestartCount}}"))
    os.kill(int(inspect(victim, "{{.State.Pid}}")), signal.SIGKILL)
    wait_until(lambda: int(inspect(victim, "{{.RestartCount}}")) != restarts, 60,
               interval_s=0.5, message="the restart policy did not restart the worker")
    wait_healthy(env)
    run_goal(http, 0, env)
    wait_workers(env, 2)


def test_scaling_to_three_workers_while_idle(deployment, http) -> None:
    env, _, _ = deployment
    compose(env, "up", "-d", "--no-recreate", "--scale", "recognition=3", "recognition",
            timeout=300)
    wait_healthy(env)
    assert len(compose(env, "ps", "-q", "recognition").split()) == 3
    wait_workers(env, 3)
    body = wait_ready(http)
    if ready_count(body, "recognition") is not None:  # the system view with counts per service (#7)
        assert ready_count(body, "recognition") == 3, body
    run_goal(http, 1, env)


def test_a_restarted_controller_loses_no_goal(deployment, http) -> None:
    env, _, _ = deployment
    before = {g["goal_id"]: g["state"] for g in http.get("/api/v1/goals").json()["data"]}
    assert len(before) >= 3  # the goals of the tests above
    compose(env, "restart", "controller", timeout=120)
    wait_healthy(env)
    wait_ready(http)
    run_goal(http, 0, env)  # a restarted controller serves goals
    after = {g["goal_id"]: g["state"] for g in http.get("/api/v1/goals").json()["data"]}
    assert {k: after.get(k) for k in before} == before


def test_docker_stop_ends_the_gateway_cleanly_with_an_event_stream_open(deployment, http) -> None:
    """`docker stop` (SIGTERM, then SIGKILL after its grace) with a console's event stream
    open: the stream gets its final `shutdown` event and the gateway exits 0 on the SIGTERM
    (a container the grace ran out on reports 137, SIGKILL's status). Last in the module:
    the gateway is started again for the teardown."""
    import threading

    env, _, _ = deployment
    container = compose(env, "ps", "-q", "gateway").split()[0]
    lines: list[str] = []
    opened = threading.Event()

    def listen() -> None:
        try:
            with http.stream("GET", "/api/v1/events", timeout=httpx.Timeout(10.0, read=None)) as r:
                opened.set()
                for line in r.iter_lines():
                    lines.append(line)
        except httpx.HTTPError as e:  # the connection cut instead of closed: recorded
            lines.append(f"<error {e}>")
        lines.append("<end>")

    reader = threading.Thread(target=listen, daemon=True)
    reader.start()
    assert opened.wait(30.0), "the event stream did not open"
    compose(env, "stop", "-t", "10", "gateway", timeout=60)
    reader.join(15.0)
    try:
        assert int(inspect(container, "{{.State.ExitCode}}")) == 0, logs(env)
        assert "event: shutdown" in lines and lines[-1] == "<end>", lines[-5:]
    finally:
        compose(env, "start", "gateway", timeout=120)
        wait_healthy(env)
