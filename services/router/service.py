"""The router process: settings (arguments over ``STEREONAV_ZENOH_*``), then serve until stopped.

  STEREONAV_ZENOH_LISTEN      the endpoint to listen on (default ``tcp/0.0.0.0:7447``)
  STEREONAV_ZENOH_CONNECT     comma-separated routers to link to (retried while away)
  STEREONAV_ZENOH_USERS_FILE  ``user:password`` lines: authentication and access control on
  STEREONAV_ZENOH_CONFIG      a Zenoh config file (JSON5) these settings go over
  STEREONAV_ZENOH_TLS_*       certificates of ``tls/`` endpoints, mutual TLS (``shared.bus.tls``)
  STEREONAV_ZENOH_TLS_LISTEN  a second endpoint, ``tls/``, for the routers of other hosts: the
                              link between hosts is TLS while this host's services stay on the
                              plain one
  STEREONAV_INSTANCE          instance id of its readiness token (default ``<hostname>-<pid>``)
  STEREONAV_LOG_LEVEL         as for every service
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from services.common import (
    EXIT_CONFIG,
    EXIT_FAILURE,
    LOG_FORMATS,
    LOG_LEVELS,
    configure_logging,
    declare_service_token,
    default_instance,
    install_stop_handlers,
)
from services.common.config import resolve, resolve_process_environ
from services.common.parent import stop_with_parent
from shared.bus import acl, keys
from shared.bus.session import (
    BusUnavailableError,
    ConfigError,
    load_config_file,
    start_router,
    tls_from_env,
    validate_endpoint,
)
from shared.bus.tls import TlsSettings

log = logging.getLogger(__name__)

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


@dataclass(frozen=True)
class RouterSettings:
    listen: str = DEFAULT_LISTEN
    connect: tuple[str, ...] = ()
    users_file: Path | None = None
    instance: str = "router"
    log_level: str = "INFO"
    log_format: str = "text"
    config_file: Path | None = None
    tls: TlsSettings | None = None
    tls_listen: str | None = None

    def __post_init__(self) -> None:
        validate_endpoint(self.listen, listen=True)
        if self.config_file is not None:
            load_config_file(self.config_file)
        if self.tls_listen is not None:
            validate_endpoint(self.tls_listen, listen=True)
            if not self.tls_listen.startswith("tls/"):
                raise ConfigError(f"tls listen endpoint {self.tls_listen!r}: expected tls/...")
            if self.tls is None or self.tls.cert is None:
                raise ConfigError(f"tls listen endpoint {self.tls_listen}: give the router its "
                                  "certificate (STEREONAV_ZENOH_TLS_ROOT_CA, _CERT and _KEY)")
        for e in self.connect:
            validate_endpoint(e)
        try:
            keys.validate_id(self.instance, "router instance")
        except keys.InvalidIdError as e:
            raise ConfigError(str(e)) from None
        if self.log_level not in LOG_LEVELS:
            raise ConfigError(f"log level {self.log_level!r}: expected one of {LOG_LEVELS}")
        if self.log_format not in LOG_FORMATS:
            raise ConfigError(f"log format {self.log_format!r}: expected one of {LOG_FORMATS}")

    @classmethod
    def from_args(cls, argv: Sequence[str] | None, environ: Mapping[str, str]) -> RouterSettings:
        p = argparse.ArgumentParser(prog="stereonav router", description=__doc__,
                                    formatter_class=argparse.RawDescriptionHelpFormatter)
        add_router_args(p)
        return cls.from_namespace(p.parse_args(argv), environ)

    @classmethod
    def from_namespace(cls, args: argparse.Namespace, environ: Mapping[str, str]
                       ) -> RouterSettings:
        """Arguments where given, else the environment, else the defaults."""

        def env(name: str) -> str:
            return environ.get(name, "").strip()

        connect = args.connect or [e.strip() for e in env("STEREONAV_ZENOH_CONNECT").split(",")
                                   if e.strip()]
        users = args.users_file or env("STEREONAV_ZENOH_USERS_FILE") or None
        tls_listen = args.tls_listen or env("STEREONAV_ZENOH_TLS_LISTEN") or None
        return cls(
            listen=args.listen or env("STEREONAV_ZENOH_LISTEN") or DEFAULT_LISTEN,
            connect=tuple(connect),
            users_file=Path(users) if users else None,
            instance=env("STEREONAV_INSTANCE") or default_instance("router"),
            log_level=(env("STEREONAV_LOG_LEVEL") or "INFO").upper(),
            log_format=env("STEREONAV_LOG_FORMAT") or "text",
            config_file=Path(env("STEREONAV_ZENOH_CONFIG")) if env("STEREONAV_ZENOH_CONFIG")
            else None,
            tls=tls_from_env(environ),
            tls_listen=tls_listen,
        )


def add_router_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", default=None, metavar="ENDPOINT",
                   help=f"endpoint to listen on (default {DEFAULT_LISTEN})")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="another router to link to (repeatable)")
    p.add_argument("--users-file", default=None, type=Path, metavar="PATH",
                   help="user:password lines: authenticate sessions and apply the per-role ACL")
    p.add_argument("--tls-listen", default=None, metavar="ENDPOINT",
                   help="also listen on this tls/ endpoint (other hosts' routers; the "
                   "certificates from STEREONAV_ZENOH_TLS_*)")


def run(settings: RouterSettings, stop_event: threading.Event) -> None:
    """Serve as a router until ``stop_event`` is set."""
    secure = settings.users_file is not None
    with start_router(settings.listen, connect=settings.connect,
                      users_file=settings.users_file,
                      access_control=acl.access_control() if secure else None,
                      config_file=settings.config_file, tls=settings.tls,
                      also_listen=(settings.tls_listen,) if settings.tls_listen else ()
                      ) as router:
        token = declare_service_token(router.session, "router", settings.instance)
        log.info("router on %s%s%s%s%s", settings.listen,
                 f" and {settings.tls_listen}" if settings.tls_listen else "",
                 f", linked to {', '.join(settings.connect)}" if settings.connect else "",
                 ", users and access control on" if secure else "",
                 ", mutual TLS" if settings.tls is not None and settings.tls.mutual else "")
        try:
            stop_event.wait()
        finally:
            token.undeclare()


def main(argv: Sequence[str] | None = None, environ: Mapping[str, str] | None = None) -> int:
    try:
        env = resolve_process_environ("router") if environ is None else resolve("router",
                                                                                environ)
        settings = RouterSettings.from_args(argv, env)
    except ConfigError as e:
        print(f"stereonav router: configuration error: {e}", file=sys.stderr)
        return EXIT_CONFIG
    return serve(settings, env)


def serve(settings: RouterSettings, environ: Mapping[str, str] | None = None) -> int:
    """Logging, signal handlers, ``run``; the exit status (0 after a clean stop). With
    ``environ``'s STEREONAV_PARENT_PID it stops when that process ends."""
    configure_logging("router", settings.log_level, settings.log_format, settings.instance)
    stop_event = threading.Event()
    install_stop_handlers(stop_event)
    if environ is not None:
        stop_with_parent(environ)
    try:
        run(settings, stop_event)
    except (BusUnavailableError, ConfigError) as e:
        log.error("router cannot run: %s", e)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        return EXIT_FAILURE
    log.info("router stopped")
    return 0
