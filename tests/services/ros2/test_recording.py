"""Recordings with ROS 2 schemas (issue #28): ``--record``'s and ``eval --mcap``'s ROS 2
twin, read back by rosbags' own MCAP reader and, message by message, by a type store built
from nothing but the file's ``ros2msg`` schemas, and by mcap-ros2-support's decoder."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import foxglove
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from services.cli.main import _system_config, build_parser
from services.viz.__main__ import viz_settings
from services.viz.bridge import BusDispatcher, FoxgloveBridge
from services.viz.ros2_recording import Ros2Recording, ros2_path
from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.schemas import GoalStatus, Odometry
from tests.services.ros2.messages import step_report
from tests.support.service_harness import GARBAGE


def read_with_rosbags(path: Path) -> list[tuple[str, str, object]]:
    """(topic, type, message) of every message, decoded with the file's own definitions."""
    store = get_typestore(Stores.EMPTY)
    out = []
    with Reader(path) as reader:
        for conn in reader.connections:
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        for conn, _, data in reader.messages():
            out.append((conn.topic, conn.msgtype, store.deserialize_cdr(data, conn.msgtype)))
    return out


def test_the_ros2_twin_of_a_recording_reads_back_with_rosbags(tmp_path: Path) -> None:
    twin = Ros2Recording(ros2_path(tmp_path / "run.mcap"))
    assert twin.path == tmp_path / "run.ros2.mcap"
    dispatcher = BusDispatcher(FoxgloveBridge(foxglove.Context()), lambda n, v: None, None, twin)
    for k in range(3):
        dispatcher.dispatch(keys.robot_odom("robot-1"), encode(Odometry(
            x_m=0.5 * k, y_m=1.0, theta_rad=0.1, stamp_s=float(k))), 1_000 + k)
    dispatcher.dispatch(keys.controller_step("robot-1"), encode(step_report()), 2_000)
    dispatcher.dispatch(keys.controller_status("g1"), encode(GoalStatus(
        goal_id="g1", robot_id="robot-1", target_node=2, state="succeeded", created_at_s=1.0,
        updated_at_s=2.0)), 3_000)
    for junk in GARBAGE:  # skipped by the dispatcher, never in the twin
        dispatcher.dispatch(keys.robot_odom("robot-1"), junk, 4_000)
    twin.close()

    messages = read_with_rosbags(twin.path)
    topics = Counter((topic, msgtype) for topic, msgtype, _ in messages)
    assert topics == {
        ("/robot_1/odom", "nav_msgs/msg/Odometry"): 3,
        ("/robot_1/pose", "geometry_msgs/msg/PoseStamped"): 3,
        ("/tf", "tf2_msgs/msg/TFMessage"): 3,
        ("/robot_1/scene_lines", "visualization_msgs/msg/MarkerArray"): 1,
        ("/robot_1/cmd_vel", "geometry_msgs/msg/Twist"): 1,
        ("/robot_1/goal_status", "action_msgs/msg/GoalStatusArray"): 1,
    }
    odoms = [m for t, _, m in messages if t == "/robot_1/odom"]
    assert [o.pose.pose.position.x for o in odoms] == [0.0, 0.5, 1.0]  # type: ignore[attr-defined]
    (status,) = [m for t, _, m in messages if t == "/robot_1/goal_status"]
    assert status.status_list[0].status == 4  # type: ignore[attr-defined]

    with open(twin.path, "rb") as f:  # the MCAP ros2 profile, read by mcap-ros2-support
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        decoded = [(c.topic, s.encoding, c.message_encoding, m)
                   for s, c, _, m in reader.iter_decoded_messages()]
    assert {(e, me) for _, e, me, _ in decoded} == {("ros2msg", "cdr")}
    assert [m.pose.pose.position.x for t, _, _, m in decoded if t == "/robot_1/odom"] == [
        0.0, 0.5, 1.0]


def test_an_existing_twin_is_never_overwritten(tmp_path: Path) -> None:
    (tmp_path / "run.ros2.mcap").write_bytes(b"keep me")
    with pytest.raises(FileExistsError, match="exists"):
        Ros2Recording(ros2_path(tmp_path / "run.mcap"))
    assert (tmp_path / "run.ros2.mcap").read_bytes() == b"keep me"


def test_an_experiment_recorded_in_process_has_its_ros2_twin(tmp_path: Path, world0) -> None:
    from services.cli.evaluate import recording_path
    from services.cli.experiment_recording import ExperimentRecording
    from shared.experiments.table1 import run_experiment
    from shared.method.local_navigation import LocalNavigator
    from shared.sim.perturbation import profile
    from tests.support.service_harness import small_map

    tmap = small_map()
    path = recording_path(tmp_path, 0, 0, 1)
    rec = ExperimentRecording(path, tmap, world0, goal_id="experiment-1", target_node=1,
                              ros2=True)
    result = run_experiment(tmap, world0, 0, 1, profile("none"), LocalNavigator(),
                            seed=3, observe=rec.observe)
    rec.close(result.reached, result.error)
    assert result.reached
    messages = read_with_rosbags(ros2_path(path))
    counts = Counter(t for t, _, _ in messages)
    assert counts["/robot_1/odom"] == result.steps + 1  # as the bus recording's odometry
    assert counts["/robot_1/cmd_vel"] == counts["/robot_1/scene_lines"] >= 1
    final = [m for t, _, m in messages if t == "/robot_1/goal_status"][-1]
    assert final.status_list[0].status == 4  # type: ignore[attr-defined]
    # the same odometry as the bus recording beside it
    from services.viz.replay import read_bus_messages
    from shared.bus.codec import decode

    bus = [decode(m.data, expected=Odometry) for m in read_bus_messages(path)
           if m.topic == keys.robot_odom("robot-1")]
    ros = [m.pose.pose.position for t, _, m in messages if t == "/robot_1/odom"]
    assert [(p.x, p.y) for p in ros] == [(o.x_m, o.y_m) for o in bus]  # type: ignore[attr-defined]


def test_record_and_eval_take_ros2_schemas(tmp_path: Path) -> None:
    args = build_parser().parse_args(["up", "--state-dir", str(tmp_path), "--record",
                                      str(tmp_path / "r.mcap"), "--ros2-schemas"])
    config = _system_config(args)
    assert config.record_ros2
    from services.cli.launcher import LocalSystem

    viz = next(k for k in LocalSystem(config, 4).plan_children() if k.name == "viz")
    assert viz.env["STEREONAV_RECORD_ROS2"] == "1"
    assert viz_settings(viz.env).record_ros2
    assert not viz_settings({"STEREONAV_RECORD_PATH": "x.mcap"}).record_ros2
    ev = build_parser().parse_args(["eval", "--mcap", str(tmp_path), "--ros2-schemas"])
    assert ev.ros2_schemas
    alone = build_parser().parse_args(["up", "--state-dir", str(tmp_path), "--ros2-schemas"])
    with pytest.raises(SystemExit, match="needs --record"):
        _system_config(alone)
