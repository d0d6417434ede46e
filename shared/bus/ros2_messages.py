"""stereonav's bus messages as ROS 2 messages (DESIGN §13): types, names, CDR.

The ROS 2 types come from ``rosbags``' Jazzy type store, so the type names, the message
definitions and the RIHS01 type hashes are computed from the interface definitions, never
typed in. Each ``*_msg`` function builds one ROS 2 message (a rosbags dataclass) from
stereonav values; :func:`serialize` makes its CDR bytes (little endian, with the 4-byte
encapsulation header ``00 01 00 00``) and :func:`deserialize` reads them back, raising
:class:`RosDecodeError` on bytes that are not a message of that type.

Frames: ``map`` is the map's frame (the frame of node poses and of odometry in a known
frame); each robot has ``<ns>/odom`` (its odometry frame, the same as ``map`` unless the
base starts in an unknown frame), ``<ns>/base_link`` and ``<ns>/scene``, where ``<ns>`` is the
robot's ROS name (:func:`ros_name`). Scene lines are image lines in pixels; in ``<ns>/scene``
one pixel is one millimetre, x to the right and y up (the image's v axis flipped).
"""

from __future__ import annotations

import math
import re
import uuid
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from shared.bus.schemas import GoalStatus, NavigationStepReport, Odometry

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
"""The ROS 2 interface definitions every type here comes from (Jazzy: the first
distribution whose rmw_zenoh is released, with RIHS01 type hashes)."""

ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
GOAL_STATUS_ARRAY = "action_msgs/msg/GoalStatusArray"
TWIST = "geometry_msgs/msg/Twist"

CDR_LE_HEADER = b"\x00\x01\x00\x00"  #: the encapsulation header of little-endian CDR
MAP_FRAME = "map"
SCENE_M_PER_PX = 1e-3  #: scene lines in the ``<ns>/scene`` frame: one pixel is one mm [m/px]
SCENE_LINE_WIDTH_M = 2e-3  #: the scene markers' line width [m]

#: a stereonav mission state -> action_msgs/GoalStatus's status (what a ROS 2 client reads)
GOAL_STATUS_CODE = {"queued": 1, "active": 2, "paused": 1, "succeeded": 4, "failed": 6,
                    "canceled": 5}
#: the namespace the goal UUIDs are derived in (uuid5 of the goal id), so a goal keeps its UUID
GOAL_UUID_NAMESPACE = uuid.UUID("5f6b3a8e-2c43-4d39-9b8e-6e0c2f1a7d54")

_NOT_NAME = re.compile(r"[^A-Za-z0-9_]")


class RosDecodeError(ValueError):
    """Bytes that are not a CDR message of the expected ROS 2 type."""


@dataclass(frozen=True)
class RosType:
    """A ROS 2 message type as rmw_zenoh names it on the wire."""

    msgtype: str
    """``pkg/msg/Name``, as in a ``.msg`` file's path and in rosbags"""
    dds_name: str
    """``pkg::msg::dds_::Name_``: the type name in rmw_zenoh's keys and tokens"""
    type_hash: str
    """``RIHS01_<sha256 hex>`` of the type description (REP 2011)"""
    msgdef: str
    """the concatenated ``.msg`` definition (MCAP's ``ros2msg`` schema encoding)"""


@cache
def ros_type(msgtype: str) -> RosType:
    """The wire names of ``msgtype`` (``pkg/msg/Name``), computed from its definition."""
    if msgtype not in TYPESTORE.types:
        raise KeyError(f"unknown ROS 2 message type {msgtype!r}")
    pkg, kind, name = msgtype.split("/")
    msgdef, _ = TYPESTORE.generate_msgdef(msgtype, ros_version=2)
    return RosType(msgtype, f"{pkg}::{kind}::dds_::{name}_", TYPESTORE.hash_rihs01(msgtype),
                   msgdef)


def ros_name(robot_id: str) -> str:
    """A robot id as a ROS 2 name token: ``robot-1`` -> ``robot_1``.

    ROS names allow letters, digits and ``_`` and do not start with a digit; a stereonav id
    may also hold ``-`` and ``.``, which become ``_``."""
    name = _NOT_NAME.sub("_", robot_id)
    return f"r_{name}" if not name or name[0].isdigit() else name


# --- building messages ----------------------------------------------------------------------


def default_message(msgtype: str, **fields: Any) -> Any:
    """A ``msgtype`` message with every field zero or empty, except ``fields``."""
    _, fielddefs = TYPESTORE.fielddefs[msgtype]
    values = {name: _default_value(desc) for name, desc in fielddefs if name not in fields}
    return TYPESTORE.types[msgtype](**values, **fields)


def _default_value(desc: tuple) -> Any:
    node, detail = desc
    if node == Nodetype.BASE:
        base = detail[0]
        return "" if base in ("string", "wstring") else False if base == "bool" else (
            0.0 if base.startswith("float") else 0)
    if node == Nodetype.NAME:
        return default_message(detail)
    (sub_node, sub_detail), length = detail
    if sub_node == Nodetype.BASE and sub_detail[0] not in ("string", "wstring"):
        dtype = np.bool_ if sub_detail[0] == "bool" else np.dtype(sub_detail[0].replace(
            "byte", "uint8").replace("char", "uint8"))
        return np.zeros(length if node == Nodetype.ARRAY else 0, dtype=dtype)
    if node == Nodetype.ARRAY:
        return [_default_value((sub_node, sub_detail)) for _ in range(length)]
    return []


def _msg(msgtype: str, **fields: Any) -> Any:
    return default_message(msgtype, **fields)


def stamp(time_s: float) -> Any:
    """builtin_interfaces/Time of ``time_s`` (simulated or wall seconds, >= 0)."""
    ns = max(0, round(time_s * 1e9))
    return _msg("builtin_interfaces/msg/Time", sec=ns // 1_000_000_000,
                nanosec=ns % 1_000_000_000)


def header(time_s: float, frame_id: str) -> Any:
    return _msg("std_msgs/msg/Header", stamp=stamp(time_s), frame_id=frame_id)


def quaternion_z(theta_rad: float) -> Any:
    """The rotation by ``theta_rad`` about z (a heading in the floor plane)."""
    return _msg("geometry_msgs/msg/Quaternion", z=math.sin(theta_rad / 2),
                w=math.cos(theta_rad / 2))


def yaw_rad(q: Any) -> float:
    """The heading of a quaternion about z (its roll and pitch ignored) [rad]."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def pose(x_m: float, y_m: float, theta_rad: float) -> Any:
    return _msg("geometry_msgs/msg/Pose", position=_msg("geometry_msgs/msg/Point", x=x_m, y=y_m),
                orientation=quaternion_z(theta_rad))


def frames(robot_id: str) -> tuple[str, str]:
    """(odometry frame, body frame) of a robot: ``<ns>/odom``, ``<ns>/base_link``."""
    ns = ros_name(robot_id)
    return f"{ns}/odom", f"{ns}/base_link"


def odometry_msg(robot_id: str, odom: Odometry) -> Any:
    """nav_msgs/Odometry: the base's pose in ``<ns>/odom`` (no twist or covariance known)."""
    odom_frame, body = frames(robot_id)
    return _msg(ODOMETRY, header=header(odom.stamp_s, odom_frame), child_frame_id=body,
                pose=_msg("geometry_msgs/msg/PoseWithCovariance",
                          pose=pose(odom.x_m, odom.y_m, odom.theta_rad)))


def estimated_pose_msg(odom: Odometry) -> Any:
    """geometry_msgs/PoseStamped in ``map``: where the robot believes it is."""
    return _msg(POSE_STAMPED, header=header(odom.stamp_s, MAP_FRAME),
                pose=pose(odom.x_m, odom.y_m, odom.theta_rad))


def _transform(time_s: float, parent: str, child: str, x_m: float, y_m: float,
               theta_rad: float) -> Any:
    return _msg("geometry_msgs/msg/TransformStamped", header=header(time_s, parent),
                child_frame_id=child, transform=_msg(
                    "geometry_msgs/msg/Transform",
                    translation=_msg("geometry_msgs/msg/Vector3", x=x_m, y=y_m),
                    rotation=quaternion_z(theta_rad)))


def tf_msg(robot_id: str, odom: Odometry) -> Any:
    """tf2_msgs/TFMessage: ``<ns>/odom -> <ns>/base_link``, and ``map -> <ns>/odom``
    (identity) while the odometry is in the map's frame."""
    odom_frame, body = frames(robot_id)
    transforms = [_transform(odom.stamp_s, odom_frame, body, odom.x_m, odom.y_m,
                             odom.theta_rad)]
    if not odom.frame_unknown:
        transforms.insert(0, _transform(odom.stamp_s, MAP_FRAME, odom_frame, 0.0, 0.0, 0.0))
    return _msg(TF_MESSAGE, transforms=transforms)


def scene_markers_msg(report: NavigationStepReport) -> Any:
    """visualization_msgs/MarkerArray: the step's scene lines as one LINE_LIST in
    ``<ns>/scene`` (see the module docstring for its units)."""
    lines = np.asarray(report.scene_lines_px, dtype=np.float64).reshape(-1, 4)
    point = TYPESTORE.types["geometry_msgs/msg/Point"]
    points = [point(x=float(u) * SCENE_M_PER_PX, y=-float(v) * SCENE_M_PER_PX, z=0.0)
              for u, v in lines.reshape(-1, 2)]
    marker = _msg("visualization_msgs/msg/Marker",
                  header=header(report.stamp_s, f"{ros_name(report.robot_id)}/scene"),
                  ns="scene_lines", id=0, type=5, action=0,  # LINE_LIST, ADD
                  pose=pose(0.0, 0.0, 0.0),
                  scale=_msg("geometry_msgs/msg/Vector3", x=SCENE_LINE_WIDTH_M),
                  color=_msg("std_msgs/msg/ColorRGBA", r=0.25, g=0.5, b=1.0, a=1.0),
                  points=points)
    return _msg(MARKER_ARRAY, markers=[marker])


def cmd_vel_msg(report: NavigationStepReport) -> Any:
    """geometry_msgs/Twist: the step's velocity command in the robot's body frame."""
    return _msg(TWIST, linear=_msg("geometry_msgs/msg/Vector3", x=report.u_x_mps,
                                   y=report.u_y_mps),
                angular=_msg("geometry_msgs/msg/Vector3", z=report.u_theta_radps))


def goal_uuid(goal_id: str) -> bytes:
    """The 16-byte UUID a goal has in action_msgs (uuid5 of its id: stable across messages)."""
    return uuid.uuid5(GOAL_UUID_NAMESPACE, goal_id).bytes


def goal_status_msg(status: GoalStatus) -> Any:
    """action_msgs/GoalStatusArray with the one goal (the topic carries a robot's goals)."""
    info = _msg("action_msgs/msg/GoalInfo",
                goal_id=_msg("unique_identifier_msgs/msg/UUID",
                             uuid=np.frombuffer(goal_uuid(status.goal_id), np.uint8).copy()),
                stamp=stamp(status.created_at_s))
    return _msg(GOAL_STATUS_ARRAY, status_list=[_msg(
        "action_msgs/msg/GoalStatus", goal_info=info,
        status=GOAL_STATUS_CODE.get(status.state, 0))])


# --- what each bus message becomes: (ROS 2 topic, message) ----------------------------------

TF_TOPIC = "/tf"


def robot_topic(robot_id: str, leaf: str) -> str:
    """``/<ns>/<leaf>``: a topic of the robot's namespace."""
    return f"/{ros_name(robot_id)}/{leaf}"


def odometry_topics(robot_id: str, odom: Odometry) -> list[tuple[str, Any]]:
    """``/<ns>/odom``, ``/tf`` and, in the map's frame, ``/<ns>/pose``."""
    out = [(robot_topic(robot_id, "odom"), odometry_msg(robot_id, odom)),
           (TF_TOPIC, tf_msg(robot_id, odom))]
    if not odom.frame_unknown:
        out.append((robot_topic(robot_id, "pose"), estimated_pose_msg(odom)))
    return out


def step_topics(report: NavigationStepReport) -> list[tuple[str, Any]]:
    """``/<ns>/scene_lines`` and ``/<ns>/cmd_vel`` of one control step."""
    return [(robot_topic(report.robot_id, "scene_lines"), scene_markers_msg(report)),
            (robot_topic(report.robot_id, "cmd_vel"), cmd_vel_msg(report))]


def goal_topics(status: GoalStatus) -> list[tuple[str, Any]]:
    """``/<ns>/goal_status`` of one goal's change."""
    return [(robot_topic(status.robot_id, "goal_status"), goal_status_msg(status))]


# --- CDR ------------------------------------------------------------------------------------


def serialize(msg: Any) -> bytes:
    """CDR bytes of a rosbags message (its type is the message's own)."""
    return bytes(TYPESTORE.serialize_cdr(msg, msg.__msgtype__))


def deserialize(data: bytes, msgtype: str) -> Any:
    """The ``msgtype`` message in ``data``; RosDecodeError when it is not one (another
    type's bytes, truncated or with bytes left over: rosbags checks the size)."""
    if data[:4] != CDR_LE_HEADER:
        raise RosDecodeError(f"not a little-endian CDR message: header {data[:4].hex()!r}")
    try:
        return TYPESTORE.deserialize_cdr(data, msgtype)
    except (SerdeError, ValueError, TypeError, IndexError, KeyError, OverflowError,
            UnicodeDecodeError) as e:
        raise RosDecodeError(f"not a CDR {msgtype}: {e}") from None
