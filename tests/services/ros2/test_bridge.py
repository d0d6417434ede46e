"""The ros2 bridge on a real in-process Zenoh bus, seen as a ROS 2 node would see it.

A "ROS side" session subscribes to the domain's keys and queries its liveliness tokens; what
it receives is read with rosbags' CDR deserialiser (a fresh type store, not the bridge's),
zenoh-ext's deserialiser for the attachments, and the token layout of rmw_zenoh (see
``messages.RMW_ZENOH_DESIGN`` and ``RMW_ZENOH_SOURCE``). Bad input on a ROS key (another
type, truncated CDR, garbage) and on the bus is logged and dropped, and the bridge goes on.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import pytest
import zenoh
from rosbags.typesys import Stores, get_typestore

from services import ros2
from services.common import declare_service_token
from services.ros2.__main__ import ros2_settings
from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.schemas import GoalStatus, Odometry
from shared.bus.session import open_session, start_router
from tests.services.ros2.messages import parse_attachment, parse_token, step_report
from tests.support.service_harness import GARBAGE, WAIT_S, running, settings_for

DOMAIN = 7
ROS = get_typestore(Stores.ROS2_JAZZY)  # the tests' own type store


def ros_key(topic: str, msgtype: str) -> str:
    """The rmw_zenoh key of ``topic``, spelled out here from DESIGN §13's layout."""
    pkg, _, name = msgtype.split("/")
    return f"{DOMAIN}/{topic.strip('/')}/{pkg}::msg::dds_::{name}_/{ROS.hash_rihs01(msgtype)}"


@dataclass
class RosSample:
    key: str
    payload: bytes
    attachment: bytes | None


class RosSide:
    """Every sample on the domain's keys, by key."""

    def __init__(self, session: zenoh.Session, domain_id: int = DOMAIN) -> None:
        self.session, self.domain_id = session, domain_id
        self.cond = threading.Condition()
        self.samples: dict[str, list[RosSample]] = {}
        self.sub = session.declare_subscriber(f"{domain_id}/**", self._on)

    def _on(self, s: zenoh.Sample) -> None:
        att = s.attachment.to_bytes() if s.attachment is not None else None
        with self.cond:
            self.samples.setdefault(str(s.key_expr), []).append(
                RosSample(str(s.key_expr), s.payload.to_bytes(), att))
            self.cond.notify_all()

    def wait(self, key: str, count: int = 1) -> list[RosSample]:
        with self.cond:
            assert self.cond.wait_for(lambda: len(self.samples.get(key, [])) >= count, WAIT_S), (
                f"no {count} samples on {key}; got {sorted(self.samples)}")
            return list(self.samples[key])

    def tokens(self) -> list[str]:
        return [str(r.ok.key_expr) for r in
                self.session.liveliness().get(f"@ros2_lv/{self.domain_id}/**", timeout=5.0)
                if r.ok is not None]

    def wait_token(self, predicate) -> list[str]:
        for _ in range(int(WAIT_S / 0.1)):
            found = [t for t in self.tokens() if predicate(parse_token(t))]
            if found:
                return found
            threading.Event().wait(0.1)
        raise AssertionError(f"no such token among {self.tokens()}")


@contextmanager
def bridge_on_a_bus() -> Iterator[tuple[zenoh.Session, RosSide]]:
    with start_router() as router, open_session(router.client_settings()) as client, \
            open_session(router.client_settings()) as ros_session:
        ros_side = RosSide(ros_session)
        with running(client, ros2.run, settings_for(router, "ros2"),
                     ros=ros2.Ros2Settings(domain_id=DOMAIN)):
            yield client, ros_side
        ros_side.sub.undeclare()


def test_odometry_becomes_odom_pose_and_tf_with_attachments_and_tokens() -> None:
    with bridge_on_a_bus() as (client, ros):
        for k in range(2):
            client.put(keys.robot_odom("robot-1"),
                       encode(Odometry(x_m=1.0 + k, y_m=2.0, theta_rad=0.3, stamp_s=5.0 + k)))
        odom = ros.wait(ros_key("/robot_1/odom", "nav_msgs/msg/Odometry"), 2)
        pose = ros.wait(ros_key("/robot_1/pose", "geometry_msgs/msg/PoseStamped"), 2)
        tf = ros.wait(ros_key("/tf", "tf2_msgs/msg/TFMessage"), 2)

        msgs = [ROS.deserialize_cdr(s.payload, "nav_msgs/msg/Odometry") for s in odom]
        assert [m.pose.pose.position.x for m in msgs] == [1.0, 2.0]
        assert msgs[0].header.frame_id == "robot_1/odom"
        assert ROS.deserialize_cdr(pose[1].payload, "geometry_msgs/msg/PoseStamped"
                                   ).header.frame_id == "map"
        frames = [t.child_frame_id for t in
                  ROS.deserialize_cdr(tf[0].payload, "tf2_msgs/msg/TFMessage").transforms]
        assert frames == ["robot_1/odom", "robot_1/base_link"]

        # attachments: sequence numbers 1, 2 per publisher, one GID per publisher
        seqs, gids = {}, {}
        for name, samples in (("odom", odom), ("pose", pose), ("tf", tf)):
            parsed = [parse_attachment(s.attachment) for s in samples]  # type: ignore[arg-type]
            seqs[name] = [p[0] for p in parsed]
            gids[name] = {p[2] for p in parsed}
            assert all(p[1] > 1_600_000_000 * 10**9 for p in parsed)  # ns since the epoch
        assert seqs == {"odom": [1, 2], "pose": [1, 2], "tf": [1, 2]}
        assert all(len(g) == 1 for g in gids.values())
        assert len(set.union(*gids.values())) == 3

        # tokens: the node, a publisher per topic with the key's type and hash, and the
        # subscription of the robot's goal pose
        ros.wait_token(lambda t: t.kind == "MS")
        tokens = [parse_token(t) for t in set(ros.tokens())]
        node = next(t for t in tokens if t.kind == "NN")
        assert (node.node_name, node.namespace, node.domain_id) == ("stereonav_bridge", "/",
                                                                    DOMAIN)
        pubs = {t.topic: t for t in tokens if t.kind == "MP"}
        assert set(pubs) == {"/robot_1/odom", "/robot_1/pose", "/tf"}
        for topic, t in pubs.items():
            assert t.zid == node.zid and t.node_id == node.node_id
            key = ros_key(topic, {"/robot_1/odom": "nav_msgs/msg/Odometry",
                                  "/robot_1/pose": "geometry_msgs/msg/PoseStamped",
                                  "/tf": "tf2_msgs/msg/TFMessage"}[topic])
            assert key.endswith(f"/{t.type_name}/{t.type_hash}")
        entity_ids = [t.entity_id for t in tokens if t.kind != "NN"]
        assert len(set(entity_ids)) == len(entity_ids) == 4  # one per publisher, subscription
        subs = [t for t in tokens if t.kind == "MS"]
        assert {t.topic for t in subs} == {"/robot_1/goal_pose"}
        assert subs[0].type_name == "geometry_msgs::msg::dds_::PoseStamped_"


def test_step_reports_and_goal_status_become_markers_cmd_vel_and_status() -> None:
    with bridge_on_a_bus() as (client, ros):
        client.put(keys.controller_step("robot-1"), encode(step_report()))
        client.put(keys.controller_status("g1"), encode(GoalStatus(
            goal_id="g1", robot_id="robot-1", target_node=2, state="succeeded",
            created_at_s=1.0, updated_at_s=2.0)))
        (markers,) = ros.wait(ros_key("/robot_1/scene_lines",
                                      "visualization_msgs/msg/MarkerArray"))
        (twist,) = ros.wait(ros_key("/robot_1/cmd_vel", "geometry_msgs/msg/Twist"))
        (status,) = ros.wait(ros_key("/robot_1/goal_status", "action_msgs/msg/GoalStatusArray"))
        lines = ROS.deserialize_cdr(markers.payload, "visualization_msgs/msg/MarkerArray")
        assert len(lines.markers[0].points) == 2 * len(step_report().scene_lines_px)
        cmd = ROS.deserialize_cdr(twist.payload, "geometry_msgs/msg/Twist")
        assert (cmd.linear.x, cmd.angular.z) == (0.2, 0.1)
        st = ROS.deserialize_cdr(status.payload, "action_msgs/msg/GoalStatusArray")
        assert st.status_list[0].status == 4  # STATUS_SUCCEEDED


def test_bad_input_on_ros_and_bus_keys_is_logged_and_dropped(
        caplog: pytest.LogCaptureFixture) -> None:
    goal_key = ros_key("/robot_1/goal_pose", "geometry_msgs/msg/PoseStamped")
    twist = ROS.types["geometry_msgs/msg/Twist"](
        linear=ROS.types["geometry_msgs/msg/Vector3"](x=1.0, y=0.0, z=0.0),
        angular=ROS.types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0))
    twist_cdr = bytes(ROS.serialize_cdr(twist, "geometry_msgs/msg/Twist"))
    with caplog.at_level(logging.WARNING), bridge_on_a_bus() as (client, ros):
        token = declare_service_token(client, "base", "robot-1")  # the robot is known
        ros.wait_token(lambda t: t.kind == "MS")
        client.put(goal_key, twist_cdr[:20])  # truncated
        client.put(goal_key, twist_cdr)  # another type's CDR on the goal pose's key
        client.put(ros_key("/robot_1/goal_pose", "geometry_msgs/msg/Twist"), twist_cdr)
        for junk in GARBAGE:
            client.put(goal_key, junk)
            client.put(keys.robot_odom("robot-1"), junk)
            client.put(keys.controller_step("robot-1"), junk)
        # still running: a good odometry comes through
        client.put(keys.robot_odom("robot-1"),
                   encode(Odometry(x_m=3.0, y_m=0.0, theta_rad=0.0, stamp_s=1.0)))
        (odom,) = ros.wait(ros_key("/robot_1/odom", "nav_msgs/msg/Odometry"))
        assert ROS.deserialize_cdr(odom.payload, "nav_msgs/msg/Odometry"
                                   ).pose.pose.position.x == 3.0
        for _ in range(int(WAIT_S / 0.1)):  # the goal poses are handled in the bridge's loop
            if "is not geometry_msgs::msg::dds_::PoseStamped_" in caplog.text:  # the third
                break
            threading.Event().wait(0.1)
        token.undeclare()
    text = caplog.text
    assert "dropping a goal pose on /robot_1/goal_pose: not a CDR geometry_msgs/msg/" \
           "PoseStamped" in text
    assert "geometry_msgs::msg::dds_::Twist_" in text and "is not geometry_msgs::msg::dds_::" \
           "PoseStamped_" in text
    assert "dropping a message on stereonav/robot/robot-1/base/odom" in text


def test_the_domain_comes_from_the_environment() -> None:
    assert ros2_settings({}).domain_id == 0
    assert ros2_settings({"ROS_DOMAIN_ID": "12"}).domain_id == 12
    assert ros2_settings({"ROS_DOMAIN_ID": "12", "STEREONAV_ROS_DOMAIN": "3"}).domain_id == 3
    for bad in ("233", "-1", "x"):
        with pytest.raises(ValueError, match="ROS domain id"):
            ros2_settings({"STEREONAV_ROS_DOMAIN": bad})
