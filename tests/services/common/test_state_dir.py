"""STEREONAV_STATE_DIR: where the state worth keeping lives (the controller's goal store)."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.common import ConfigError, ServiceSettings


@pytest.mark.parametrize("environ, expected", [
    ({"STEREONAV_STATE_DIR": "/srv/stereonav", "HOME": "/home/u"}, "/srv/stereonav"),
    ({"XDG_STATE_HOME": "/home/u/.state", "HOME": "/home/u"}, "/home/u/.state/stereonav"),
    ({"HOME": "/home/u"}, "/home/u/.local/state/stereonav"),
    ({"XDG_STATE_HOME": "relative", "HOME": "/home/u"}, "/home/u/.local/state/stereonav"),
    ({"STEREONAV_STATE_DIR": "~/st", "HOME": "/home/u"}, "/home/u/st"),
])
def test_state_dir_from_the_environment(environ: dict, expected: str,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HOME", environ["HOME"])  # ``~`` expands with the process's HOME
    assert ServiceSettings.from_env(environ, service="controller").state_dir == Path(expected)


def test_a_relative_state_dir_is_made_absolute(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    s = ServiceSettings.from_env({"STEREONAV_STATE_DIR": "state"}, service="controller")
    assert s.state_dir == tmp_path / "state"


def test_no_home_and_no_state_dir_is_a_config_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("HOME", raising=False)
    monkeypatch.setattr("os.path.expanduser", lambda p: p)
    with pytest.raises(ConfigError, match="STEREONAV_STATE_DIR"):
        ServiceSettings.from_env({}, service="controller")


def test_settings_built_in_code_keep_no_state() -> None:
    assert ServiceSettings(service="controller").state_dir is None
