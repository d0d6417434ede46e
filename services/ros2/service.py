"""The ros2 bridge service: each robot's topics as a ROS 2 node sees them through rmw_zenoh,
and goals from ROS 2 (DESIGN §13).

Per robot (``<ns>``: its ROS name, ``robot-1`` -> ``robot_1``) it publishes

  /<ns>/odom         nav_msgs/Odometry              each odometry of the base
  /<ns>/pose         geometry_msgs/PoseStamped      the estimated pose in ``map`` (while the
                                                    odometry is in the map's frame)
  /tf                tf2_msgs/TFMessage             map -> <ns>/odom -> <ns>/base_link
  /<ns>/scene_lines  visualization_msgs/MarkerArray the scene lines of each control step
  /<ns>/cmd_vel      geometry_msgs/Twist            each step's velocity command, for a real
                                                    base that listens there
  /<ns>/goal_status  action_msgs/GoalStatusArray    each change of a goal of the robot

and, for the robots named in ``camera_robots``, takes their ROS 2 stereo camera
(``sensor_msgs/Image`` left and right, ``sensor_msgs/CameraInfo``) as the camera of sensor
mode images (``services.ros2.camera``). It takes goals as geometry_msgs/PoseStamped on
``/<ns>/goal_pose`` (RViz's "2D Goal Pose"): snapped to the nearest map node (``services.ros2.goals``) and submitted to the controller
as the gateway submits them. A goal that cannot be (an unknown robot, far from every node,
no map, a refusal of the controller) and any bad input on a ROS key (another type, CDR that
does not decode) is logged and dropped; the bridge keeps running.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
from collections import Counter
from dataclasses import dataclass
from typing import Any

import zenoh

from services.common import ServiceError, ServiceSettings, declare_service_token, request
from services.ros2.bridge import RosNodeSession, read_message
from services.ros2.camera import CameraTopics, RosStereoCamera
from services.ros2.goals import GOAL_FRAMES, SNAP_RADIUS_M, GoalRejected, snap_to_node
from shared.bus import keys
from shared.bus import rmw_zenoh as rmw
from shared.bus import ros2_messages as rm
from shared.bus.codec import WireError, decode
from shared.bus.schemas import (
    GoalRequest,
    GoalStatus,
    MapNodes,
    NavigationStepReport,
    Odometry,
)
from shared.bus.session import open_session

log = logging.getLogger(__name__)

GOAL_POSE = "goal_pose"
REQUEST_TIMEOUT_S = 5.0  #: one question to the planner or the controller [s]
GOAL_QUEUE = 32  #: goal poses waiting to be submitted; more are dropped (logged)
REJECTED_KEYS_MAX = 1024  #: (reason, key) pairs whose drops are counted apart for the logs


@dataclass(frozen=True)
class Ros2Settings:
    """The bridge's own settings (besides ServiceSettings)."""

    domain_id: int = 0
    """ROS_DOMAIN_ID of the ROS 2 graph to join (rmw_zenoh's first key chunk)"""
    node_name: str = "stereonav_bridge"
    snap_radius_m: float = SNAP_RADIUS_M
    camera_robots: tuple[str, ...] = ()
    """robots whose stereo camera publishes on ROS 2 (``services.ros2.camera``)"""
    camera_topics: CameraTopics = CameraTopics()

    def __post_init__(self) -> None:
        rmw.validate_domain(self.domain_id)
        if rm.ros_name(self.node_name) != self.node_name:
            raise rmw.RmwError(f"ROS node name {self.node_name!r}: letters, digits and _")
        if not self.snap_radius_m > 0:
            raise rmw.RmwError(f"snap radius {self.snap_radius_m} m: expected > 0")
        for robot in self.camera_robots:
            try:
                self.camera_topics.of(keys.validate_id(robot, "robot id"))
            except (keys.InvalidIdError, KeyError, IndexError) as e:
                raise rmw.RmwError(f"camera of {robot!r}: {e}") from None


class Ros2Bridge:
    """From bus samples to ROS 2 topics, and ROS 2 goal poses to the controller."""

    def __init__(self, session: zenoh.Session, ros: Ros2Settings) -> None:
        self.session, self.ros = session, ros
        self.node = RosNodeSession(session, ros.domain_id, ros.node_name)
        self._robots: dict[str, str] = {}  # ROS name -> robot id
        self._lock = threading.Lock()
        self.goals: queue.Queue[tuple[str, bytes]] = queue.Queue(GOAL_QUEUE)
        self.rejected: Counter[str] = Counter()
        """Dropped input per reason."""
        self._rejected_at: Counter[tuple[str, str]] = Counter()

    # robots --------------------------------------------------------------------------------

    def note_robot(self, robot_id: str) -> None:
        """A robot seen on the bus: its goal pose topic is announced once."""
        ns = rm.ros_name(robot_id)
        with self._lock:
            if self._robots.get(ns) == robot_id:
                return
            self._robots[ns] = robot_id
        self.node.announce_subscription(rm.robot_topic(robot_id, GOAL_POSE), rm.POSE_STAMPED)
        log.info("robot %s is /%s", robot_id, ns)

    def robot_of(self, ns: str) -> str | None:
        with self._lock:
            return self._robots.get(ns)

    def known_robots(self) -> list[str]:
        """The ROS names of the robots seen so far."""
        with self._lock:
            return sorted(self._robots)

    def reject(self, reason: str, where: object, message: str, *args: object) -> None:
        """Count and log (the first, the 100th, every 1000th of a reason on a key)."""
        with self._lock:
            self.rejected[reason] += 1
            if len(self._rejected_at) >= REJECTED_KEYS_MAX:  # keys come from the network
                self._rejected_at.clear()
            self._rejected_at[(reason, str(where))] += 1
            n = self._rejected_at[(reason, str(where))]
        if n in (1, 100) or n % 1000 == 0:
            log.warning(message + " (%d so far)", where, *args, n)

    # stereonav -> ROS 2 --------------------------------------------------------------------

    def _decode(self, sample: zenoh.Sample, expected: type) -> object | None:
        try:
            return decode(sample.payload.to_bytes(), expected=expected)
        except WireError as e:
            self.reject("bus", sample.key_expr, "dropping a message on %s: %s", e)
            return None

    def on_odometry(self, sample: zenoh.Sample) -> None:
        try:
            robot = keys.robot_id_from_odom_key(str(sample.key_expr))
        except keys.InvalidIdError:
            return
        odom = self._decode(sample, Odometry)
        if not isinstance(odom, Odometry):
            return
        self.note_robot(robot)
        self._publish(rm.odometry_topics(robot, odom))

    def _publish(self, messages: list[tuple[str, Any]]) -> None:
        for topic, msg in messages:
            self.node.publisher(topic, msg.__msgtype__).publish(msg)

    def on_step(self, sample: zenoh.Sample) -> None:
        report = self._decode(sample, NavigationStepReport)
        if not isinstance(report, NavigationStepReport):
            return
        if str(sample.key_expr) != keys.controller_step(report.robot_id):
            self.reject("bus", sample.key_expr, "dropping a message on %s: a step report of %s",
                         report.robot_id)
            return
        self._publish(rm.step_topics(report))

    def on_status(self, sample: zenoh.Sample) -> None:
        status = self._decode(sample, GoalStatus)
        if not isinstance(status, GoalStatus):
            return
        self._publish(rm.goal_topics(status))

    def on_base_token(self, sample: zenoh.Sample) -> None:
        """A base's readiness token: its instance is its robot's id."""
        if sample.kind != zenoh.SampleKind.PUT:
            return
        with contextlib.suppress(keys.InvalidIdError):
            self.note_robot(keys.validate_id(str(sample.key_expr).rsplit("/", 1)[-1]))

    # ROS 2 -> stereonav --------------------------------------------------------------------

    def on_goal_pose(self, sample: zenoh.Sample) -> None:
        """Queue a goal pose for :meth:`submit_goal` (never block a Zenoh callback)."""
        try:
            self.goals.put_nowait((str(sample.key_expr), sample.payload.to_bytes()))
        except queue.Full:
            self.reject("goal_queue", sample.key_expr,
                         "dropping a goal pose on %s: %d goals wait already", GOAL_QUEUE)

    def submit_goal(self, key: str, payload: bytes) -> GoalStatus | None:
        """The goal pose on ``key`` as a stereonav goal; None (logged) when it cannot be."""
        read = read_message(key, payload, rm.POSE_STAMPED, "a goal pose", self.reject)
        if read is None:
            return None
        topic, goal = read
        ns = topic.strip("/").split("/")[0]
        robot = self.robot_of(ns)
        try:
            if robot is None:
                raise GoalRejected(f"no robot is /{ns} (known: {self.known_robots()})")
            if goal.header.frame_id not in GOAL_FRAMES:
                raise GoalRejected(f"frame {goal.header.frame_id!r}: give goals in 'map'")
            nodes = self._map_nodes()
            snapped = snap_to_node(nodes, goal.pose.position.x, goal.pose.position.y,
                                   self.ros.snap_radius_m)
            status = request(self.session, keys.CONTROLLER_GOAL_SUBMIT,
                             GoalRequest(robot_id=robot, target_node=snapped.node_id),
                             GoalStatus, timeout_s=REQUEST_TIMEOUT_S)
        except (GoalRejected, ServiceError) as e:
            with self._lock:
                self.rejected["goal"] += 1  # each one logged: someone is waiting for it
            log.warning("cannot take the goal pose on %s: %s", topic, e)
            return None
        log.info("goal pose (%.2f, %.2f) m on %s -> node %d (%.2f m away): goal %s",
                 goal.pose.position.x, goal.pose.position.y, topic, snapped.node_id,
                 snapped.distance_m, status.goal_id)
        return status

    def _map_nodes(self) -> MapNodes:
        try:
            return request(self.session, keys.PLANNER_NODES, None, MapNodes,
                           timeout_s=REQUEST_TIMEOUT_S)
        except ServiceError as e:
            raise GoalRejected(f"no map from the planner: {e}") from None

    def close(self) -> None:
        self.node.close()


def run(settings: ServiceSettings, stop_event: threading.Event, *,
        ros: Ros2Settings | None = None) -> None:
    """Bridge the bus to ROS 2 domain ``ros.domain_id`` until ``stop_event`` is set."""
    ros = ros or Ros2Settings()
    with open_session(settings.bus) as session:
        bridge = Ros2Bridge(session, ros)
        subs = [
            session.declare_subscriber(keys.ROBOT_ODOM_ALL, bridge.on_odometry),
            session.declare_subscriber(keys.CONTROLLER_STEP_ALL, bridge.on_step),
            session.declare_subscriber(keys.CONTROLLER_STATUS_ALL, bridge.on_status),
            # any type on a goal_pose topic: another type than PoseStamped is logged
            session.declare_subscriber(rmw.every_robot_key_any_type(ros.domain_id, GOAL_POSE),
                                       bridge.on_goal_pose),
            session.liveliness().declare_subscriber(keys.service_alive_all("base"),
                                                    bridge.on_base_token, history=True),
        ]
        cameras = [RosStereoCamera(session, bridge.node, robot, ros.camera_topics,
                                   bridge.reject) for robot in ros.camera_robots]
        token = declare_service_token(session, "ros2", settings.instance)
        log.info("ros2 bridge: ROS domain %d, node /%s", ros.domain_id, ros.node_name)
        try:
            while not stop_event.is_set():
                try:
                    key, payload = bridge.goals.get(timeout=0.1)
                except queue.Empty:
                    continue
                bridge.submit_goal(key, payload)
        finally:
            token.undeclare()
            for sub in subs:
                sub.undeclare()
            for camera in cameras:
                camera.close()
            bridge.close()
            log.info("ros2 bridge stopped; dropped %s", dict(bridge.rejected))
