"""``python -m services.ros2`` as its own process: the domain from its environment, its ROS 2
node on the bus, a clean stop on SIGTERM, and a clear refusal of a bad domain."""

from __future__ import annotations

import signal
import subprocess
import threading

from shared.bus import keys
from shared.bus.session import open_session, start_router
from tests.services.ros2.messages import parse_token
from tests.support.service_harness import WAIT_S, child_env, run_service, service_process


def test_the_bridge_process_joins_its_domain_and_stops_on_sigterm() -> None:
    with start_router() as router, open_session(router.client_settings()) as session:
        env = child_env(router, STEREONAV_ROS_DOMAIN="17", STEREONAV_INSTANCE="ros2-sub")
        with service_process("ros2", env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
                             ) as proc:
            ready = threading.Event()
            sub = session.liveliness().declare_subscriber(
                keys.service_alive("ros2", "ros2-sub"), lambda s: ready.set(), history=True)
            assert ready.wait(WAIT_S), "the ros2 bridge process did not become ready"
            sub.undeclare()
            tokens = [parse_token(str(r.ok.key_expr)) for r in
                      session.liveliness().get("@ros2_lv/**", timeout=5.0) if r.ok is not None]
            assert [(t.domain_id, t.kind, t.node_name) for t in tokens] == [
                (17, "NN", "stereonav_bridge")]
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        assert "SIGTERM received" in err and "ros2 stopped" in err


def test_a_bad_domain_is_a_configuration_error() -> None:
    with start_router() as router:
        done = run_service("ros2", child_env(router, STEREONAV_ROS_DOMAIN="500"))
    assert done.returncode == 2, done.stderr
    assert "STEREONAV_ROS_DOMAIN='500'" in done.stderr and "0..232" in done.stderr
