"""rmw_zenoh's wire, as the bridge writes it, checked against independent readers.

Keys and tokens against rmw_zenoh's design document and sources (``messages.RMW_ZENOH_*``),
attachments with zenoh-python's own zenoh-ext deserialiser, every message type the bridge
publishes decoded by rosbags' CDR deserialiser and by mcap-ros2-support's decoder, which is
built from the ``ros2msg`` definition alone.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from services.ros2.goals import GoalRejected, snap_to_node
from shared.bus import rmw_zenoh as rmw
from shared.bus import ros2_messages as rm
from shared.bus.schemas import GoalStatus, MapNodes, NodeInfo, Odometry
from tests.services.ros2.messages import (
    mcap_ros2_decode,
    parse_attachment,
    parse_token,
    plain,
    step_report,
)

ODOM = Odometry(x_m=1.5, y_m=-2.0, theta_rad=0.7, stamp_s=12.25)
STATUS = GoalStatus(goal_id="g-7", robot_id="robot-1", target_node=3, state="active",
                    created_at_s=100.5, updated_at_s=101.0)


def published_messages():
    """(msgtype, message) of every kind the bridge publishes."""
    report = step_report()
    return [
        (rm.ODOMETRY, rm.odometry_msg("robot-1", ODOM)),
        (rm.POSE_STAMPED, rm.estimated_pose_msg(ODOM)),
        (rm.TF_MESSAGE, rm.tf_msg("robot-1", ODOM)),
        (rm.MARKER_ARRAY, rm.scene_markers_msg(report)),
        (rm.TWIST, rm.cmd_vel_msg(report)),
        (rm.GOAL_STATUS_ARRAY, rm.goal_status_msg(STATUS)),
    ]


# --- type names and hashes ------------------------------------------------------------------


def test_type_names_follow_rmw_zenohs_dds_mangling_and_hashes_are_rihs01() -> None:
    t = rm.ros_type(rm.ODOMETRY)
    assert t.dds_name == "nav_msgs::msg::dds_::Odometry_"
    assert t.type_hash.startswith("RIHS01_") and len(t.type_hash) == 7 + 64
    int(t.type_hash[7:], 16)
    # computed from the definitions: a fresh type store of the same distribution agrees, and
    # another message's hash differs
    assert get_typestore(Stores.ROS2_JAZZY).hash_rihs01(rm.ODOMETRY) == t.type_hash
    assert rm.ros_type(rm.POSE_STAMPED).type_hash != t.type_hash
    with pytest.raises(KeyError):
        rm.ros_type("nav_msgs/msg/NoSuchThing")


#: RIHS01 hashes of ROS 2 Jazzy as `ros2 topic info -v` reports them: known answers, the same
#: in several independent ROS 2-over-Zenoh implementations' sources
JAZZY_HASHES = {
    "nav_msgs/msg/Odometry":
        "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "geometry_msgs/msg/Twist":
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "geometry_msgs/msg/PoseStamped":
        "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
}


@pytest.mark.parametrize(("msgtype", "type_hash"), sorted(JAZZY_HASHES.items()))
def test_computed_hashes_are_jazzys(msgtype: str, type_hash: str) -> None:
    assert rm.ros_type(msgtype).type_hash == type_hash


@pytest.mark.parametrize(("robot", "name"), [("robot-1", "robot_1"), ("r.2", "r_2"),
                                             ("7", "r_7"), ("base_a", "base_a")])
def test_robot_ids_become_ros_names(robot: str, name: str) -> None:
    assert rm.ros_name(robot) == name


# --- keys, tokens, attachments --------------------------------------------------------------


def test_topic_key_is_domain_name_type_hash() -> None:
    t = rm.ros_type(rm.ODOMETRY)
    key = rmw.topic_key(0, "/robot_1/odom", t)
    assert key == f"0/robot_1/odom/nav_msgs::msg::dds_::Odometry_/{t.type_hash}"
    assert rmw.parse_topic_key(key) == (0, "/robot_1/odom", t.dds_name, t.type_hash)
    assert rmw.topic_key(42, "/tf", rm.ros_type(rm.TF_MESSAGE)).startswith("42/tf/tf2_msgs::")
    for bad in (-1, 233, True, "0"):
        with pytest.raises(rmw.RmwError):
            rmw.topic_key(bad, "/tf", t)  # type: ignore[arg-type]


def test_tokens_have_rmw_zenohs_chunks() -> None:
    node = rmw.RosNode(3, "a1b2c3", node_id=0, name="stereonav_bridge")
    nn = parse_token(node.token())
    assert (nn.domain_id, nn.zid, nn.kind, nn.namespace, nn.enclave, nn.node_name) == (
        3, "a1b2c3", "NN", "/", "/", "stereonav_bridge")
    assert node.token().split("/")[7] == "%"  # the design document: an empty namespace is %
    t = rm.ros_type(rm.ODOMETRY)
    mp = parse_token(node.entity_token(4, rmw.PUBLISHER, "/robot_1/odom", t))
    assert (mp.kind, mp.entity_id, mp.node_id, mp.topic, mp.type_name, mp.type_hash) == (
        "MP", "4", "0", "/robot_1/odom", t.dds_name, t.type_hash)
    ms = parse_token(node.entity_token(5, rmw.SUBSCRIPTION, "/robot_1/goal_pose",
                                       rm.ros_type(rm.POSE_STAMPED)))
    assert ms.kind == "MS" and ms.topic == "/robot_1/goal_pose"
    with pytest.raises(rmw.RmwError):
        node.entity_token(6, "SS", "/x", t)


def test_qos_chunk_leaves_rmw_zenohs_defaults_empty() -> None:
    # reliable, transient local, keep last 42 are rmw_zenoh's defaults: all empty
    assert rmw.qos_chunk(rmw.RELIABLE, rmw.TRANSIENT_LOCAL, rmw.KEEP_LAST, 42) == "::,:,:,:,,"
    # what the bridge declares: volatile (no publication cache), depth 10
    assert rmw.qos_chunk() == ":2:,10:,:,:,,"
    assert rmw.qos_chunk(rmw.BEST_EFFORT, rmw.VOLATILE, rmw.KEEP_ALL, 1) == "2:2:2,1:,:,:,,"


def test_attachment_is_zenoh_ext_serialised_seq_time_and_gid() -> None:
    gid = rmw.gid_of("@ros2_lv/0/zid/0/1/MP/%/%/n/%t/T/H/q")
    assert len(gid) == 16 and gid != rmw.gid_of("@ros2_lv/0/zid/0/2/MP/%/%/n/%t/T/H/q")
    att = rmw.Attachment(7, 1_700_000_000_123_456_789, gid)
    data = att.encode()
    assert data[:8] == struct.pack("<q", 7) and data[16] == 16 and len(data) == 33
    assert parse_attachment(data) == (7, 1_700_000_000_123_456_789, gid)
    assert rmw.Attachment.decode(data) == att
    for bad in (data[:-1], data + b"\x00", data[:16] + b"\x0f" + data[17:]):
        with pytest.raises(rmw.RmwError):
            rmw.Attachment.decode(bad)


# --- messages -------------------------------------------------------------------------------


@pytest.mark.parametrize(("msgtype", "msg"), published_messages(), ids=lambda v: str(v)[:40])
def test_every_message_decodes_with_rosbags_and_mcap_ros2(msgtype: str, msg) -> None:
    cdr = rm.serialize(msg)
    assert cdr[:4] == b"\x00\x01\x00\x00"  # little-endian CDR's encapsulation header
    by_rosbags = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(cdr, msgtype)
    by_mcap_ros2 = mcap_ros2_decode(msgtype, rm.ros_type(msgtype).msgdef, cdr)
    assert plain(by_rosbags, msgtype) == plain(msg, msgtype) == plain(by_mcap_ros2, msgtype)


def test_odometry_pose_and_tf_carry_the_pose_and_frames() -> None:
    ts = get_typestore(Stores.ROS2_JAZZY)
    odom = mcap_ros2_decode(rm.ODOMETRY, rm.ros_type(rm.ODOMETRY).msgdef,
                            rm.serialize(rm.odometry_msg("robot-1", ODOM)))
    assert (odom.header.frame_id, odom.child_frame_id) == ("robot_1/odom", "robot_1/base_link")
    assert (odom.header.stamp.sec, odom.header.stamp.nanosec) == (12, 250_000_000)
    p = odom.pose.pose
    assert (p.position.x, p.position.y) == (1.5, -2.0)
    assert rm.yaw_rad(p.orientation) == pytest.approx(0.7)
    tf = ts.deserialize_cdr(rm.serialize(rm.tf_msg("robot-1", ODOM)), rm.TF_MESSAGE)
    assert [(t.header.frame_id, t.child_frame_id) for t in tf.transforms] == [
        ("map", "robot_1/odom"), ("robot_1/odom", "robot_1/base_link")]
    unknown = rm.tf_msg("robot-1", Odometry(x_m=0, y_m=0, theta_rad=0, stamp_s=0,
                                            frame_unknown=True))
    assert [t.header.frame_id for t in unknown.transforms] == ["robot_1/odom"]


def test_scene_markers_cmd_vel_and_goal_status_carry_the_step_and_goal() -> None:
    ts = get_typestore(Stores.ROS2_JAZZY)
    report = step_report()
    markers = ts.deserialize_cdr(rm.serialize(rm.scene_markers_msg(report)), rm.MARKER_ARRAY)
    (marker,) = markers.markers
    assert marker.type == 5 and marker.header.frame_id == "robot_1/scene"
    xy = np.array([(q.x, q.y) for q in marker.points]).reshape(-1, 4)
    np.testing.assert_allclose(xy, report.scene_lines_px * [1e-3, -1e-3, 1e-3, -1e-3])
    twist = ts.deserialize_cdr(rm.serialize(rm.cmd_vel_msg(report)), rm.TWIST)
    assert (twist.linear.x, twist.linear.y, twist.angular.z) == (0.2, -0.05, 0.1)
    status = ts.deserialize_cdr(rm.serialize(rm.goal_status_msg(STATUS)), rm.GOAL_STATUS_ARRAY)
    (one,) = status.status_list
    assert one.status == 2  # STATUS_EXECUTING
    assert bytes(one.goal_info.goal_id.uuid) == rm.goal_uuid("g-7") != rm.goal_uuid("g-8")


@pytest.mark.parametrize("cut", [0, 3, 4, 10, -1])
def test_truncated_cdr_is_refused(cut: int) -> None:
    cdr = rm.serialize(rm.estimated_pose_msg(ODOM))
    with pytest.raises(rm.RosDecodeError):
        rm.deserialize(cdr[:cut], rm.POSE_STAMPED)


@pytest.mark.parametrize("msgtype", [rm.ODOMETRY, rm.TWIST, rm.TF_MESSAGE])
def test_another_types_cdr_is_refused_as_a_goal_pose(msgtype: str) -> None:
    msg = dict(published_messages())[msgtype]
    with pytest.raises(rm.RosDecodeError):
        rm.deserialize(rm.serialize(msg), rm.POSE_STAMPED)


# --- snapping a goal to a node --------------------------------------------------------------


def _nodes(*xy: tuple[float, float]) -> MapNodes:
    return MapNodes(nodes=tuple(NodeInfo(node_id=k, x_m=x, y_m=y, theta_rad=0.0)
                                for k, (x, y) in enumerate(xy)))


def test_a_goal_snaps_to_the_nearest_node_within_the_radius() -> None:
    nodes = _nodes((0.0, 0.0), (1.0, 0.0), (2.0, 0.0))
    snapped = snap_to_node(nodes, 1.9, 0.3)
    assert snapped.node_id == 2 and snapped.distance_m == pytest.approx(math.hypot(0.1, 0.3))
    with pytest.raises(GoalRejected, match="farther than"):
        snap_to_node(nodes, 5.0, 5.0)
    with pytest.raises(GoalRejected, match="no nodes"):
        snap_to_node(_nodes(), 0.0, 0.0)
    with pytest.raises(GoalRejected, match="not finite"):
        snap_to_node(nodes, math.nan, 0.0)
