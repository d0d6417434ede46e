"""Settings from the environment, a secrets directory and a TOML file (services.common.config),
and the one page that lists them all (docs/configuration.md, generated)."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from services.common import ServiceSettings
from services.common.config import markdown, resolve
from services.gateway.__main__ import GatewaySettings
from services.gateway.auth import ApiTokens
from shared.bus import keys
from shared.bus.session import ConfigError, Router
from tests.support.service_harness import REPO, WAIT_S, child_env, run_service, service_process

TOKEN = "operator-token-from-a-secret-0123456789"


def test_the_committed_page_is_the_generated_one() -> None:
    page = (REPO / "docs" / "configuration.md").read_text()
    assert page == markdown(), "run: stereonav settings --markdown > docs/configuration.md"
    assert "`STEREONAV_HTTP_PORT`" in page and "`STEREONAV_ZENOH_MODE`" in page


def test_the_environment_over_the_secrets_over_the_file(tmp_path: Path) -> None:
    config = tmp_path / "stereonav.toml"
    config.write_text('world_seed = 3\nprofile = "none"\nhttp_port = 8081\n'
                      'sse_heartbeat_s = 2.5\napi_token = "from-the-file-0123456789abcdef"\n')
    secrets = tmp_path / "secrets"
    secrets.mkdir()
    (secrets / "STEREONAV_API_TOKEN").write_text(TOKEN)
    env = {"STEREONAV_CONFIG": str(config), "STEREONAV_PROFILE": "double"}
    service = ServiceSettings.from_env(resolve("planner", env), service="planner")
    assert (service.world_seed, service.profile) == (3, "double")  # the file, the environment
    gateway_env = resolve("gateway", {**env, "STEREONAV_SECRETS_DIR": str(secrets)})
    gateway = GatewaySettings.from_env(gateway_env)
    assert (gateway.port, gateway.heartbeat_s) == (8081, 2.5)  # another service's keys: its own
    assert ApiTokens.from_env(gateway_env).operator == TOKEN  # the secret over the file
    assert "STEREONAV_HTTP_PORT" not in resolve("planner", env)  # not the planner's


@pytest.mark.parametrize("text, words", [
    ("http_prot = 8080\n", "unknown settings http_prot"),
    ('http_port = "eighty"\n', "STEREONAV_HTTP_PORT"),
    ('zenoh_mode = "router"\n', "STEREONAV_ZENOH_MODE"),
    ("http_port = \n", "not TOML"),
])
def test_a_bad_file_is_refused_naming_what_is_wrong(tmp_path: Path, text: str,
                                                    words: str) -> None:
    config = tmp_path / "stereonav.toml"
    config.write_text(text)
    with pytest.raises(ConfigError, match=words):
        resolve("gateway", {"STEREONAV_CONFIG": str(config)})


def test_missing_sources_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot be read"):
        resolve("base", {"STEREONAV_CONFIG": str(tmp_path / "nowhere.toml")})
    with pytest.raises(ConfigError, match="not a directory"):
        resolve("base", {"STEREONAV_SECRETS_DIR": str(tmp_path / "nowhere")})
    with pytest.raises(ConfigError, match="STEREONAV_HTTP_PORT"):  # the environment: typed too
        resolve("gateway", {"STEREONAV_HTTP_PORT": "80a"})


def test_a_service_process_reads_its_file(router: Router, session: zenoh.Session,
                                          tmp_path: Path) -> None:
    config = tmp_path / "stereonav.toml"
    config.write_text('instance = "w-from-file"\nlog_format = "json"\n')
    key = keys.service_alive("recognition", "w-from-file")
    env = child_env(router, STEREONAV_CONFIG=str(config))
    with service_process("recognition", env, stderr=subprocess.DEVNULL):
        deadline = time.monotonic() + WAIT_S
        while not any(r.ok is not None for r in session.liveliness().get(key, timeout=1.0)):
            assert time.monotonic() < deadline, "no worker w-from-file on the bus"
    config.write_text("instance = 7\n")
    out = run_service("recognition", env)
    assert out.returncode == 2 and "STEREONAV_INSTANCE" in out.stderr
    bad = subprocess.run([sys.executable, "-m", "services.cli.main", "up", "--config",
                          str(config)], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "STEREONAV_INSTANCE" in bad.stderr
