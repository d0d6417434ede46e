"""`stereonav certs`: writes the bus's certificates; refuses to overwrite them (exit 2)."""

from __future__ import annotations

from pathlib import Path

from services.cli.main import main


def test_certs_writes_a_ca_router_and_clients_then_refuses_to_overwrite(tmp_path: Path,
                                                                         capsys) -> None:
    out = tmp_path / "certs"
    assert main(["certs", "--out", str(out), "--hosts", "core", "127.0.0.1",
                 "--clients", "services", "workers"]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(
        f"{n}.{ext}" for n in ("ca", "router", "client-services", "client-workers")
        for ext in ("pem", "key"))
    assert "STEREONAV_ZENOH_TLS_ROOT_CA" in capsys.readouterr().out
    assert main(["certs", "--out", str(out)]) == 2
    assert "exist already" in capsys.readouterr().err


def test_certs_with_a_bad_client_name_exits_2(tmp_path: Path, capsys) -> None:
    assert main(["certs", "--out", str(tmp_path), "--clients", "a/b"]) == 2
    assert "client name" in capsys.readouterr().err
