"""Opening Zenoh sessions: the one function every service and test uses (STYLE §2).

``BusSettings.from_env`` reads

  STEREONAV_ZENOH_MODE               ``peer`` (default) or ``client``
  STEREONAV_ZENOH_CONNECT            comma-separated endpoints, e.g. ``tcp/zenoh:7447``
  STEREONAV_ZENOH_LISTEN             comma-separated endpoints to listen on
  STEREONAV_ZENOH_MULTICAST          ``on`` / ``off`` (default ``off``): multicast scouting
  STEREONAV_ZENOH_CONNECT_TIMEOUT_S  how long a client waits for its router (default 10)
  STEREONAV_ZENOH_USER               user name for a router that authenticates (both or neither)
  STEREONAV_ZENOH_PASSWORD           its password (``shared.bus.acl``: the roles and their keys)
  STEREONAV_ZENOH_CONFIG             a Zenoh config file (JSON5): the base these settings go over
  STEREONAV_ZENOH_TLS_*              certificates for ``tls/`` endpoints (``shared.bus.tls``)

and ``open_session(settings)`` returns a ``zenoh.Session`` to use in a ``with`` block (a process
that exits with an open session holding callbacks can hang). ``start_router`` runs a Zenoh
router in this process (the router service's, and the tests'); tests use loopback endpoints
only and keep multicast scouting off. A router given a users file refuses sessions without a
matching user and password, and applies the access control ``shared.bus.acl`` derives.

Over a config file the settings apply where they say something: the mode, multicast scouting
and the connect timeout always (their defaults included: scouting stays off unless asked for),
endpoints, credentials and TLS only where set. A file that does not parse, or names a key Zenoh
does not know, is a ConfigError naming the file.
"""

from __future__ import annotations

import json
import logging
import re
import socket
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from shared.bus.tls import TlsConfigError, TlsSettings

log = logging.getLogger(__name__)

MODES = ("peer", "client")
_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")
_HOST_PORT_RE = re.compile(
    r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?):(\d{1,5})"
)
_ENV_PREFIX = "STEREONAV_ZENOH_"
# a user name is a line's first field in the router's users file ("user:password")
_USER_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
_PASSWORD_MAX = 256


class ConfigError(ValueError):
    """Bus settings that cannot work; the message names the setting and what is wrong."""


class BusUnavailableError(RuntimeError):
    """A session could not be opened (e.g. no router answered in time)."""


def validate_endpoint(endpoint: str, *, listen: bool = False) -> str:
    """Return ``endpoint`` (``proto/host:port``) if well formed, else raise ConfigError."""
    proto, sep, address = endpoint.partition("/")
    if not sep or proto not in _PROTOCOLS or not address:
        raise ConfigError(
            f"endpoint {endpoint!r}: expected <protocol>/<address> with protocol one of "
            f"{', '.join(_PROTOCOLS)} (e.g. tcp/127.0.0.1:7447)"
        )
    if proto == "unixsock-stream":
        return endpoint
    m = _HOST_PORT_RE.fullmatch(address)
    if m is None:
        raise ConfigError(f"endpoint {endpoint!r}: expected host:port after {proto}/")
    port = int(m.group(2))
    if not (0 if listen else 1) <= port <= 65535:
        raise ConfigError(f"endpoint {endpoint!r}: port {port} out of range")
    return endpoint


@dataclass(frozen=True)
class BusSettings:
    """How a service joins the Zenoh network."""

    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    connect_timeout_s: float = 10.0
    """Client mode: how long opening waits for a router before failing (0: fail at once)."""
    user: str = ""
    """User name for a router with user/password authentication ("": none)."""
    password: str = field(default="", repr=False)
    config_file: Path | None = None
    """A Zenoh config file (JSON5) these settings are applied over (None: Zenoh's defaults)."""
    tls: TlsSettings | None = None
    """Certificates for ``tls/`` endpoints (None: none given)."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"zenoh mode {self.mode!r}: expected one of {', '.join(MODES)}")
        object.__setattr__(self, "connect", tuple(self.connect))
        object.__setattr__(self, "listen", tuple(self.listen))
        for e in self.connect:
            validate_endpoint(e)
        for e in self.listen:
            validate_endpoint(e, listen=True)
        if self.config_file is not None:
            load_config_file(self.config_file)
        if self.mode == "client" and not self.connect and self.config_file is None:
            raise ConfigError(
                "zenoh client mode needs at least one router endpoint: set "
                f"{_ENV_PREFIX}CONNECT (e.g. tcp/127.0.0.1:7447)"
            )
        if self.mode == "client" and self.listen:
            raise ConfigError("zenoh client mode cannot listen: unset the listen endpoints")
        if not 0 <= self.connect_timeout_s <= 3600:
            raise ConfigError(f"connect timeout {self.connect_timeout_s} s: expected 0..3600")
        _validate_credentials(self.user, self.password)

    @classmethod
    def from_env(cls, environ: Mapping[str, str]) -> BusSettings:
        """Settings from ``STEREONAV_ZENOH_*`` variables (see the module docstring)."""

        def get(name: str) -> str:
            return environ.get(_ENV_PREFIX + name, "").strip()

        def endpoints(name: str) -> tuple[str, ...]:
            return tuple(e.strip() for e in get(name).split(",") if e.strip())

        multicast = get("MULTICAST").lower() or "off"
        if multicast not in ("on", "off", "true", "false", "1", "0", "yes", "no"):
            raise ConfigError(f"{_ENV_PREFIX}MULTICAST={multicast!r}: expected on or off")
        timeout = get("CONNECT_TIMEOUT_S") or "10"
        try:
            timeout_s = float(timeout)
        except ValueError:
            raise ConfigError(
                f"{_ENV_PREFIX}CONNECT_TIMEOUT_S={timeout!r}: expected seconds"
            ) from None
        try:
            return cls(
                mode=get("MODE").lower() or "peer",
                connect=endpoints("CONNECT"),
                listen=endpoints("LISTEN"),
                multicast_scouting=multicast in ("on", "true", "1", "yes"),
                connect_timeout_s=timeout_s,
                user=get("USER"),
                password=environ.get(_ENV_PREFIX + "PASSWORD", ""),
                config_file=Path(get("CONFIG")) if get("CONFIG") else None,
                tls=tls_from_env(environ),
            )
        except ConfigError as e:
            raise ConfigError(f"{e} (from {_ENV_PREFIX}* environment variables)") from None

    def to_config(self) -> zenoh.Config:
        entries: dict[str, Any] = {
            "mode": self.mode,
            "scouting/multicast/enabled": self.multicast_scouting,
            "connect/timeout_ms": round(self.connect_timeout_s * 1000),
        }
        if self.connect or self.config_file is None:
            entries["connect/endpoints"] = list(self.connect)
        if self.listen or self.config_file is None:
            entries["listen/endpoints"] = list(self.listen)
        if self.user:
            entries["transport/auth/usrpwd/user"] = self.user
            entries["transport/auth/usrpwd/password"] = self.password
        if self.tls is not None:
            entries.update(self.tls.config_entries())
        return _config(entries, self.config_file)


def _validate_credentials(user: str, password: str) -> None:
    """Both or neither; shapes a users file can hold. The message never shows the password."""
    if bool(user) != bool(password):
        raise ConfigError(
            f"zenoh credentials: set both {_ENV_PREFIX}USER and {_ENV_PREFIX}PASSWORD, or neither"
        )
    if user and _USER_RE.fullmatch(user) is None:
        raise ConfigError(
            f"zenoh user {user!r}: use 1-64 characters of A-Z a-z 0-9 _ . - "
            "(not starting with '.' or '-')"
        )
    if len(password) > _PASSWORD_MAX or any(c in password for c in "\r\n\0"):
        raise ConfigError(
            f"zenoh password for {user!r}: at most {_PASSWORD_MAX} characters, on one line"
        )


def tls_from_env(environ: Mapping[str, str]) -> TlsSettings | None:
    """``TlsSettings.from_env`` with its errors as this module's ConfigError."""
    try:
        return TlsSettings.from_env(environ)
    except TlsConfigError as e:
        raise ConfigError(str(e)) from None


def load_config_file(path: Path) -> zenoh.Config:
    """A Zenoh config file (JSON5, Zenoh's schema); ConfigError naming it if Zenoh refuses it."""
    if not Path(path).is_file():
        raise ConfigError(f"{_ENV_PREFIX}CONFIG={str(path)!r}: no such file")
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as e:
        raise ConfigError(f"{_ENV_PREFIX}CONFIG={str(path)!r}: not a Zenoh config: "
                          f"{_zenoh_reason(e)}") from None


_SERDE_MESSAGE_RE = re.compile(
    r'msg: "(?P<msg>(?:[^"\\]|\\.)*)", location: Some\(Location \{ line: (?P<line>\d+), '
    r"column: (?P<column>\d+)")


def _zenoh_reason(e: zenoh.ZError) -> str:
    """Zenoh's reason without its Rust debug wrapping and source location: what the user can
    act on (the unknown field and the keys it expected, or the parse error, and where)."""
    text = str(e).split(" at /", 1)[0]
    m = _SERDE_MESSAGE_RE.search(text)
    if m is None:
        return text
    return f"{m['msg']} (line {m['line']}, column {m['column']})"


def _config(entries: dict[str, Any], base: Path | None = None) -> zenoh.Config:
    conf = zenoh.Config() if base is None else load_config_file(base)
    for key, value in entries.items():
        try:
            conf.insert_json5(key, json.dumps(value))
        except zenoh.ZError as e:
            where = f" over {base}" if base is not None else ""
            raise ConfigError(f"zenoh config {key}{where}: {_zenoh_reason(e)}") from None
    return conf


def open_session(settings: BusSettings) -> zenoh.Session:
    """Open a Zenoh session; use it as ``with open_session(settings) as session:``."""
    try:
        return zenoh.open(settings.to_config())
    except zenoh.ZError as e:
        raise BusUnavailableError(
            f"cannot open a zenoh {settings.mode} session "
            f"(connect={list(settings.connect)}, listen={list(settings.listen)}): {e}"
        ) from None


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free on ``host`` a moment ago (another process may take it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


class Router:
    """An embedded Zenoh router (a ``router``-mode session) listening on ``endpoint``."""

    def __init__(self, session: zenoh.Session, endpoint: str) -> None:
        self.session = session
        self.endpoint = endpoint

    def client_settings(self, **overrides: Any) -> BusSettings:
        """Settings for a client session of this router (add ``user``/``password`` if secure)."""
        return BusSettings(mode="client", connect=(self.endpoint,), **overrides)

    def close(self) -> None:
        self.session.close()

    def __enter__(self) -> Router:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_router(
    endpoint: str | None = None,
    *,
    host: str = "127.0.0.1",
    attempts: int = 5,
    connect: tuple[str, ...] = (),
    users_file: Path | None = None,
    access_control: Mapping[str, Any] | None = None,
    config_file: Path | None = None,
    tls: TlsSettings | None = None,
    also_listen: tuple[str, ...] = (),
) -> Router:
    """Run a Zenoh router in this process, on ``endpoint`` or else a free TCP port of ``host``.

    Multicast scouting is off. With no endpoint given, a port taken between choosing it and
    binding it is retried on another port. ``connect``: other routers to link to (one bus
    across hosts; the link is retried while they are away). ``users_file``: ``user:password``
    lines; every session must then authenticate as one of them. ``access_control``: Zenoh's
    ``access_control`` section (``shared.bus.acl.access_control()``). ``config_file``: a Zenoh
    config these settings go over. ``tls``: the certificates of ``tls/`` endpoints (with
    ``mutual``, a link or session without a certificate from its CA is refused).
    ``also_listen``: more endpoints to listen on (a ``tls/`` one for other hosts' routers
    beside a plain one for this host's services); ``Router.endpoint`` is the first.
    """
    if endpoint is not None:
        validate_endpoint(endpoint, listen=True)
    for e in (*connect, *also_listen):
        validate_endpoint(e, listen=e in also_listen)
    security: dict[str, Any] = {}
    if users_file is not None:
        if not Path(users_file).is_file():
            raise ConfigError(f"zenoh users file {users_file}: no such file")
        security["transport/auth/usrpwd/dictionary_file"] = str(users_file)
    if access_control is not None:
        security["access_control"] = dict(access_control)
    if tls is not None:
        security.update(tls.config_entries())
    last: Exception | None = None
    for _ in range(1 if endpoint is not None else attempts):
        listen = endpoint or f"tcp/{host}:{free_tcp_port(host)}"
        conf = _config(
            {
                "mode": "router",
                "listen/endpoints": [listen, *also_listen],
                **({"connect/endpoints": list(connect)} if connect or config_file is None
                   else {}),
                "scouting/multicast/enabled": False,
                "scouting/delay": 0,  # nothing to scout: do not wait 0.5 s at open
                **security,
            },
            config_file,
        )
        try:
            session = zenoh.open(conf)
        except zenoh.ZError as e:
            last = e
            log.debug("router could not listen on %s: %s", listen, e)
            continue
        log.info("embedded zenoh router listening on %s", listen)
        return Router(session, listen)
    raise BusUnavailableError(f"cannot start a zenoh router: {last}")
