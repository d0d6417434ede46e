"""Health that tells the truth under scale: with one of three recognition workers dead the
gateway stays ready, the system view names the dead worker, and each worker's own container
probe answers for that worker alone."""

from __future__ import annotations

import threading
import time
from contextlib import ExitStack

import zenoh
from fastapi.testclient import TestClient

from services.common import declare_service_token, healthcheck
from services.common.settings import instance_host
from services.gateway.auth import ApiTokens
from services.gateway.main import close_app, create_app
from services.gateway.zenoh_backend import ZenohBackend
from services.recognition.service import run as run_recognition
from shared.bus.session import Router
from tests.support.service_harness import WAIT_S, child_env, running, settings_for

TOKEN = "operator-token-for-tests-0123456789"
WORKERS = ("w-1", "w-2", "w-3")


def _probe(env: dict[str, str], *args: str) -> int:
    return healthcheck.main(["recognition", "--timeout-s", "2", *args], env)


def _until(pred, timeout_s: float = WAIT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, "condition not met in time"
        threading.Event().wait(0.05)


def test_one_dead_worker_of_three(router: Router, session: zenoh.Session) -> None:
    env = child_env(router)
    controller = declare_service_token(session, "controller", "controller-1")
    # stand-ins for the rest of the system: only the workers are under test
    others = [declare_service_token(session, name, instance) for name, instance in
              (("planner", "planner-1"), ("sensor", "robot-1"), ("base", "robot-1"))]
    backend = ZenohBackend(session)
    app = create_app(backend, ApiTokens(TOKEN), expected={"recognition": 3})
    try:
        with ExitStack() as stack, TestClient(
                app, headers={"Authorization": f"Bearer {TOKEN}"}) as client:
            workers = {w: stack.enter_context(running(session, run_recognition, settings_for(
                router, "recognition", instance=w))) for w in WORKERS}
            _until(lambda: backend.readiness()["recognition"] == 3)
            assert client.get("/ready").status_code == 200
            assert [_probe(env, "--instance", w) for w in WORKERS] == [0, 0, 0]

            workers["w-2"].stop()
            _until(lambda: backend.readiness()["recognition"] == 2)

            ready = client.get("/ready")
            assert ready.status_code == 200 and ready.json() == {"ready": True, "controller": 1}
            system = client.get("/api/v1/system")
            assert system.status_code == 503
            body = system.json()
            assert body["missing"] == ["recognition"] and body["services"]["recognition"] == 2
            assert body["gone"] == {"recognition": ["w-2"]}
            assert "recognition (2 of 3)" in body["detail"]
            # each container's probe: its own instance, from the same variable as the service
            assert [_probe({**env, "STEREONAV_INSTANCE": w}) for w in WORKERS] == [0, 1, 0]
            # the probe of this host (no instance named) sees none of w-1..3: not ours
            assert _probe(env) == 1
            ours = declare_service_token(session, "recognition",
                                         f"{instance_host('recognition')}-424242")
            try:
                assert _probe(env) == 0
            finally:
                ours.undeclare()
            # the gateway's readiness is about the controller, not the workers
            controller.undeclare()
            _until(lambda: backend.readiness()["controller"] == 0)
            r = client.get("/ready")
            assert r.status_code == 503 and r.json()["ready"] is False
            assert "no controller" in r.json()["detail"]
            assert client.get("/health").status_code == 200
    finally:
        for token in others:
            token.undeclare()
        close_app(app)
        backend.close()
