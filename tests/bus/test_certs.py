"""The bus's certificates (``shared.bus.certs``): a CA that signs a router certificate for the
given hosts and one certificate per client, each fit for both ends of a TLS link."""

from __future__ import annotations

import ipaddress
import os
import stat
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.x509.oid import ExtendedKeyUsageOID

from shared.bus.certs import make_certificates


def _cert(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def test_a_ca_signs_the_router_and_every_client(tmp_path: Path) -> None:
    issued = make_certificates(tmp_path, hosts=("core.example", "10.0.0.7"),
                               clients=("services", "workers"))
    assert [i.name for i in issued] == ["ca", "router", "client-services", "client-workers"]
    ca = _cert(tmp_path / "ca.pem")
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for item in issued[1:]:
        cert = _cert(item.cert_path)
        cert.verify_directly_issued_by(ca)  # raises if ca.key did not sign it
        assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        purposes = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(purposes)
    sans = _cert(tmp_path / "router.pem").extensions.get_extension_for_class(
        x509.SubjectAlternativeName).value
    assert sans.get_values_for_type(x509.DNSName) == ["core.example"]
    assert sans.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("10.0.0.7")]


def test_another_run_makes_another_ca(tmp_path: Path) -> None:
    make_certificates(tmp_path / "a")
    make_certificates(tmp_path / "b")
    with pytest.raises(InvalidSignature):
        _cert(tmp_path / "b" / "router.pem").verify_directly_issued_by(
            _cert(tmp_path / "a" / "ca.pem"))


def test_keys_are_private_and_nothing_is_overwritten(tmp_path: Path) -> None:
    issued = make_certificates(tmp_path)
    for item in issued:
        assert stat.S_IMODE(item.key_path.stat().st_mode) == 0o600
    before = (tmp_path / "ca.key").read_bytes()
    with pytest.raises(FileExistsError, match="ca.pem"):
        make_certificates(tmp_path)
    assert (tmp_path / "ca.key").read_bytes() == before


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"hosts": ()}, "at least one host"),
        ({"clients": ("../evil",)}, "client name"),
        ({"days": 0}, "expected 1..3650"),
    ],
)
def test_bad_requests_are_refused_before_anything_is_written(tmp_path: Path, kwargs,
                                                             match) -> None:
    with pytest.raises(ValueError, match=match):
        make_certificates(tmp_path / "out", **kwargs)
    assert not (tmp_path / "out").exists()


def test_the_leaf_keys_go_to_the_owner_given_and_the_ca_key_stays(tmp_path: Path) -> None:
    uid = os.getuid()
    other = 10001 if uid == 0 else uid  # only root may give a file away
    issued = make_certificates(tmp_path, owner_uid=other)
    owners = {i.name: i.key_path.stat().st_uid for i in issued}
    assert owners.pop("ca") == uid
    assert set(owners.values()) == {other}
