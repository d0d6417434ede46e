"""deploy/fleet/'s layout as `stereonav router` processes on loopback: the core router listens
on a plain endpoint for its own host and on a tls/ one for other hosts' routers; a worker
host's router links to it over mutual TLS. A sample crosses with our certificates; a worker
router with another CA's certificate links to nothing."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from services.router.service import RouterSettings
from shared.bus.session import BusSettings, ConfigError, free_tcp_port, open_session
from tests.bus.test_tls import pki

__all__ = ["pki"]  # the fixture: our CA's certificates and a stranger's

WAIT_S = 30.0  # a router process to start (imports) and its link to form, on a loaded machine


def _tls_env(pki: Path, cert_ca: str) -> dict[str, str]:
    return {"STEREONAV_ZENOH_TLS_ROOT_CA": str(pki / "ours" / "ca.pem"),
            "STEREONAV_ZENOH_TLS_CERT": str(pki / cert_ca / "router.pem"),
            "STEREONAV_ZENOH_TLS_KEY": str(pki / cert_ca / "router.key"),
            "STEREONAV_ZENOH_TLS_MTLS": "on"}


@contextmanager
def router(args: list[str], env: dict[str, str], log: Path) -> Iterator[None]:
    clean = {k: v for k, v in os.environ.items() if not k.startswith("STEREONAV_ZENOH_")}
    with log.open("w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "services.cli", "router", *args],
                                env={**clean, **env}, stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
    try:
        yield
    finally:
        proc.terminate()
        assert proc.wait(timeout=10) == 0, log.read_text()


def _client(port: int) -> BusSettings:
    return BusSettings(mode="client", connect=(f"tcp/127.0.0.1:{port}",),
                       connect_timeout_s=WAIT_S)


def _crosses(core_port: int, worker_port: int, wait_s: float) -> bool:
    got = threading.Event()
    with open_session(_client(core_port)) as core, open_session(_client(worker_port)) as worker, \
            worker.declare_subscriber("stereonav/test/fleet", lambda _s: got.set()):
        for _ in range(int(wait_s / 0.1)):
            core.put("stereonav/test/fleet", b"job")
            if got.wait(0.1):
                return True
    return False


@pytest.mark.parametrize(("worker_cert", "crosses"), [("ours", True), ("theirs", False)])
def test_worker_hosts_router_links_to_the_core_over_mutual_tls(pki, tmp_path, worker_cert,
                                                               crosses) -> None:
    core, core_tls, worker = free_tcp_port(), free_tcp_port(), free_tcp_port()
    with router(["--listen", f"tcp/127.0.0.1:{core}", "--tls-listen",
                 f"tls/127.0.0.1:{core_tls}"], _tls_env(pki, "ours"), tmp_path / "core.log"), \
            router(["--listen", f"tcp/127.0.0.1:{worker}", "--connect",
                    f"tls/127.0.0.1:{core_tls}"], _tls_env(pki, worker_cert),
                   tmp_path / "worker.log"):
        # refused: as long as a good link took to carry a sample, and then some
        assert _crosses(core, worker, WAIT_S if crosses else 5.0) is crosses


def test_a_tls_listen_endpoint_needs_tls_and_a_certificate(pki) -> None:
    env = _tls_env(pki, "ours")
    s = RouterSettings.from_args(["--tls-listen", "tls/0.0.0.0:7448"], env)
    assert s.tls_listen == "tls/0.0.0.0:7448" and s.tls is not None and s.tls.mutual
    with pytest.raises(ConfigError, match="expected tls/"):
        RouterSettings.from_args(["--tls-listen", "tcp/0.0.0.0:7448"], env)
    with pytest.raises(ConfigError, match="give the router its certificate"):
        RouterSettings.from_args(["--tls-listen", "tls/0.0.0.0:7448"], {})
