"""From bus messages to Foxglove channels: what the viz service and the recordings share.

:class:`FoxgloveBridge` owns the Foxglove channels of one ``foxglove.Context`` (the topics of
:mod:`services.viz.foxglove_messages`, plus ``/robots/<id>/estimates`` and ``/goals`` as
JSON). :class:`BusDispatcher` takes one bus sample (key, payload, log time), records it raw
when a :class:`~services.viz.recording.BusRecorder` is given, decodes it by its key and hands
it to the bridge. The live service feeds it from Zenoh; ``stereonav eval --mcap`` feeds it
the in-process runner's messages. A payload that does not decode is counted and skipped.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import foxglove
import numpy as np
from foxglove.channels import (
    CompressedImageChannel,
    FrameTransformChannel,
    ImageAnnotationsChannel,
    PoseInFrameChannel,
    SceneUpdateChannel,
)

from services.common.model_overlay import aligned_model_lines
from services.viz import foxglove_messages as fm
from services.viz.format import KIND_PUT
from services.viz.recording import BusRecorder
from services.viz.ros2_recording import Ros2Recording
from shared.bus import keys
from shared.bus.codec import Message, WireError, decode
from shared.bus.schemas import (
    GoalStatus,
    MapNodes,
    NavigationStepReport,
    Odometry,
    StereoFrame,
    TruthPose,
)

log = logging.getLogger(__name__)

_NUMBER = {"type": "number"}
ESTIMATES_SCHEMA = {
    "title": "stereonav.estimates", "type": "object",
    "description": "one control step: the three estimates and control signals (paper §3.2)",
    "properties": {
        "goal_id": {"type": "string"}, "node": {"type": "integer"},
        "view": {"type": "integer"}, "step": {"type": "integer"},
        "trusted": {"type": "boolean"}, "reached": {"type": "boolean"},
        "scale_error": {**_NUMBER, "description": "a_p - 1 (-> U_X)"},
        "out_of_plane_deg": {**_NUMBER, "description": "out-of-plane angle (-> U_Y)"},
        "position_error_px": {**_NUMBER, "description": "x_m - x_s (-> U_theta)"},
        "u_x_mps": _NUMBER, "u_y_mps": _NUMBER, "u_theta_radps": _NUMBER,
        "confidence": _NUMBER,
    },
}
GOALS_SCHEMA = {
    "title": "stereonav.goal_status", "type": "object",
    "description": "a goal and its feedback, as the controller publishes it",
    "properties": {
        "goal_id": {"type": "string"}, "robot_id": {"type": "string"},
        "state": {"type": "string"}, "target_node": {"type": "integer"},
        "current_node": {"type": ["integer", "null"]},
        "next_node": {"type": ["integer", "null"]},
        "nodes_remaining": {"type": ["integer", "null"]},
        "distance_remaining_m": {"type": ["number", "null"]},
        "eta_s": {"type": ["number", "null"]},
        "path_nodes": {"type": "array", "items": {"type": "integer"}},
        "residuals": {"type": "array"}, "error": {"type": ["object", "null"]},
    },
}


def _finite(x: float) -> float | None:
    """JSON has no NaN: a non-finite estimate is sent as null."""
    return float(x) if math.isfinite(x) else None


def estimates_json(r: NavigationStepReport) -> dict[str, Any]:
    return {
        "goal_id": r.goal_id, "node": r.node_id, "view": r.view, "step": r.step,
        "trusted": r.trusted, "reached": r.reached,
        "scale_error": _finite(r.scale_error), "out_of_plane_deg": _finite(r.out_of_plane_deg),
        "position_error_px": _finite(r.position_error_px),
        "u_x_mps": r.u_x_mps, "u_y_mps": r.u_y_mps, "u_theta_radps": r.u_theta_radps,
        "confidence": _finite(r.confidence),
    }


def goal_json(g: GoalStatus) -> dict[str, Any]:
    return {
        "goal_id": g.goal_id, "robot_id": g.robot_id, "state": g.state,
        "target_node": g.target_node, "current_node": g.current_node,
        "next_node": g.next_node, "nodes_remaining": g.nodes_remaining,
        "distance_remaining_m": g.distance_remaining_m, "eta_s": g.eta_s,
        "path_nodes": list(g.path_nodes),
        "residuals": [{"node": r.node, "dx_cm": r.dx_cm, "dy_cm": r.dy_cm,
                       "dtheta_deg": r.dtheta_deg} for r in g.residuals],
        "error": None if g.error is None else {"code": g.error.code,
                                               "message": g.error.message},
    }


@dataclass(frozen=True)
class RobotChannels:
    pose: PoseInFrameChannel
    pose_true: PoseInFrameChannel
    camera: CompressedImageChannel
    scene: ImageAnnotationsChannel
    match: ImageAnnotationsChannel
    estimates: foxglove.Channel


def robot_topics(robot_id: str) -> dict[str, str]:
    """The Foxglove topics of one robot, by the field names of RobotChannels."""
    base = f"/robots/{keys.validate_id(robot_id, 'robot id')}"
    return {"pose": f"{base}/pose", "pose_true": f"{base}/pose_true",
            "camera": f"{base}/camera", "scene": f"{base}/scene", "match": f"{base}/match",
            "estimates": f"{base}/estimates"}


class FoxgloveBridge:
    """The Foxglove channels of ``context`` and what each bus message becomes on them."""

    MAP, WORLD, TF, GOALS = "/map", "/world", "/tf", "/goals"

    def __init__(self, context: foxglove.Context) -> None:
        self._ctx = context
        self._lock = threading.Lock()
        self.map_ch = SceneUpdateChannel(self.MAP, context=context)
        self.world_ch = SceneUpdateChannel(self.WORLD, context=context)
        self.tf_ch = FrameTransformChannel(self.TF, context=context)
        self.goals_ch = foxglove.Channel(self.GOALS, schema=GOALS_SCHEMA, context=context)
        self._robots: dict[str, RobotChannels] = {}
        self._map: fm.SceneUpdate | None = None
        self._world: fm.SceneUpdate | None = None
        #: robots whose camera frames come on the bus: their camera shows those, not black
        self._imaged: set[str] = set()

    # static scenes ---------------------------------------------------------------------------

    def set_map(self, nodes: MapNodes, walls_m: np.ndarray, world_segments_m: np.ndarray | None,
                time_ns: int) -> None:
        """Take the map (and the world, when known) and publish both once."""
        self._map = fm.map_scene(nodes, walls_m, time_ns)
        self._world = (fm.world_scene(world_segments_m, time_ns)
                       if world_segments_m is not None and len(world_segments_m) else None)
        self.publish_map(time_ns)
        self.publish_world(time_ns)

    @property
    def has_map(self) -> bool:
        return self._map is not None

    def publish_map(self, time_ns: int) -> None:
        if self._map is not None:
            self.map_ch.log(self._map, log_time=time_ns)

    def publish_world(self, time_ns: int) -> None:
        if self._world is not None:
            self.world_ch.log(self._world, log_time=time_ns)

    # per robot -------------------------------------------------------------------------------

    def robot(self, robot_id: str) -> RobotChannels:
        """The robot's channels, created (and so advertised) when it is first seen."""
        with self._lock:
            ch = self._robots.get(robot_id)
            if ch is None:
                t = robot_topics(robot_id)
                ch = RobotChannels(
                    pose=PoseInFrameChannel(t["pose"], context=self._ctx),
                    pose_true=PoseInFrameChannel(t["pose_true"], context=self._ctx),
                    camera=CompressedImageChannel(t["camera"], context=self._ctx),
                    scene=ImageAnnotationsChannel(t["scene"], context=self._ctx),
                    match=ImageAnnotationsChannel(t["match"], context=self._ctx),
                    estimates=foxglove.Channel(t["estimates"], schema=ESTIMATES_SCHEMA,
                                               context=self._ctx),
                )
                self._robots[robot_id] = ch
            return ch

    def odometry(self, robot_id: str, odom: Odometry, time_ns: int) -> None:
        ch = self.robot(robot_id)
        self.tf_ch.log(fm.frame_transform(robot_id, odom.x_m, odom.y_m, odom.theta_rad,
                                          time_ns), log_time=time_ns)
        ch.pose.log(fm.pose_in_frame(odom.x_m, odom.y_m, odom.theta_rad, time_ns),
                    log_time=time_ns)

    def truth(self, robot_id: str, truth: TruthPose, time_ns: int) -> None:
        ch = self.robot(robot_id)
        self.tf_ch.log(fm.frame_transform(f"{robot_id}/true", truth.x_m, truth.y_m,
                                          truth.theta_rad, time_ns), log_time=time_ns)
        ch.pose_true.log(fm.pose_in_frame(truth.x_m, truth.y_m, truth.theta_rad, time_ns),
                         log_time=time_ns)

    def step(self, report: NavigationStepReport, model_segments_m: np.ndarray | None,
             time_ns: int) -> None:
        """The scene, the model over it at the step's alignment, and the estimates."""
        ch = self.robot(report.robot_id)
        ch.estimates.log(estimates_json(report), log_time=time_ns)
        with self._lock:
            imaged = report.robot_id in self._imaged
        if not imaged and ch.camera.has_sinks():
            ch.camera.log(fm.blank_camera(f"{report.robot_id}/camera", time_ns),
                          log_time=time_ns)
        if ch.scene.has_sinks():
            label = (f"node {report.node_id} view {report.view} step {report.step}: "
                     f"{len(report.scene_lines_px)} scene lines")
            ch.scene.log(fm.lines_annotation(report.scene_lines_px, fm.SCENE_BLUE, time_ns,
                                             label), log_time=time_ns)
        if ch.match.has_sinks():  # the reprojection is the one costly message: only if seen
            lines = (aligned_model_lines(model_segments_m, report)
                     if model_segments_m is not None else np.zeros((0, 4)))
            label = (f"model {report.node_id}/{report.view} at {report.angle_deg:+.1f} deg, "
                     f"scale {report.scale:.3f}" + ("" if report.trusted else " (untrusted)"))
            ch.match.log(fm.lines_annotation(lines, fm.MODEL_RED, time_ns, label, 1.5),
                         log_time=time_ns)

    def frame(self, frame: StereoFrame, time_ns: int) -> None:
        """A stereo frame of the robot's camera: its left image, under the annotations."""
        ch = self.robot(frame.robot_id)
        with self._lock:
            self._imaged.add(frame.robot_id)
        if ch.camera.has_sinks():  # a PNG a frame: only while someone looks
            ch.camera.log(fm.camera_image(f"{frame.robot_id}/camera", frame.left, time_ns),
                          log_time=time_ns)

    def goal(self, status: GoalStatus, time_ns: int) -> None:
        self.goals_ch.log(goal_json(status), log_time=time_ns)


ModelLookup = Callable[[int, int], "np.ndarray | None"]
"""(node id, view) -> the stored model's segments (N, 2, 3) m, or None when unknown."""


class BusDispatcher:
    """One bus sample at a time: record it raw, decode it by its key, show it."""

    def __init__(self, bridge: FoxgloveBridge, models: ModelLookup,
                 recorder: BusRecorder | None = None, ros2: Ros2Recording | None = None
                 ) -> None:
        self.bridge, self._models, self.recorder = bridge, models, recorder
        self.ros2 = ros2  #: the recording's ROS 2 twin (issue #28), if one is written
        self.rejected: Counter[str] = Counter()
        self.handled: Counter[str] = Counter()

    def _decode(self, key: str, payload: bytes, expected: type[Message]) -> Any:
        try:
            return decode(payload, expected=expected)
        except WireError as e:
            self.rejected[key] += 1
            if self.rejected[key] in (1, 100):
                log.warning("skipping a payload on %s that does not decode: %s", key, e)
            return None

    def dispatch(self, key: str, payload: bytes, time_ns: int, kind: str = KIND_PUT) -> None:
        if self.recorder is not None:
            self.recorder.record(key, payload, time_ns, kind)
        if kind != KIND_PUT:
            return
        parts = key.split("/")
        kind_of = _stream_kind(parts)
        if kind_of is None:
            return
        msg = self._decode(key, payload, _STREAM_TYPES[kind_of])
        if msg is None:
            return
        self.handled[kind_of] += 1
        if kind_of == "odom":
            self.bridge.odometry(parts[2], msg, time_ns)
            if self.ros2 is not None:
                self.ros2.odometry(parts[2], msg, time_ns)
        elif kind_of == "truth":
            self.bridge.truth(parts[2], msg, time_ns)
        elif kind_of == "step":
            if msg.robot_id != parts[3]:
                self.rejected[key] += 1
                return
            self.bridge.step(msg, self._models(msg.node_id, msg.view), time_ns)
            if self.ros2 is not None:
                self.ros2.step(msg, time_ns)
        elif kind_of == "frame":
            if msg.robot_id != parts[2]:
                self.rejected[key] += 1
                return
            self.bridge.frame(msg, time_ns)
        elif kind_of == "status":
            self.bridge.goal(msg, time_ns)
            if self.ros2 is not None:
                self.ros2.goal(msg, time_ns)


_STREAM_TYPES: dict[str, type[Message]] = {
    "odom": Odometry, "truth": TruthPose, "step": NavigationStepReport, "status": GoalStatus,
    "frame": StereoFrame,
}

#: the subscriptions the live view needs (a recording subscribes to every key instead)
VIEW_KEYS = (keys.ROBOT_ODOM_ALL, keys.SIM_TRUTH_ALL, keys.CONTROLLER_STEP_ALL,
             keys.CONTROLLER_STATUS_ALL, keys.ROBOT_STEREO_FRAMES_ALL)


def _stream_kind(parts: list[str]) -> str | None:
    """Which stream a key (split at '/') is, or None; ids are validated."""
    try:
        if len(parts) == 5 and parts[:2] == [keys.ROOT, "robot"] and parts[3:] == ["base",
                                                                                   "odom"]:
            keys.validate_id(parts[2])
            return "odom"
        if len(parts) == 5 and parts[:2] == [keys.ROOT, "robot"] and parts[3:] == ["camera",
                                                                                   "stereo"]:
            keys.validate_id(parts[2])
            return "frame"
        if len(parts) == 4 and parts[:2] == [keys.ROOT, "sim"] and parts[3] == "truth":
            keys.validate_id(parts[2])
            return "truth"
        if len(parts) == 4 and parts[:3] == [keys.ROOT, "controller", "step"]:
            keys.validate_id(parts[3])
            return "step"
        if len(parts) == 4 and parts[:3] == [keys.ROOT, "controller", "status"]:
            return "status"
    except keys.InvalidIdError:
        return None
    return None
