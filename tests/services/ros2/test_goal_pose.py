"""A goal pose from ROS 2 that the system then drives to (issue #28).

The goal is a geometry_msgs/PoseStamped built and serialised by rosbags (the tests' own type
store), put on rmw_zenoh's key of ``/robot_1/goal_pose`` with an attachment from zenoh-ext's
serialiser, as RViz's "2D Goal Pose" through rmw_zenoh would send it. The system is the
scripted one of ``tests.support.scripted_system`` (the real planner on nodes 0-1-2 on a line and
node 3 cut off, the real controller, a scripted robot and workers): the goal near node 2 is
submitted as node 2 and succeeds. Goals that cannot be taken (far from every node, an
unknown robot, no planner) are refused with a log naming why.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

import pytest
import zenoh
import zenoh.ext as zext
from rosbags.typesys import Stores, get_typestore

from services import ros2
from services.common import declare_service_token
from shared.bus.session import open_session, start_router
from tests.services.ros2.messages import parse_token
from tests.support.scripted_system import ROBOT, System
from tests.support.service_harness import WAIT_S, running, settings_for

ROS = get_typestore(Stores.ROS2_JAZZY)
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
GOAL_KEY = (f"0/robot_1/goal_pose/geometry_msgs::msg::dds_::PoseStamped_/"
            f"{ROS.hash_rihs01(POSE_STAMPED)}")


def goal_pose_cdr(x_m: float, y_m: float, frame_id: str = "map") -> bytes:
    T = ROS.types
    msg = T[POSE_STAMPED](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0),
                                        frame_id=frame_id),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=x_m, y=y_m, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
    return bytes(ROS.serialize_cdr(msg, POSE_STAMPED))


def put_goal(session: zenoh.Session, x_m: float, y_m: float, *, key: str = GOAL_KEY,
             seq: int = 1, frame_id: str = "map") -> None:
    attachment = zext.z_serialize((zext.Int64(seq), zext.Int64(time.time_ns()), bytes(16)))
    session.put(key, goal_pose_cdr(x_m, y_m, frame_id), attachment=attachment)


def wait_goal_subscription(session: zenoh.Session, topic: str = "/robot_1/goal_pose") -> None:
    """Until the bridge announces the goal pose's subscription (it knows the robot)."""
    for _ in range(int(WAIT_S / 0.1)):
        for reply in session.liveliness().get("@ros2_lv/0/**", timeout=2.0):
            if reply.ok is not None:
                t = parse_token(str(reply.ok.key_expr))
                if t.kind == "MS" and t.topic == topic:
                    return
        threading.Event().wait(0.1)
    raise AssertionError(f"the bridge never subscribed to {topic}")


def wait_log(caplog: pytest.LogCaptureFixture, text: str) -> None:
    for _ in range(int(WAIT_S / 0.05)):
        if text in caplog.text:
            return
        threading.Event().wait(0.05)
    raise AssertionError(f"never logged {text!r}:\n{caplog.text}")


def test_a_ros_goal_pose_is_driven_to_and_bad_ones_are_refused(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    system = System(tmp_path)
    try:
        with caplog.at_level(logging.INFO), running(
                system.client, ros2.run, settings_for(system.router, "ros2")):
            wait_goal_subscription(system.client)
            put_goal(system.client, 6.0, 3.0, seq=1)  # no node within a metre
            put_goal(system.client, 2.05, 0.3, key=GOAL_KEY.replace("robot_1", "robot_9"))
            put_goal(system.client, 2.0, 0.0, frame_id="robot_1/base_link")
            put_goal(system.client, 2.1, 0.2, seq=2)  # node 2 is 0.22 m away
            with system.status.cond:
                assert system.status.cond.wait_for(lambda: any(
                    g.target_node == 2 and g.state == "succeeded"
                    for gs in system.status.by_goal.values() for g in gs), WAIT_S), (
                    f"no goal to node 2 succeeded: {system.status.by_goal}")
            goals = {g.goal_id: g.target_node for gs in system.status.by_goal.values()
                     for g in gs}
            assert list(goals.values()) == [2] and all(g.robot_id == ROBOT for gs in
                                                      system.status.by_goal.values() for g in gs)
            wait_log(caplog, "-> node 2 (0.22 m away)")
    finally:
        system.close()
    assert "is 4.24 m from the nearest node (3): farther than 1.0 m" in caplog.text
    assert "no robot is /robot_9" in caplog.text
    assert "frame 'robot_1/base_link': give goals in 'map'" in caplog.text


def test_a_goal_pose_without_a_map_is_refused_with_a_log(
        caplog: pytest.LogCaptureFixture) -> None:
    with start_router() as router, open_session(router.client_settings()) as client, \
            caplog.at_level(logging.WARNING), \
            running(client, ros2.run, settings_for(router, "ros2")):
        token = declare_service_token(client, "base", ROBOT)
        wait_goal_subscription(client)
        put_goal(client, 1.0, 0.0)
        wait_log(caplog, "cannot take the goal pose on /robot_1/goal_pose: no map from the "
                         "planner")
        token.undeclare()


@pytest.mark.slow
def test_a_ros_goal_pose_drives_the_real_services(corridor_map, world0) -> None:
    """The real planner, base, sensor, workers and controller on the corridor map: a goal pose
    10 cm off node 1 is driven to, and the ROS side sees the odometry move there, the step's
    commands and scene lines, and the goal succeed."""
    from dataclasses import replace

    from services import controller
    from services.controller import ControllerParams
    from shared.method.topomap import load_map
    from tests.services.ros2.test_bridge import ROS as STORE
    from tests.services.ros2.test_bridge import RosSide
    from tests.support.scripted_system import real_services

    node1 = load_map(corridor_map).node(1).pose
    with real_services(corridor_map, world0, "none") as (router, client), \
            running(client, controller.run, settings_for(router, "controller"),
                    params=replace(ControllerParams(), job_timeout_s=30.0)), \
            open_session(router.client_settings()) as ros_session, \
            running(client, ros2.run, settings_for(router, "ros2")):
        ros = RosSide(ros_session, domain_id=0)
        wait_goal_subscription(client)
        put_goal(ros_session, node1.x_m + 0.1, node1.y_m)
        status_key = (f"0/robot_1/goal_status/action_msgs::msg::dds_::GoalStatusArray_/"
                      f"{STORE.hash_rihs01('action_msgs/msg/GoalStatusArray')}")
        for _ in range(int(120 / 0.5)):
            done = [STORE.deserialize_cdr(s.payload, "action_msgs/msg/GoalStatusArray")
                    .status_list[0].status for s in ros.samples.get(status_key, [])]
            if 4 in done:
                break
            threading.Event().wait(0.5)
        assert 4 in done, f"no SUCCEEDED among {done}"
        odom_key = next(k for k in ros.samples if k.startswith("0/robot_1/odom/"))
        last = STORE.deserialize_cdr(ros.samples[odom_key][-1].payload, "nav_msgs/msg/Odometry")
        p = last.pose.pose.position
        assert abs(p.x - node1.x_m) < 0.3 and abs(p.y - node1.y_m) < 0.3
        assert any(k.startswith("0/robot_1/cmd_vel/") for k in ros.samples)
        assert any(k.startswith("0/robot_1/scene_lines/") for k in ros.samples)
        ros.sub.undeclare()
