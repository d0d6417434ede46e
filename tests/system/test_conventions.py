"""The ecosystem's conventions, as a user meets them: ``stereonav --version``, one exit-status
convention for the command line and the services (0 ok, 1 failure while running, 2 usage or
configuration), and JSON logs with service and instance ids on every line."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

import httpx
import pytest

from services.cli.main import main
from shared.bus.session import Router, free_tcp_port
from tests.support.service_harness import REPO, child_env, run_service, service_process

TOKEN = "operator-token-for-tests-0123456789"


def test_version_is_the_packages(capsys) -> None:
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out == f"stereonav {metadata.version('stereonav')}\n"


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "services.cli.main", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=60)


def test_exit_status_convention(router: Router) -> None:
    # 2: usage and configuration errors, from the command line and from the services alike
    assert _cli("up", "--workers", "many").returncode == 2  # argparse's own
    refused = _cli("workers", "--count", "0", "--zenoh-connect", router.endpoint)
    assert refused.returncode == 2 and "configuration error" in refused.stderr
    bad = run_service("recognition", child_env(router, STEREONAV_LOG_FORMAT="yaml"))
    assert bad.returncode == 2 and "STEREONAV_LOG_FORMAT" in bad.stderr
    # 1: a failure while running (here: the router cannot listen where it is told)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        failed = _cli("router", "--listen", f"tcp/127.0.0.1:{port}")
    assert failed.returncode == 1, failed.stderr
    assert "Traceback" not in failed.stderr


def _json_lines(text: str) -> list[dict]:
    lines = [line for line in text.splitlines() if line.strip()]
    assert lines
    return [json.loads(line) for line in lines]  # every line, or this fails


def _wait_health(base: str, proc: subprocess.Popen[str]) -> None:
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        assert proc.poll() is None
        try:
            if httpx.get(f"{base}/health", timeout=1.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.1)
    raise AssertionError("the gateway did not serve")


def test_json_logs_name_the_service_and_instance_on_every_line(router: Router,
                                                               tmp_path: Path) -> None:
    port = free_tcp_port()
    env = child_env(router, STEREONAV_LOG_FORMAT="json", STEREONAV_INSTANCE="gw-7",
                    STEREONAV_HTTP_PORT=str(port), STEREONAV_API_TOKEN=TOKEN)
    log = tmp_path / "gateway.log"
    with log.open("w") as err, service_process("gateway", env, stderr=err) as proc:
        _wait_health(f"http://127.0.0.1:{port}", proc)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0
    records = _json_lines(log.read_text())
    assert {(r["service"], r["instance"]) for r in records} == {("gateway", "gw-7")}
    assert all({"time", "level", "logger", "message"} <= set(r) for r in records)
    messages = [r["message"] for r in records]
    assert any("Uvicorn running" in m for m in messages)  # uvicorn's own lines too
    assert "gateway stopped" in messages

    worker = child_env(router, STEREONAV_LOG_FORMAT="json", STEREONAV_INSTANCE="w-json")
    with service_process("recognition", worker, stderr=subprocess.PIPE) as proc:
        assert proc.stderr is not None
        first = json.loads(proc.stderr.readline())  # "... is ready" once it serves
        proc.send_signal(signal.SIGTERM)
        _, rest = proc.communicate(timeout=30)
    records = [first, *_json_lines(rest)]
    assert {(r["service"], r["instance"]) for r in records} == {("recognition", "w-json")}
    assert any(r["message"] == "recognition stopped" for r in records)
