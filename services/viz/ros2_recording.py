"""A recording's ROS 2 twin (issue #28): the ros2 bridge's topics in an MCAP file of the
``ros2`` profile, which ROS 2 tools (``ros2 bag info``, rosbags) read.

Beside ``run.mcap`` (stereonav's bus and the Foxglove topics, schemas of their own) it writes
``run.ros2.mcap``: the profile ``ros2``, one ``ros2msg`` schema per type (the concatenated
definition rosbags generates) and ``cdr`` messages, on the topics the bridge publishes
(``shared.bus.ros2_messages``: ``/<ns>/odom``, ``/<ns>/pose``, ``/tf``, ``/<ns>/scene_lines``,
``/<ns>/cmd_vel``, ``/<ns>/goal_status``). A separate file because a ROS 2 reader refuses a
file whose other channels carry Foxglove's JSON and protobuf schemas.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any, BinaryIO

from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import Writer

from shared.bus import ros2_messages as rm
from shared.bus.schemas import GoalStatus, NavigationStepReport, Odometry

SUFFIX = ".ros2.mcap"


def ros2_path(recording: str | Path) -> Path:
    """``run.mcap`` -> ``run.ros2.mcap`` (beside it)."""
    path = Path(recording)
    return path.with_name(path.name.removesuffix(".mcap") + SUFFIX)


class Ros2Recording:
    """The ROS 2 messages of a recording's odometry, step reports and goal statuses."""

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        if path.exists():
            raise FileExistsError(f"{path} exists: choose another recording file")
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file: BinaryIO = open(path, "wb")  # noqa: SIM115 (closed by close())
        self._writer = Writer(self._file)
        self._writer.start(profile=Profile.ROS2, library="stereonav")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence = 0
        self._lock = threading.Lock()
        self.closed = False

    def _channel(self, topic: str, msgtype: str) -> int:
        if msgtype not in self._schemas:
            self._schemas[msgtype] = self._writer.register_schema(
                msgtype, SchemaEncoding.ROS2, rm.ros_type(msgtype).msgdef.encode())
        if topic not in self._channels:
            self._channels[topic] = self._writer.register_channel(
                topic, MessageEncoding.CDR, self._schemas[msgtype])
        return self._channels[topic]

    def write(self, messages: list[tuple[str, Any]], time_ns: int) -> None:
        with self._lock:
            if self.closed:
                return
            for topic, msg in messages:
                self._sequence += 1
                self._writer.add_message(self._channel(topic, msg.__msgtype__), time_ns,
                                         rm.serialize(msg), time_ns, self._sequence)

    def odometry(self, robot_id: str, odom: Odometry, time_ns: int) -> None:
        self.write(rm.odometry_topics(robot_id, odom), time_ns)

    def step(self, report: NavigationStepReport, time_ns: int) -> None:
        self.write(rm.step_topics(report), time_ns)

    def goal(self, status: GoalStatus, time_ns: int) -> None:
        self.write(rm.goal_topics(status), time_ns)

    def close(self) -> None:
        with self._lock:
            if not self.closed:
                self.closed = True
                self._writer.finish()
                self._file.close()
