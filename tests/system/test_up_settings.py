"""`stereonav up` passes its own settings to its children: STEREONAV_* variables reach every
service but those that name one process, the bus wiring and the tokens; --log-level and
--log-format (their defaults from the same variables) reach the router too."""

from __future__ import annotations

import pytest

from services.cli.launcher import ROUTER, LocalSystem
from services.cli.main import _system_config, build_parser

TOKEN = "operator-token-for-tests-0123456789"


def test_up_passes_its_settings_to_its_children(monkeypatch: pytest.MonkeyPatch) -> None:
    for name, value in {"STEREONAV_SSE_HEARTBEAT_S": "7", "STEREONAV_BUS_TIMEOUT_S": "9",
                        "STEREONAV_INSTANCE": "mine", "STEREONAV_ROBOT_ID": "someone",
                        "STEREONAV_ZENOH_CONNECT": "tcp/10.9.9.9:7447",
                        "STEREONAV_ZENOH_MODE": "peer", "STEREONAV_API_TOKEN": TOKEN,
                        "STEREONAV_LOG_LEVEL": "debug", "STEREONAV_LOG_FORMAT": "json"}.items():
        monkeypatch.setenv(name, value)
    args = build_parser().parse_args(["up", "--workers", "2"])
    assert (args.log_level, args.log_format) == ("DEBUG", "json")
    system = LocalSystem(_system_config(args), n_nodes=8)
    children = {c.name: c.env for c in system.plan_children()}
    assert {"planner", "controller", "gateway", "recognition-1", ROUTER} <= set(children)
    for name, env in children.items():
        assert (env["STEREONAV_LOG_LEVEL"], env["STEREONAV_LOG_FORMAT"]) == ("DEBUG", "json")
        assert env.get("STEREONAV_INSTANCE") != "mine", name
        assert env.get("STEREONAV_ZENOH_CONNECT") != "tcp/10.9.9.9:7447", name
        assert env.get("STEREONAV_ZENOH_MODE") != "peer", name
        if name != ROUTER:  # the router is given its own few
            assert env["STEREONAV_SSE_HEARTBEAT_S"] == "7" and env["STEREONAV_BUS_TIMEOUT_S"] \
                == "9", name
        assert ("STEREONAV_API_TOKEN" in env) == (name == "gateway"), name
        assert env.get("STEREONAV_ROBOT_ID") in (None, "robot-1"), name
    assert children["gateway"]["STEREONAV_INSTANCE"] == "gateway"


def test_the_bus_tls_settings_reach_the_children_and_the_launchers_own_session(
        monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    """A system that joins a router on a tls/ endpoint needs the TLS settings in every session:
    the services' and the one `up` watches readiness with. A router's second (TLS) listener
    names one process and stays the launcher's."""
    from shared.bus.certs import make_certificates

    ca, _, client = make_certificates(tmp_path / "certs", hosts=("127.0.0.1",),
                                      clients=("fleet",))
    for name, value in {"STEREONAV_ZENOH_TLS_ROOT_CA": str(ca.cert_path),
                        "STEREONAV_ZENOH_TLS_CERT": str(client.cert_path),
                        "STEREONAV_ZENOH_TLS_KEY": str(client.key_path),
                        "STEREONAV_ZENOH_TLS_MTLS": "on",
                        "STEREONAV_ZENOH_TLS_LISTEN": "tls/0.0.0.0:7448"}.items():
        monkeypatch.setenv(name, value)
    args = build_parser().parse_args(["up", "--workers", "1"])
    system = LocalSystem(_system_config(args), n_nodes=8)
    children = {c.name: c.env for c in system.plan_children()}
    for name, env in children.items():
        if name != ROUTER:
            assert env["STEREONAV_ZENOH_TLS_ROOT_CA"] == str(ca.cert_path), name
            assert env["STEREONAV_ZENOH_TLS_MTLS"] == "on", name
        assert "STEREONAV_ZENOH_TLS_LISTEN" not in env, name
    tls = system.bus_settings().tls
    assert tls is not None and tls.root_ca == ca.cert_path and tls.mutual
