"""A Zenoh config file (STEREONAV_ZENOH_CONFIG) as the base of sessions and routers, with the
STEREONAV_ZENOH_* settings over it; a file Zenoh refuses is a clear configuration error."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from services.router.service import main as router_main
from shared.bus.session import BusSettings, ConfigError, load_config_file, start_router

BASE = """{
  // JSON5: comments and trailing commas are Zenoh's format
  id: "5eed",
  mode: "client",
  connect: { endpoints: ["tcp/127.0.0.1:17447"], },
  scouting: { multicast: { enabled: true } },
  queries_default_timeout: 1234,
}
"""


@pytest.fixture
def base(tmp_path: Path) -> Path:
    path = tmp_path / "zenoh.json5"
    path.write_text(BASE)
    return path


def _get(conf, key: str):
    return json.loads(conf.get_json(key))


def test_the_file_is_the_base_and_the_settings_go_over_it(base: Path) -> None:
    conf = BusSettings.from_env({"STEREONAV_ZENOH_CONFIG": str(base),
                                 "STEREONAV_ZENOH_MODE": "client"}).to_config()
    assert _get(conf, "id") == "5eed" and _get(conf, "queries_default_timeout") == 1234
    # no endpoints in the settings: the file's stand; client mode needs none of its own
    assert _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:17447"]
    # scouting is a setting with a default (off): it is applied over the file's
    assert _get(conf, "scouting/multicast/enabled") is False
    over = BusSettings.from_env({"STEREONAV_ZENOH_CONFIG": str(base),
                                 "STEREONAV_ZENOH_MODE": "client",
                                 "STEREONAV_ZENOH_CONNECT": "tcp/127.0.0.1:27447"}).to_config()
    assert _get(over, "connect/endpoints") == ["tcp/127.0.0.1:27447"]
    assert _get(over, "id") == "5eed"


def test_without_a_file_client_mode_still_needs_an_endpoint() -> None:
    with pytest.raises(ConfigError, match="STEREONAV_ZENOH_CONNECT"):
        BusSettings.from_env({"STEREONAV_ZENOH_MODE": "client"})


def test_a_router_opens_over_the_file(base: Path) -> None:
    with start_router(config_file=base) as router:
        assert router.session.info.zid() is not None
        # the router's own settings went over the file's mode and endpoints
        assert router.endpoint.startswith("tcp/127.0.0.1:")
        assert not router.endpoint.endswith(":17447")


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('{ mode: "client", ', "not a Zenoh config"),
        ('{ mode: "client", bogus: 1 }', r"unknown field `bogus`.* \(line 1, column \d+\)$"),
        ('{ transport: { link: { tls: { root_ca_certificat: "ca.pem" } } } }',
         "unknown field `root_ca_certificat`"),
    ],
)
def test_a_file_zenoh_refuses_is_a_configuration_error(tmp_path: Path, text, match) -> None:
    path = tmp_path / "bad.json5"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_config_file(path)
    assert "STEREONAV_ZENOH_CONFIG" in str(info.value) and str(path) in str(info.value)
    assert ".cargo" not in str(info.value)  # Zenoh's source location is no use to a user
    with pytest.raises(ConfigError, match="STEREONAV_ZENOH_CONFIG"):  # found at settings time
        BusSettings.from_env({"STEREONAV_ZENOH_CONFIG": str(path)})


def test_a_missing_file_is_a_configuration_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_config_file(tmp_path / "absent.json5")


def test_the_router_exits_2_on_a_file_zenoh_refuses(tmp_path: Path, capsys) -> None:
    path = tmp_path / "bad.json5"
    path.write_text('{ bogus: 1 }')
    code = router_main(["--listen", "tcp/127.0.0.1:0"], {"STEREONAV_ZENOH_CONFIG": str(path)})
    assert code == 2
    err = capsys.readouterr().err
    assert "configuration error" in err and "unknown field `bogus`" in err
