"""``python -m services.gateway``: the REST gateway over the bus, until SIGTERM or Ctrl-C.

Settings (besides ``STEREONAV_ZENOH_*``, see :mod:`shared.bus.session`):

  STEREONAV_HTTP_HOST         address to listen on (default 127.0.0.1; compose sets 0.0.0.0)
  STEREONAV_HTTP_PORT         TCP port, 1-65535 (default 8000)
  STEREONAV_LOG_LEVEL         DEBUG | INFO | WARNING | ERROR | CRITICAL (default INFO)
  STEREONAV_LOG_FORMAT        text | json (default text)
  STEREONAV_INSTANCE          this gateway's instance id in its logs (default
                              ``<hostname>-<pid>``)
  STEREONAV_BUS_TIMEOUT_S     how long a request waits for the controller / planner (default 5)
  STEREONAV_SSE_HEARTBEAT_S   a comment on an idle event stream every so often (default 15)
  STEREONAV_EXPECTED_SERVICES instances /api/v1/system waits for, e.g. ``recognition=3,base=2``
                              (default one of each required service)
  STEREONAV_API_TOKEN, STEREONAV_VIEWER_TOKEN, STEREONAV_STATE_DIR: see
                              :mod:`services.gateway.auth`

uvicorn runs in this thread and handles SIGTERM and SIGINT itself (a graceful shutdown that
first ends the open event streams, see :mod:`services.gateway.server`); the Zenoh session is
closed after it returns. Exit status 2 for bad settings, 1 when the bus
cannot be reached or the port cannot be bound.
"""

from __future__ import annotations

import ipaddress
import logging
import math
import re
import signal
import sys
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field

from services.common import LOG_FORMATS, LOG_LEVELS, configure_logging, env_choice, env_id
from services.common.config import resolve, resolve_process_environ
from services.common.entry import EXIT_CONFIG, EXIT_FAILURE, EXIT_OK
from services.common.parent import stop_with_parent
from services.common.settings import default_instance
from services.gateway.auth import ApiTokens
from services.gateway.backend import OPTIONAL_SERVICES, REQUIRED_SERVICES
from services.gateway.console import HEARTBEAT_S, ConsoleSettings
from services.gateway.main import close_app, close_streams, create_app
from services.gateway.server import GatewayServer, server_config
from services.gateway.zenoh_backend import ZenohBackend
from shared.bus.session import BusSettings, BusUnavailableError, ConfigError, open_session

log = logging.getLogger("services.gateway")

_HOSTNAME_RE = re.compile(r"(?=.{1,253}$)[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
                          r"(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*")


@dataclass(frozen=True)
class GatewaySettings:
    host: str = "127.0.0.1"
    port: int = 8000
    bus: BusSettings = field(default_factory=BusSettings)
    log_level: str = "INFO"
    log_format: str = "text"
    instance: str = "gateway"
    bus_timeout_s: float = 5.0
    heartbeat_s: float = HEARTBEAT_S
    #: (service, instances) pairs /api/v1/system waits for beyond the default one each
    expected: tuple[tuple[str, int], ...] = ()

    def __post_init__(self) -> None:
        try:
            ipaddress.ip_address(self.host)
        except ValueError:
            if _HOSTNAME_RE.fullmatch(self.host) is None:
                raise ConfigError(
                    f"STEREONAV_HTTP_HOST={self.host!r}: expected an IP address or a host name"
                ) from None
        if isinstance(self.port, bool) or not isinstance(self.port, int) or not (
                1 <= self.port <= 65535):
            raise ConfigError(f"STEREONAV_HTTP_PORT={self.port!r}: expected 1-65535")
        if self.log_level not in LOG_LEVELS:
            raise ConfigError(f"log level {self.log_level!r}: expected one of {LOG_LEVELS}")
        if self.log_format not in LOG_FORMATS:
            raise ConfigError(f"log format {self.log_format!r}: expected one of {LOG_FORMATS}")
        if not 0 < self.bus_timeout_s <= 300:
            raise ConfigError(f"STEREONAV_BUS_TIMEOUT_S={self.bus_timeout_s}: expected 0-300 s")
        if not 0 < self.heartbeat_s <= 3600:
            raise ConfigError(f"STEREONAV_SSE_HEARTBEAT_S={self.heartbeat_s}: expected 0-3600 s")
        for name, n in self.expected:
            if name not in REQUIRED_SERVICES + OPTIONAL_SERVICES or not 1 <= n <= 10_000:
                raise ConfigError(f"STEREONAV_EXPECTED_SERVICES: {name}={n}: expected one of "
                                  f"{', '.join(REQUIRED_SERVICES + OPTIONAL_SERVICES)} = "
                                  f"1-10000")

    @classmethod
    def from_env(cls, environ: Mapping[str, str]) -> GatewaySettings:
        """Settings from the environment; raises ConfigError naming the bad variable."""
        port_raw = environ.get("STEREONAV_HTTP_PORT", "").strip() or "8000"
        if not port_raw.isascii() or not port_raw.isdigit():
            raise ConfigError(f"STEREONAV_HTTP_PORT={port_raw!r}: expected 1-65535")
        timeout_s = _seconds(environ, "STEREONAV_BUS_TIMEOUT_S", 5.0)
        heartbeat_s = _seconds(environ, "STEREONAV_SSE_HEARTBEAT_S", HEARTBEAT_S)
        return cls(
            host=environ.get("STEREONAV_HTTP_HOST", "").strip() or "127.0.0.1",
            port=int(port_raw),
            bus=BusSettings.from_env(environ),
            log_level=env_choice(environ, "STEREONAV_LOG_LEVEL", LOG_LEVELS, "INFO",
                                 upper=True),
            log_format=env_choice(environ, "STEREONAV_LOG_FORMAT", LOG_FORMATS, "text"),
            instance=env_id(environ, "STEREONAV_INSTANCE", default_instance("gateway")),
            bus_timeout_s=timeout_s,
            heartbeat_s=heartbeat_s,
            expected=_expected(environ.get("STEREONAV_EXPECTED_SERVICES", "")),
        )


def _seconds(environ: Mapping[str, str], name: str, default: float) -> float:
    raw = environ.get(name, "").strip()
    if not raw:
        return default
    try:
        value = float(raw)
    except ValueError:
        raise ConfigError(f"{name}={raw!r}: expected seconds") from None
    if not math.isfinite(value):
        raise ConfigError(f"{name}={raw!r}: expected seconds")
    return value


def _expected(raw: str) -> tuple[tuple[str, int], ...]:
    """``"recognition=3, base=2"`` -> (("recognition", 3), ("base", 2))."""
    pairs = []
    for item in filter(None, (p.strip() for p in raw.split(","))):
        name, sep, count = item.partition("=")
        if not sep or not count.strip().isascii() or not count.strip().isdigit():
            raise ConfigError(f"STEREONAV_EXPECTED_SERVICES={raw!r}: expected name=count, ...")
        pairs.append((name.strip(), int(count)))
    return tuple(pairs)


def _absorb_stop_signals() -> None:
    """uvicorn shuts down gracefully on SIGTERM / SIGINT, then re-raises the signal with the
    handler it found: make that a no-op, so that the session is closed and the exit is 0
    (Python's defaults would kill the process on SIGTERM or raise KeyboardInterrupt)."""
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda signum, frame: log.info(
                "%s: stopping", signal.Signals(signum).name))


def serve(settings: GatewaySettings, tokens: ApiTokens) -> bool:
    """Open the session, serve HTTP until uvicorn is told to stop; True after a clean stop."""
    with open_session(settings.bus) as session:
        backend = ZenohBackend(session, timeout_s=settings.bus_timeout_s)
        app = create_app(backend, tokens, expected=dict(settings.expected),
                         console=ConsoleSettings(heartbeat_s=settings.heartbeat_s))
        try:
            config = server_config(app, settings.host, settings.port,
                                   settings.log_level.lower(),
                                   own_log_format=settings.log_format == "text")
            server = GatewayServer(config, on_shutdown=lambda: close_streams(app))
            _absorb_stop_signals()
            log.info("gateway on http://%s:%d", settings.host, settings.port)
            server.run()  # returns on SIGTERM / SIGINT (uvicorn's own handlers)
            return server.started
        finally:
            close_app(app)
            backend.close()


def main(environ: Mapping[str, str] | None = None) -> int:
    try:
        env = resolve_process_environ("gateway") if environ is None else resolve("gateway",
                                                                                 environ)
        settings = GatewaySettings.from_env(env)
        configure_logging("gateway", settings.log_level, settings.log_format, settings.instance)
        tokens = ApiTokens.from_env(env)  # may make the token file: after logging is set up
    except ConfigError as e:
        print(f"stereonav gateway: configuration error: {e}", file=sys.stderr)
        return EXIT_CONFIG
    stop_with_parent(env)
    try:
        clean = serve(settings, tokens)
    except BusUnavailableError as e:
        log.error("gateway cannot run: %s", e)
        return EXIT_FAILURE
    if not clean:
        log.error("gateway did not start (is port %d free?)", settings.port)
        return EXIT_FAILURE
    log.info("gateway stopped")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
