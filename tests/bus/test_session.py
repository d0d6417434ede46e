"""Bus settings from the environment, sessions and the embedded router (loopback only)."""

from __future__ import annotations

import socket
import threading

import pytest
import zenoh

from shared.bus.session import (
    BusSettings,
    BusUnavailableError,
    ConfigError,
    free_tcp_port,
    open_session,
    start_router,
)

WAIT_S = 10.0


def test_from_env_defaults_to_an_isolated_peer() -> None:
    s = BusSettings.from_env({})
    assert s == BusSettings(mode="peer", connect=(), listen=(), multicast_scouting=False)


def test_from_env_reads_every_variable() -> None:
    s = BusSettings.from_env(
        {
            "STEREONAV_ZENOH_MODE": " Client ",
            "STEREONAV_ZENOH_CONNECT": "tcp/zenoh:7447, tcp/[::1]:7448,,",
            "STEREONAV_ZENOH_MULTICAST": "on",
            "STEREONAV_ZENOH_CONNECT_TIMEOUT_S": "2.5",
            "UNRELATED": "x",
        }
    )
    assert s.mode == "client"
    assert s.connect == ("tcp/zenoh:7447", "tcp/[::1]:7448")
    assert s.multicast_scouting is True and s.connect_timeout_s == 2.5
    peer = BusSettings.from_env(
        {"STEREONAV_ZENOH_LISTEN": "tcp/0.0.0.0:7447", "STEREONAV_ZENOH_MULTICAST": "off"}
    )
    assert peer.listen == ("tcp/0.0.0.0:7447",) and not peer.multicast_scouting


@pytest.mark.parametrize(
    ("env", "match"),
    [
        ({"STEREONAV_ZENOH_MODE": "router"}, "mode 'router'"),
        ({"STEREONAV_ZENOH_MODE": "client"}, "STEREONAV_ZENOH_CONNECT"),
        ({"STEREONAV_ZENOH_CONNECT": "127.0.0.1:7447"}, "<protocol>/<address>"),
        ({"STEREONAV_ZENOH_CONNECT": "http/127.0.0.1:7447"}, "protocol one of"),
        ({"STEREONAV_ZENOH_CONNECT": "tcp/127.0.0.1"}, "host:port"),
        ({"STEREONAV_ZENOH_CONNECT": "tcp/127.0.0.1:0"}, "port 0 out of range"),
        ({"STEREONAV_ZENOH_CONNECT": "tcp/127.0.0.1:70000"}, "out of range"),
        ({"STEREONAV_ZENOH_LISTEN": "tcp/bad host:1"}, "host:port"),
        ({"STEREONAV_ZENOH_MULTICAST": "maybe"}, "expected on or off"),
        ({"STEREONAV_ZENOH_CONNECT_TIMEOUT_S": "soon"}, "expected seconds"),
        ({"STEREONAV_ZENOH_CONNECT_TIMEOUT_S": "-1"}, "0..3600"),
        (
            {
                "STEREONAV_ZENOH_MODE": "client",
                "STEREONAV_ZENOH_CONNECT": "tcp/r:7447",
                "STEREONAV_ZENOH_LISTEN": "tcp/127.0.0.1:7448",
            },
            "cannot listen",
        ),
    ],
)
def test_from_env_rejects_bad_settings(env: dict[str, str], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        BusSettings.from_env(env)


def test_listen_may_ask_for_any_port() -> None:
    assert BusSettings(listen=("tcp/127.0.0.1:0",)).listen == ("tcp/127.0.0.1:0",)


def test_config_carries_the_settings() -> None:
    conf = BusSettings(
        mode="client", connect=("tcp/127.0.0.1:7447",), connect_timeout_s=3
    ).to_config()
    assert conf.get_json("mode") == '"client"'
    assert conf.get_json("connect/endpoints") == '["tcp/127.0.0.1:7447"]'
    assert conf.get_json("scouting/multicast/enabled") == "false"
    assert conf.get_json("connect/timeout_ms") == "3000"


def test_clients_of_an_embedded_router_talk() -> None:
    with (
        start_router() as router,
        open_session(router.client_settings()) as a,
        open_session(BusSettings(mode="peer", connect=(router.endpoint,))) as b,
    ):
        assert router.endpoint.startswith("tcp/127.0.0.1:")
        got: list[bytes] = []
        arrived = threading.Event()

        def on_sample(sample: zenoh.Sample) -> None:
            got.append(sample.payload.to_bytes())
            arrived.set()

        def on_query(query: zenoh.Query) -> None:
            with query:
                query.reply(query.key_expr, query.payload.to_bytes()[::-1])

        seen = threading.Event()
        with (
            a.declare_subscriber("test/topic", on_sample),
            a.declare_queryable("test/q", on_query),
            b.liveliness().declare_subscriber("test/ready", lambda s: seen.set(), history=True),
            a.liveliness().declare_token("test/ready"),
        ):
            # a's declarations travel to the router in order: once b sees the token, they
            # are routable
            assert seen.wait(WAIT_S)
            replies = list(b.get("test/q", payload=b"abc", timeout=WAIT_S))
            assert [r.ok.payload.to_bytes() for r in replies] == [b"cba"]
            b.put("test/topic", b"hello")
            assert arrived.wait(WAIT_S)
            assert got == [b"hello"]


def test_client_without_a_router_fails_clearly() -> None:
    port = free_tcp_port()
    settings = BusSettings(mode="client", connect=(f"tcp/127.0.0.1:{port}",), connect_timeout_s=0.0)
    with pytest.raises(BusUnavailableError, match=f"tcp/127.0.0.1:{port}"):
        open_session(settings)


def test_router_on_a_taken_port_fails_clearly() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
        with pytest.raises(BusUnavailableError, match="cannot start a zenoh router"):
            start_router(endpoint)


def test_free_tcp_port_is_bindable() -> None:
    port = free_tcp_port()
    assert 0 < port < 65536
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))
