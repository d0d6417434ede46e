"""TLS on the bus: two routers linked by mutual TLS on loopback carry a sample between clients
with certificates from their CA, and refuse a client without one or with one of another CA."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from shared.bus.certs import make_certificates
from shared.bus.session import (
    BusSettings,
    BusUnavailableError,
    ConfigError,
    Router,
    free_tcp_port,
    open_session,
    start_router,
)
from shared.bus.tls import TlsSettings

WAIT_S = 10.0
#: a refused client gives up after this; long enough for an accepted one on loopback
REFUSED_TIMEOUT_S = 2.0


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> Path:
    """Two CAs' worth of certificates: ``ours`` (the bus's) and ``theirs`` (a stranger's)."""
    root = tmp_path_factory.mktemp("pki")
    make_certificates(root / "ours", clients=("services",))
    make_certificates(root / "theirs", clients=("stranger",))
    return root


def _tls(pki: Path, cert: str | None, *, ca: str = "ours", mutual: bool = True) -> TlsSettings:
    """``cert``: "<ca>/<name>" of the certificate this process shows, or None."""
    return TlsSettings(root_ca=pki / ca / "ca.pem",
                       cert=pki / f"{cert}.pem" if cert else None,
                       key=str(pki / f"{cert}.key") if cert else "", mutual=mutual)


def _client(router: Router, tls: TlsSettings | None,
            timeout_s: float = WAIT_S) -> BusSettings:
    return BusSettings(mode="client", connect=(router.endpoint,), tls=tls,
                       connect_timeout_s=timeout_s)


@pytest.fixture(scope="module")
def linked(pki: Path) -> Iterator[tuple[Router, Router]]:
    """A core router and a second one linked to it, both over mutual TLS on loopback."""
    tls = _tls(pki, "ours/router")
    with start_router(f"tls/127.0.0.1:{free_tcp_port()}", tls=tls) as core, \
            start_router(f"tls/127.0.0.1:{free_tcp_port()}", connect=(core.endpoint,),
                         tls=tls) as second:
        yield core, second


def _delivered(publisher: zenoh.Session, subscriber: zenoh.Session, key: str,
               wait_s: float = WAIT_S) -> bytes | None:
    """Put on ``publisher`` until ``subscriber`` has the sample (routes take a moment to form
    across a link), within ``wait_s``; the payload, or None."""
    got: list[bytes] = []
    arrived = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        got.append(sample.payload.to_bytes())
        arrived.set()

    with subscriber.declare_subscriber(key, on_sample):
        for _ in range(int(wait_s / 0.1)):
            publisher.put(key, b"across the link")
            if arrived.wait(0.1):
                return got[0]
    return None


def test_a_sample_crosses_two_routers_linked_by_mutual_tls(pki, linked) -> None:
    core, second = linked
    ours = _tls(pki, "ours/client-services")
    with open_session(_client(core, ours)) as a, open_session(_client(second, ours)) as b:
        assert _delivered(a, b, "stereonav/test/tls") == b"across the link"


@pytest.mark.parametrize(
    ("who", "tls"),
    [
        ("without a certificate", lambda pki: _tls(pki, None, mutual=False)),
        ("with a certificate of another CA", lambda pki: _tls(pki, "theirs/client-stranger")),
    ],
)
def test_a_client_without_our_certificate_cannot_open(pki, linked, who, tls) -> None:
    core, _ = linked
    with pytest.raises(BusUnavailableError):
        open_session(_client(core, tls(pki), timeout_s=REFUSED_TIMEOUT_S)).close()


def test_the_same_client_without_a_certificate_is_let_in_without_mutual_tls(pki) -> None:
    """The control of the refusals above: what refuses them is mutual TLS, not the client's
    settings (it trusts the router's CA and reaches it)."""
    with start_router(f"tls/127.0.0.1:{free_tcp_port()}",
                      tls=_tls(pki, "ours/router", mutual=False)) as router, \
            open_session(_client(router, _tls(pki, None, mutual=False),
                                 timeout_s=REFUSED_TIMEOUT_S)) as s:
        assert s.info.zid() is not None


@pytest.mark.parametrize(("cert", "joins"), [("ours/router", True), ("theirs/router", False)])
def test_only_a_router_with_our_certificate_joins_the_link(pki, linked, cert, joins) -> None:
    """A third router links to the core over mutual TLS with ``cert`` (its own clients on plain
    TCP): with ours, a sample from the second router's side reaches its client; with another
    CA's, nothing crosses."""
    core, second = linked
    with start_router(connect=(core.endpoint,), tls=_tls(pki, cert)) as third, \
            open_session(_client(second, _tls(pki, "ours/client-services"))) as inside, \
            open_session(third.client_settings()) as outside:
        # refused: waited for as long as an accepted link takes on loopback, and more
        got = _delivered(inside, outside, "stereonav/test/third",
                         WAIT_S if joins else 3 * REFUSED_TIMEOUT_S)
        assert (got is not None) is joins


def test_tls_from_a_zenoh_config_file_alone(pki, tmp_path) -> None:
    """The router's and a client's certificates given by a JSON5 file (STEREONAV_ZENOH_CONFIG),
    not by the settings: the file is the base both are opened from."""

    def config(cert: str) -> Path:
        path = tmp_path / f"{cert.replace('/', '-')}.json5"
        path.write_text(json.dumps({"transport": {"link": {"tls": {
            "root_ca_certificate": str(pki / "ours" / "ca.pem"),
            "listen_certificate": str(pki / f"{cert}.pem"),
            "listen_private_key": str(pki / f"{cert}.key"),
            "connect_certificate": str(pki / f"{cert}.pem"),
            "connect_private_key": str(pki / f"{cert}.key"),
            "enable_mtls": True}}}}))
        return path

    with start_router(f"tls/127.0.0.1:{free_tcp_port()}",
                      config_file=config("ours/router")) as router:
        client = BusSettings(mode="client", connect=(router.endpoint,),
                             config_file=config("ours/client-services"))
        with open_session(client) as a, open_session(client) as b:
            assert _delivered(a, b, "stereonav/test/file") == b"across the link"
        with pytest.raises(BusUnavailableError):
            open_session(_client(router, _tls(pki, None, mutual=False),
                                 timeout_s=REFUSED_TIMEOUT_S)).close()


def test_the_key_may_be_the_pem_itself(pki) -> None:
    """A secrets-directory file holds the key's text, not a path: it is given to Zenoh inline."""
    pem = (pki / "ours" / "client-services.key").read_text()
    tls = TlsSettings(root_ca=pki / "ours" / "ca.pem", cert=pki / "ours" / "client-services.pem",
                      key=pem, mutual=True)
    assert "BEGIN" not in repr(tls)
    with start_router(f"tls/127.0.0.1:{free_tcp_port()}", tls=_tls(pki, "ours/router")) as r, \
            open_session(_client(r, tls)) as a, open_session(_client(r, tls)) as b:
        assert _delivered(a, b, "stereonav/test/pem") == b"across the link"


def test_tls_settings_from_the_environment(pki) -> None:
    ours = pki / "ours"
    env = {"STEREONAV_ZENOH_MODE": "client", "STEREONAV_ZENOH_CONNECT": "tls/127.0.0.1:7447",
           "STEREONAV_ZENOH_TLS_ROOT_CA": str(ours / "ca.pem"),
           "STEREONAV_ZENOH_TLS_CERT": str(ours / "client-services.pem"),
           "STEREONAV_ZENOH_TLS_KEY": str(ours / "client-services.key"),
           "STEREONAV_ZENOH_TLS_MTLS": "on"}
    s = BusSettings.from_env(env)
    assert s.tls == TlsSettings(root_ca=ours / "ca.pem", cert=ours / "client-services.pem",
                                key=str(ours / "client-services.key"), mutual=True)
    tls = json.loads(s.to_config().get_json("transport/link/tls"))
    assert tls["root_ca_certificate"] == str(ours / "ca.pem")
    assert tls["connect_certificate"] == str(ours / "client-services.pem")
    assert tls["enable_mtls"] is True
    assert BusSettings.from_env({}).tls is None


@pytest.mark.parametrize(
    ("env", "match"),
    [
        ({"STEREONAV_ZENOH_TLS_CERT": "x.pem"}, "set STEREONAV_ZENOH_TLS_ROOT_CA"),
        ({"STEREONAV_ZENOH_TLS_ROOT_CA": "/nonexistent/ca.pem"}, "ROOT_CA=.*no such file"),
        ({"STEREONAV_ZENOH_TLS_ROOT_CA": "{ca}", "STEREONAV_ZENOH_TLS_MTLS": "on"},
         "mutual TLS .* needs this process's certificate"),
        ({"STEREONAV_ZENOH_TLS_ROOT_CA": "{ca}", "STEREONAV_ZENOH_TLS_CERT": "{cert}"},
         "both STEREONAV_ZENOH_TLS_CERT and STEREONAV_ZENOH_TLS_KEY"),
        ({"STEREONAV_ZENOH_TLS_ROOT_CA": "{ca}", "STEREONAV_ZENOH_TLS_CERT": "{cert}",
          "STEREONAV_ZENOH_TLS_KEY": "/nonexistent/key"}, "KEY=.*no such file"),
        ({"STEREONAV_ZENOH_TLS_MTLS": "perhaps"}, "expected on or off"),
    ],
)
def test_tls_settings_that_cannot_work_are_refused(pki, env, match) -> None:
    values = {k: v.format(ca=pki / "ours" / "ca.pem", cert=pki / "ours" / "router.pem")
              for k, v in env.items()}
    with pytest.raises(ConfigError, match=match):
        BusSettings.from_env(values)


def test_the_key_from_the_secrets_directory_opens_a_session(pki, tmp_path) -> None:
    """STEREONAV_SECRETS_DIR/STEREONAV_ZENOH_TLS_KEY holds the key's PEM (as a docker secret
    would); the resolved settings open a mutual-TLS session with it."""
    from services.common.config import resolve

    ours = pki / "ours"
    secrets = tmp_path / "secrets"
    secrets.mkdir()
    (secrets / "STEREONAV_ZENOH_TLS_KEY").write_text((ours / "client-services.key").read_text())
    with start_router(f"tls/127.0.0.1:{free_tcp_port()}", tls=_tls(pki, "ours/router")) as r:
        env = resolve("controller", {
            "STEREONAV_SECRETS_DIR": str(secrets), "STEREONAV_ZENOH_MODE": "client",
            "STEREONAV_ZENOH_CONNECT": r.endpoint,
            "STEREONAV_ZENOH_TLS_ROOT_CA": str(ours / "ca.pem"),
            "STEREONAV_ZENOH_TLS_CERT": str(ours / "client-services.pem"),
            "STEREONAV_ZENOH_TLS_MTLS": "on"})
        settings = BusSettings.from_env(env)
        assert settings.tls is not None and settings.tls.key_is_pem
        with open_session(settings) as a, open_session(settings) as b:
            assert _delivered(a, b, "stereonav/test/secret") == b"across the link"
