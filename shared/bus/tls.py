"""TLS for the bus: the certificates a session or router presents and trusts on ``tls/`` links.

  STEREONAV_ZENOH_TLS_ROOT_CA  the CA certificate (PEM file) that peers' certificates must chain to
  STEREONAV_ZENOH_TLS_CERT     this process's certificate (PEM file), signed by that CA
  STEREONAV_ZENOH_TLS_KEY      its private key: a PEM file, or the PEM itself (a secrets-directory
                               file named STEREONAV_ZENOH_TLS_KEY holds it: the key stays out of
                               the environment and of ``docker inspect``)
  STEREONAV_ZENOH_TLS_MTLS     ``on``: mutual TLS, a listener refuses a link without a certificate
                               from that CA, and a connecting side presents its own (default off)

One certificate serves both ends of a process's links (a router listens and connects), so
``stereonav certs`` gives every certificate both the server and the client purpose. These map
onto Zenoh's ``transport/link/tls`` section (zenoh.io/docs/manual/tls).
"""

from __future__ import annotations

import base64
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ENV_PREFIX = "STEREONAV_ZENOH_TLS_"
_PEM_BEGIN = "-----BEGIN"
_ON = ("on", "true", "1", "yes")
_OFF = ("off", "false", "0", "no", "")


class TlsConfigError(ValueError):
    """TLS settings that cannot work; the message names the setting (never the key's text)."""


@dataclass(frozen=True)
class TlsSettings:
    """The certificate files of one process's ``tls/`` links."""

    root_ca: Path
    cert: Path | None = None
    key: str = ""
    """A PEM file's path, or the PEM text itself."""
    mutual: bool = False

    def __post_init__(self) -> None:
        _check_file(self.root_ca, "ROOT_CA")
        if (self.cert is None) != (not self.key):
            raise TlsConfigError(f"zenoh TLS: set both {ENV_PREFIX}CERT and {ENV_PREFIX}KEY, "
                                 "or neither")
        if self.mutual and self.cert is None:
            raise TlsConfigError(f"zenoh mutual TLS ({ENV_PREFIX}MTLS=on) needs this process's "
                                 f"certificate: set {ENV_PREFIX}CERT and {ENV_PREFIX}KEY")
        if self.cert is not None:
            _check_file(self.cert, "CERT")
        if self.key and not self.key_is_pem:
            _check_file(Path(self.key), "KEY")

    @property
    def key_is_pem(self) -> bool:
        return self.key.lstrip().startswith(_PEM_BEGIN)

    def __repr__(self) -> str:  # the key may be the PEM itself: never in a log line
        return (f"TlsSettings(root_ca={str(self.root_ca)!r}, cert={self.cert and str(self.cert)!r}"
                f", key={'<pem>' if self.key_is_pem else repr(self.key)}, mutual={self.mutual})")

    @classmethod
    def from_env(cls, environ: Mapping[str, str]) -> TlsSettings | None:
        """The ``STEREONAV_ZENOH_TLS_*`` settings; None when none of them is set."""

        def get(name: str) -> str:
            return environ.get(ENV_PREFIX + name, "").strip()

        mtls = get("MTLS").lower()
        if mtls not in _ON + _OFF:
            raise TlsConfigError(f"{ENV_PREFIX}MTLS={mtls!r}: expected on or off")
        root_ca, cert, key = get("ROOT_CA"), get("CERT"), get("KEY")
        if not (root_ca or cert or key or mtls in _ON):
            return None
        if not root_ca:
            raise TlsConfigError(f"zenoh TLS: set {ENV_PREFIX}ROOT_CA, the CA that the other "
                                 "end's certificate is checked against")
        return cls(root_ca=Path(root_ca), cert=Path(cert) if cert else None, key=key,
                   mutual=mtls in _ON)

    def config_entries(self) -> dict[str, Any]:
        """Zenoh config entries (``key: value``, keys as ``insert_json5`` takes them)."""
        tls = "transport/link/tls/"
        entries: dict[str, Any] = {tls + "root_ca_certificate": str(self.root_ca),
                                   tls + "enable_mtls": self.mutual}
        if self.cert is not None:
            for side in ("listen", "connect"):
                entries[f"{tls}{side}_certificate"] = str(self.cert)
                if self.key_is_pem:
                    # Zenoh takes key material inline only base64-encoded
                    entries[f"{tls}{side}_private_key_base64"] = base64.b64encode(
                        self.key.strip().encode() + b"\n").decode()
                else:
                    entries[f"{tls}{side}_private_key"] = self.key
        return entries


def _check_file(path: Path, name: str) -> None:
    if not path.is_file():
        raise TlsConfigError(f"{ENV_PREFIX}{name}={str(path)!r}: no such file")
