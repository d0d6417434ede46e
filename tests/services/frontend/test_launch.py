"""`stereonav up --sensor images` starts a front end per robot and puts every sensor in mode
images (issue #24); the default stays lines, with no front end."""

from __future__ import annotations

from pathlib import Path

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
