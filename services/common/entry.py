"""The entry point of a service process: settings, logging, signal handlers, ``run``, exit
status; and the readiness token a service declares once it serves."""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
from collections.abc import Callable, Mapping
from typing import Any, NoReturn

import zenoh
from pythonjsonlogger.json import JsonFormatter

from services.common.config import resolve, resolve_process_environ
from services.common.parent import stop_with_parent
from services.common.settings import ServiceSettings
from shared.bus import keys
from shared.bus.session import BusUnavailableError, ConfigError

log = logging.getLogger(__name__)

# One exit-status convention for the `stereonav` command and every service process:
EXIT_OK = 0  #: done, or stopped cleanly (SIGTERM / Ctrl-C once)
EXIT_FAILURE = 1  #: a failure while running: cannot start (bus, map, state file) or crashed
EXIT_CONFIG = 2  #: a usage or configuration error: bad arguments or settings (as argparse's)
EXIT_INTERRUPTED = 130  #: the command line only: interrupted by Ctrl-C (128 + SIGINT)


class StartupError(RuntimeError):
    """A service cannot start (e.g. its map file does not parse); the message says why."""



RunFn = Callable[[ServiceSettings, threading.Event], None]


def configure_logging(service: str, level: str, log_format: str = "text",
                      instance: str | None = None) -> None:
    """Logging on stderr, once at start-up: ``text`` lines for a person, or ``json`` (one
    object a line: time, level, logger, message, service, instance; a traceback as
    ``exc_info``) for a log collector."""
    handler = logging.StreamHandler(sys.stderr)
    if log_format == "json":
        handler.setFormatter(JsonFormatter(
            "%(levelname)s %(name)s %(message)s", timestamp="time",
            rename_fields={"levelname": "level", "name": "logger"},
            static_fields={"service": service, "instance": instance or service}))
    else:
        handler.setFormatter(logging.Formatter(
            f"%(asctime)s {service} %(levelname)s %(name)s: %(message)s"))
    logging.basicConfig(level=level, handlers=[handler])


def install_stop_handlers(stop_event: threading.Event) -> None:
    """SIGTERM and SIGINT set ``stop_event`` (docker stops with SIGTERM: same as Ctrl-C).

    A second signal raises KeyboardInterrupt, for a service stuck before it looks at the event.
    A forked child (the map build's worker pool) that inherits the handlers dies of the signal
    as it would by default, so ``Pool.terminate`` still ends it.
    """
    owner = os.getpid()

    def on_signal(signum: int, frame: Any) -> None:
        if os.getpid() != owner:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        if stop_event.is_set():
            raise KeyboardInterrupt
        log.info("%s received: stopping", signal.Signals(signum).name)
        stop_event.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)


def main_entry(
    service_name: str, run: RunFn, environ: Mapping[str, str] | None = None
) -> NoReturn:
    """Settings from the environment, logging, signal handlers, ``run``; then exit.

    Exit status: 0 after a clean stop, 2 for bad configuration (one line on stderr), 1 when
    the service could not start or failed.
    """
    try:
        env = (resolve_process_environ(service_name) if environ is None
               else resolve(service_name, environ))
        settings = ServiceSettings.from_env(env, service=service_name)
    except ConfigError as e:
        print(f"stereonav {service_name}: configuration error: {e}", file=sys.stderr)
        sys.exit(EXIT_CONFIG)
    configure_logging(service_name, settings.log_level, settings.log_format, settings.instance)
    stop_event = threading.Event()
    install_stop_handlers(stop_event)
    stop_with_parent(env)
    code = EXIT_OK
    try:
        run(settings, stop_event)
    except (StartupError, BusUnavailableError) as e:
        log.error("%s cannot run: %s", service_name, e)
        code = EXIT_FAILURE
    except KeyboardInterrupt:
        log.warning("%s interrupted", service_name)
        code = EXIT_FAILURE
    except Exception:
        log.exception("%s failed", service_name)
        code = EXIT_FAILURE
    else:
        log.info("%s stopped", service_name)
    logging.shutdown()
    sys.exit(code)


# --- readiness ------------------------------------------------------------------------------


def declare_service_token(session: zenoh.Session, name: str, instance: str) -> Any:
    """Declare the liveliness token ``keys.service_alive(name, instance)``: "ready to serve".

    Declare it last, once every queryable is up. It goes away with the session (or
    ``token.undeclare()``).
    """
    token = session.liveliness().declare_token(keys.service_alive(name, instance))
    log.info("%s/%s is ready", name, instance)
    return token

