"""`stereonav up --sensor images` starts a front end per robot and puts every sensor in mode
images (issue #24); the default stays lines, with no front end."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.cli.launcher import LocalSystem
from services.cli.main import _system_config, build_parser


def _children(tmp_path: Path, *argv: str) -> dict[str, dict[str, str]]:
    args = build_parser().parse_args(["up", "--state-dir", str(tmp_path), "--robots", "2",
                                      *argv])
    return {k.name: {**k.env, "_args": " ".join(k.args)}
            for k in LocalSystem(_system_config(args), 4).plan_children()}


def test_images_mode_adds_a_front_end_per_robot(tmp_path: Path) -> None:
    kids = _children(tmp_path, "--sensor", "images")
    for rid in ("robot-1", "robot-2"):
        fe = kids[f"frontend-{rid}"]
        assert fe["_args"].endswith("-m services.frontend")
        assert (fe["STEREONAV_ROBOT_ID"], fe["STEREONAV_INSTANCE"]) == (rid, rid)
        assert kids[f"sensor-{rid}"]["STEREONAV_SENSOR"] == "images"
    assert "frontend=2" in kids["gateway"]["STEREONAV_EXPECTED_SERVICES"]


def test_lines_mode_is_the_default_and_has_no_front_end(tmp_path: Path) -> None:
    kids = _children(tmp_path)
    assert not [k for k in kids if k.startswith("frontend")]
    assert kids["sensor-robot-1"]["STEREONAV_SENSOR"] == "lines"
    assert "frontend" not in kids["gateway"]["STEREONAV_EXPECTED_SERVICES"]


def test_a_ros_camera_robot_s_front_end_reads_the_bus(tmp_path: Path) -> None:
    kids = _children(tmp_path, "--sensor", "images", "--ros2", "--ros-camera", "robot-2")
    assert kids["frontend-robot-2"]["STEREONAV_FRAME_SOURCE"] == "bus"
    assert kids["frontend-robot-1"]["STEREONAV_FRAME_SOURCE"] == "simulated"
    assert kids["ros2"]["STEREONAV_ROS_CAMERA"] == "robot-2"
    for argv, said in ((["--ros-camera", "robot-1"], "needs --ros2"),
                       (["--sensor", "images", "--ros2", "--ros-camera", "robot-9"],
                        "robot-9: this system's robots are robot-1, robot-2")):
        with pytest.raises(SystemExit, match=said):
            _children(tmp_path, *argv)
