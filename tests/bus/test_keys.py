"""Key expressions: ids are validated, keys are canonical and never wildcards."""

from __future__ import annotations

import pytest
import zenoh

from shared.bus import keys


@pytest.mark.parametrize("good", ["r1", "robot-1", "robot_1", "w.host-3", "A" * 64, "0"])
def test_valid_ids(good: str) -> None:
    assert keys.validate_id(good) == good


@pytest.mark.parametrize(
    "bad", ["", "a/b", "*", "**", "a*", "$*", "a#b", "a?b", "@a", ".hidden", "a b", "é", "A" * 65]
)
def test_invalid_ids(bad: str) -> None:
    with pytest.raises(keys.InvalidIdError):
        keys.robot_cmd(bad)


@pytest.mark.parametrize("bad", [None, 3, b"r1"])
def test_non_str_ids(bad) -> None:
    with pytest.raises(keys.InvalidIdError):
        keys.validate_id(bad)


def _all_concrete_keys() -> list[str]:
    return [
        keys.robot_capture("r1"),
        keys.robot_cmd("r1"),
        keys.robot_odom("r1"),
        keys.robot_compass("r1"),
        keys.robot_stereo_frames("r1"),
        keys.robot_stereo_render("r1"),
        keys.robot_stereo_view("r1"),
        keys.camera_calibration("calib-0123abcd"),
        keys.sim_truth("r1"),
        keys.recognition_job("w1"),
        keys.recognition_alive("w1"),
        keys.planner_model(3, 11),
        keys.controller_status("g1"),
        keys.service_alive("planner", "0"),
        keys.PLANNER_MAP,
        keys.PLANNER_NODES,
        keys.planner_node(5),
        keys.PLANNER_PLAN,
        keys.CONTROLLER_GOAL_SUBMIT,
        keys.CONTROLLER_GOAL_CANCEL,
        keys.CONTROLLER_GOAL_PAUSE,
        keys.CONTROLLER_GOAL_RESUME,
        keys.CONTROLLER_GOAL_LIST,
        keys.PLANNER_FLOORPLAN,
        keys.service_metrics("controller", "c-1"),
    ]


def test_keys_are_canonical_distinct_and_concrete() -> None:
    ks = _all_concrete_keys()
    assert len(set(ks)) == len(ks)
    for k in ks:
        assert str(zenoh.KeyExpr(k)) == k  # canonical (KeyExpr raises on invalid ones)
        assert "*" not in k and "$" not in k and k.startswith("stereonav/")
    # No two concrete keys intersect: each names exactly one thing.
    for i, a in enumerate(ks):
        for b in ks[i + 1 :]:
            assert not zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b))


def test_wildcards_match_what_they_should() -> None:
    def inc(pattern: str, key: str) -> bool:
        return zenoh.KeyExpr(pattern).includes(zenoh.KeyExpr(key))

    assert inc(keys.RECOGNITION_ALIVE_ALL, keys.recognition_alive("w7"))
    assert not inc(keys.RECOGNITION_ALIVE_ALL, keys.recognition_job("w7"))
    assert inc(keys.PLANNER_MODEL_ALL, keys.planner_model(0, 0))
    assert inc(keys.PLANNER_NODE_ALL, keys.planner_node(7))
    assert not inc(keys.PLANNER_NODE_ALL, keys.PLANNER_NODES)
    assert inc(keys.CONTROLLER_STATUS_ALL, keys.controller_status("g-1"))
    assert inc(keys.service_alive_all(), keys.service_alive("sensor", "a"))
    assert inc(keys.service_alive_all("sensor"), keys.service_alive("sensor", "a"))
    assert not inc(keys.service_alive_all("sensor"), keys.service_alive("base", "a"))
    assert inc(keys.SERVICE_METRICS_ALL, keys.service_metrics("recognition", "w-1"))
    assert not inc(keys.SERVICE_METRICS_ALL, keys.service_alive("recognition", "w-1"))


def test_parsers_invert_builders() -> None:
    assert keys.worker_id_from_alive_key(keys.recognition_alive("w-3")) == "w-3"
    assert keys.parse_planner_model(keys.planner_model(71, 11)) == (71, 11)
    assert keys.parse_planner_node(keys.planner_node(71)) == 71
    assert keys.parse_service_metrics(keys.service_metrics("base", "robot-2")) == ("base",
                                                                                   "robot-2")
    for bad in ["stereonav/metrics/base", "stereonav/metrics/base/a/b", "stereonav/metrics/*/a"]:
        with pytest.raises(keys.InvalidIdError):
            keys.parse_service_metrics(bad)
    for bad in ["stereonav/planner/node/x", "stereonav/planner/node/1/2", "stereonav/planner/nodes"]:
        with pytest.raises(keys.InvalidIdError):
            keys.parse_planner_node(bad)
    for bad in ["stereonav/planner/model/1", "stereonav/planner/model/a/1", "x/planner/model/1/2"]:
        with pytest.raises(keys.InvalidIdError):
            keys.parse_planner_model(bad)
    with pytest.raises(keys.InvalidIdError):
        keys.worker_id_from_alive_key("stereonav/recognition/alive/a/b")
    with pytest.raises(keys.InvalidIdError):
        keys.planner_model(-1, 0)
    with pytest.raises(keys.InvalidIdError):
        keys.planner_model(True, 0)


def test_truth_keys_name_their_robot() -> None:
    assert keys.robot_id_from_truth_key(keys.sim_truth("robot-2")) == "robot-2"
    assert keys.sim_truth("robot-2").startswith(keys.SIM_TRUTH_ALL.split("*")[0])
    for bad in ["stereonav/sim/robot-2", "stereonav/sim/a/b/truth", "stereonav/robot/r/truth",
                keys.robot_odom("robot-2")]:
        with pytest.raises(keys.InvalidIdError):
            keys.robot_id_from_truth_key(bad)
