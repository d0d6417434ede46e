"""`stereonav up --ros2 [--ros-domain N]` starts the bridge as one more child (issue #28)."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.cli.launcher import LocalSystem
from services.cli.main import _system_config, build_parser


def _bridge_env(tmp_path: Path, *argv: str) -> dict[str, str] | None:
    args = build_parser().parse_args(["up", "--state-dir", str(tmp_path), *argv])
    kids = LocalSystem(_system_config(args), 4).plan_children()
    bridges = [k for k in kids if k.name == "ros2"]
    assert len(bridges) <= 1
    if not bridges:
        return None
    assert bridges[0].args[-2:] == ["-m", "services.ros2"]
    return bridges[0].env


def test_up_starts_the_bridge_only_when_asked_in_the_domain_given(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    assert _bridge_env(tmp_path) is None
    env = _bridge_env(tmp_path, "--ros2")
    assert env is not None and env["STEREONAV_ROS_DOMAIN"] == "0"
    assert env["STEREONAV_ZENOH_MODE"] == "client"  # joins the system's router
    assert _bridge_env(tmp_path, "--ros2", "--ros-domain", "42")["STEREONAV_ROS_DOMAIN"] == "42"
    monkeypatch.setenv("ROS_DOMAIN_ID", "5")  # ROS's own variable is the default
    assert _bridge_env(tmp_path, "--ros2")["STEREONAV_ROS_DOMAIN"] == "5"


def test_up_refuses_a_bad_domain_and_a_secure_bus(tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        build_parser().parse_args(["up", "--ros2", "--ros-domain", "233"])
    with pytest.raises(SystemExit, match="secure-bus"):
        _bridge_env(tmp_path, "--ros2", "--secure-bus")
