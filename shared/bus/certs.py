"""The bus's TLS certificates: a CA of its own, a router certificate and client certificates.

``make_certificates(out_dir, hosts, clients)`` writes, as PEM files (``stereonav certs``):

  ca.pem, ca.key                    the CA: every router and client trusts ca.pem
                                    (STEREONAV_ZENOH_TLS_ROOT_CA); keep ca.key offline
  router.pem, router.key            the routers' certificate, valid for ``hosts`` (names or IP
                                    addresses a router is reached at: checked on connect)
  client-<name>.pem, client-<name>.key   one per client: its proof under mutual TLS

Keys are ECDSA P-256 (what rustls, under Zenoh, accepts everywhere), written 0600, and a file
that exists already is never overwritten. Every leaf certificate carries both the server and
the client purpose: a router listens and connects with the same one.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

DEFAULT_HOSTS = ("localhost", "127.0.0.1")
DEFAULT_CLIENTS = ("services",)
_CA_DAYS = 3650


@dataclass(frozen=True)
class Issued:
    """One certificate and its key, as written."""

    name: str
    cert_path: Path
    key_path: Path


def make_certificates(out_dir: Path, hosts: tuple[str, ...] = DEFAULT_HOSTS,
                      clients: tuple[str, ...] = DEFAULT_CLIENTS, *, days: int = 365,
                      ca_name: str = "stereonav bus CA",
                      owner_uid: int | None = None) -> list[Issued]:
    """Write a new CA, a router certificate for ``hosts`` and one certificate per client into
    ``out_dir``; the CA first. Raises FileExistsError before writing anything if one exists,
    ValueError for an empty host list, a client name that is not a plain file name or a
    validity the CA's does not cover. ``owner_uid``: the router and client keys are chowned to
    it (the image's service user, 10001, reads them from a mount; the CA key stays yours)."""
    if not 1 <= days <= _CA_DAYS:
        raise ValueError(f"certs: {days} days: expected 1..{_CA_DAYS} (the CA's own validity)")
    if not hosts:
        raise ValueError("certs: the router certificate needs at least one host name or address")
    for name in clients:
        if not name or not name.replace("-", "").replace("_", "").isalnum():
            raise ValueError(f"certs: client name {name!r}: use letters, digits, - and _")
    names = ["ca", "router", *(f"client-{c}" for c in clients)]
    out_dir.mkdir(parents=True, exist_ok=True)
    taken = [p for n in names for p in (out_dir / f"{n}.pem", out_dir / f"{n}.key") if p.exists()]
    if taken:
        raise FileExistsError(f"certs: {', '.join(map(str, taken))} exist already "
                              "(choose another --out, or remove them)")
    now = datetime.datetime.now(datetime.UTC)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, ca_name)])
    ca_cert = (
        _builder(ca_subject, ca_subject, ca_key.public_key(), now, _CA_DAYS)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_key_usage(ca=True), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()),
                       critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    issued = [_write(out_dir, "ca", ca_cert, ca_key)]
    for name, sans in (("router", hosts), *((f"client-{c}", (c,)) for c in clients)):
        key = ec.generate_private_key(ec.SECP256R1())
        subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, sans[0] if name == "router"
                                                else name)])
        cert = (
            _builder(subject, ca_subject, key.public_key(), now, days)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(_key_usage(ca=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                  ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.SubjectAlternativeName([_general_name(h) for h in sans]),
                           critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256())
        )
        issued.append(_write(out_dir, name, cert, key))
        if owner_uid is not None:
            os.chown(issued[-1].key_path, owner_uid, -1)
    return issued


def _builder(subject: x509.Name, issuer: x509.Name, public_key: ec.EllipticCurvePublicKey,
             now: datetime.datetime, days: int) -> x509.CertificateBuilder:
    return (x509.CertificateBuilder().subject_name(subject).issuer_name(issuer)
            .public_key(public_key).serial_number(x509.random_serial_number())
            # a minute back: a peer whose clock runs a little behind still accepts it
            .not_valid_before(now - datetime.timedelta(minutes=1))
            .not_valid_after(now + datetime.timedelta(days=days)))


def _key_usage(*, ca: bool) -> x509.KeyUsage:
    return x509.KeyUsage(digital_signature=not ca, content_commitment=False,
                         key_encipherment=False, data_encipherment=False, key_agreement=False,
                         key_cert_sign=ca, crl_sign=ca, encipher_only=False,
                         decipher_only=False)


def _general_name(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def _write(out_dir: Path, name: str, cert: x509.Certificate,
           key: ec.EllipticCurvePrivateKey) -> Issued:
    cert_path, key_path = out_dir / f"{name}.pem", out_dir / f"{name}.key"
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    fd = os.open(key_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(key.private_bytes(serialization.Encoding.PEM,
                                  serialization.PrivateFormat.PKCS8,
                                  serialization.NoEncryption()))
    return Issued(name, cert_path, key_path)
