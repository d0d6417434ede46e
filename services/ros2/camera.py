"""A ROS 2 stereo camera as the camera of sensor mode images (issue #28 item 2, #24).

For each robot named in the bridge's ``camera_robots`` it subscribes, on rmw_zenoh's keys, to
the left and right ``sensor_msgs/Image`` and ``sensor_msgs/CameraInfo`` topics of a rectified
stereo driver (:class:`CameraTopics`, by default ``/<ns>/stereo/left/image_rect``,
``.../right/image_rect``, ``.../left/camera_info``, ``.../right/camera_info``), and

1. converts each image to 8-bit grey (``mono8`` as it is, ``rgb8``/``bgr8`` by OpenCV's
   weights; any other encoding is refused);
2. pairs left and right by their header stamps (at most ``STEREO_SYNC_TOLERANCE_S`` apart):
   an image waits for its partner among the other side's last few, and one that finds none
   is dropped with a log;
3. takes the rectified rig from the two CameraInfos' projection matrices P (3 × 4, row
   major): focal ``fx = P_left[0, 0]``, principal point ``P_left[0, 2]``, ``P_left[1, 2]``,
   baseline ``−P_right[0, 3] / P_right[0, 0]``, doffs ``P_right[0, 2] − P_left[0, 2]``; its
   calibration id is ``ros-`` and 12 hex digits of the rig's hash, answered on
   ``keys.camera_calibration`` as every camera does;
4. publishes each pair as a ``StereoFrame`` on ``keys.robot_stereo_frames``, which the front
   end service (frame source ``bus``) makes the robot's captures from.

Bad input — another type on a topic, CDR that does not decode, an encoding other than those,
an image whose data does not match its size, a pair out of sync, images before any
CameraInfo — is logged and dropped; the bridge keeps running.
"""

from __future__ import annotations

import hashlib
import logging
import queue
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import zenoh

from services.common.calibrations import to_message
from services.ros2.bridge import RosNodeSession, read_message
from shared.bus import keys
from shared.bus import rmw_zenoh as rmw
from shared.bus import ros2_messages as rm
from shared.bus.codec import FieldError, encode
from shared.bus.schemas import STEREO_SYNC_TOLERANCE_S, StereoFrame
from shared.method.stereo.rig import RigCalibration

log = logging.getLogger(__name__)

IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
PAIRING_DEPTH = 4  #: images of one side that wait for their partner
INBOX = 16  #: messages waiting for the camera's thread; more are dropped (logged)
_GREY = {"mono8": None, "rgb8": cv2.COLOR_RGB2GRAY, "bgr8": cv2.COLOR_BGR2GRAY}


class CameraInputError(ValueError):
    """A camera message that cannot be used: why, in words."""


@dataclass(frozen=True)
class CameraTopics:
    """The stereo driver's topics; ``{ns}`` is the robot's ROS name."""

    left_image: str = "/{ns}/stereo/left/image_rect"
    right_image: str = "/{ns}/stereo/right/image_rect"
    left_info: str = "/{ns}/stereo/left/camera_info"
    right_info: str = "/{ns}/stereo/right/camera_info"

    def of(self, robot_id: str) -> dict[str, str]:
        """side -> topic of ``robot_id`` (sides: left, right, left_info, right_info)."""
        ns = rm.ros_name(robot_id)
        out = {"left": self.left_image.format(ns=ns), "right": self.right_image.format(ns=ns),
               "left_info": self.left_info.format(ns=ns),
               "right_info": self.right_info.format(ns=ns)}
        for topic in out.values():
            if not topic.startswith("/") or "//" in topic or topic.endswith("/") or \
                    any(rm.ros_name(part) != part for part in topic.strip("/").split("/")):
                raise rmw.RmwError(f"ROS topic {topic!r}: /name/name..., each letters, digits "
                                   f"and _")
        return out


def stamp_s(header: Any) -> float:
    return float(header.stamp.sec) + float(header.stamp.nanosec) * 1e-9


def image_grey(msg: Any) -> np.ndarray:
    """A sensor_msgs/Image as (H, W) uint8 grey; CameraInputError saying why it cannot be."""
    if msg.encoding not in _GREY:
        raise CameraInputError(f"encoding {msg.encoding!r}: expected one of {', '.join(_GREY)}")
    channels = 1 if msg.encoding == "mono8" else 3
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if min(h, w) < 1 or step < w * channels or len(msg.data) != step * h:
        raise CameraInputError(f"a {w} x {h} {msg.encoding} image with step {step} and "
                               f"{len(msg.data)} bytes of data")
    rows = np.asarray(msg.data, np.uint8).reshape(h, step)[:, : w * channels]
    code = _GREY[msg.encoding]
    if code is None:
        return np.ascontiguousarray(rows)
    return cv2.cvtColor(np.ascontiguousarray(rows.reshape(h, w, 3)), code)


def rig_from_camera_info(left: Any, right: Any) -> RigCalibration:
    """The rectified rig of a stereo pair's two CameraInfos (their P matrices)."""
    p_l = np.asarray(left.p, np.float64).reshape(3, 4)
    p_r = np.asarray(right.p, np.float64).reshape(3, 4)
    if (left.width, left.height) != (right.width, right.height):
        raise CameraInputError(f"the left camera is {left.width} x {left.height} px, the "
                               f"right {right.width} x {right.height} px")
    if not (p_l[0, 0] > 0 and p_r[0, 0] > 0):
        raise CameraInputError("a CameraInfo without a projection matrix P (P[0, 0] is 0): "
                               "the camera is not calibrated")
    try:
        return RigCalibration(focal_px=float(p_l[0, 0]), cx_px=float(p_l[0, 2]),
                              cy_px=float(p_l[1, 2]),
                              baseline_m=float(-p_r[0, 3] / p_r[0, 0]),
                              doffs_px=float(p_r[0, 2] - p_l[0, 2]),
                              width_px=int(left.width), height_px=int(left.height))
    except ValueError as e:
        raise CameraInputError(f"the CameraInfos' P matrices are no stereo rig: {e}") from None


def rig_id(rig: RigCalibration) -> str:
    """``ros-`` + 12 hex digits of the rig's numbers: one id per calibration."""
    text = repr((rig.focal_px, rig.cx_px, rig.cy_px, rig.baseline_m, rig.doffs_px,
                 rig.width_px, rig.height_px))
    return "ros-" + hashlib.sha256(text.encode()).hexdigest()[:12]


class StereoPairer:
    """Left and right images paired by stamp: each waits among the last few of its side."""

    def __init__(self, tolerance_s: float = STEREO_SYNC_TOLERANCE_S,
                 depth: int = PAIRING_DEPTH) -> None:
        self.tolerance_s = tolerance_s
        self._waiting: dict[str, deque[tuple[float, np.ndarray]]] = {
            "left": deque(), "right": deque()}
        self.depth = depth

    def add(self, side: str, t_s: float, image: np.ndarray
            ) -> tuple[tuple[float, np.ndarray, float, np.ndarray] | None, list[str]]:
        """(left stamp, left, right stamp, right) once paired, else None; and the reasons
        of the images given up on meanwhile."""
        other = "right" if side == "left" else "left"
        dropped: list[str] = []
        candidates = self._waiting[other]
        best = min(range(len(candidates)), key=lambda i: abs(candidates[i][0] - t_s),
                   default=None)
        if best is not None and abs(candidates[best][0] - t_s) <= self.tolerance_s:
            t_o, image_o = candidates[best]
            for _ in range(best + 1):  # the partner, and the older ones that lost theirs
                t_old, _img = candidates.popleft()
                if t_old != t_o:
                    dropped.append(f"the {other} image at {t_old:.3f} s has no {side} partner")
            self._drop_older(side, t_s, dropped)
            pair = (t_s, image, t_o, image_o) if side == "left" else (t_o, image_o, t_s, image)
            return pair, dropped
        mine = self._waiting[side]
        mine.append((t_s, image))
        if len(mine) > self.depth:
            t_old, _img = mine.popleft()
            nearest = min((abs(t - t_old) for t, _ in candidates), default=None)
            dropped.append(f"the {side} image at {t_old:.3f} s has no {other} image within "
                           f"{self.tolerance_s * 1e3:.0f} ms" + (
                               f" (the nearest is {nearest * 1e3:.1f} ms apart): out of sync"
                               if nearest is not None else ""))
        return None, dropped

    def _drop_older(self, side: str, t_s: float, dropped: list[str]) -> None:
        mine = self._waiting[side]
        while mine and mine[0][0] < t_s:
            t_old, _img = mine.popleft()
            other = "right" if side == "left" else "left"
            dropped.append(f"the {side} image at {t_old:.3f} s has no {other} partner")


class RosStereoCamera:
    """One robot's ROS 2 stereo camera, republished as StereoFrames (see the module doc)."""

    def __init__(self, session: zenoh.Session, node: RosNodeSession, robot_id: str,
                 topics: CameraTopics, reject: Callable[..., None]) -> None:
        self.session, self.node, self.robot_id = session, node, robot_id
        self.topics = topics.of(robot_id)
        self._reject = reject  #: the bridge's count-and-log of bad input
        self._types = {side: rm.ros_type(CAMERA_INFO if side.endswith("info") else IMAGE)
                       for side in self.topics}
        self._inbox: queue.Queue[tuple[str, str, bytes]] = queue.Queue(INBOX)
        self._pairer = StereoPairer()
        self._info: dict[str, Any] = {}
        self._rig: tuple[str, RigCalibration] | None = None
        self._calib_servers: dict[str, Any] = {}
        self.frames = 0
        self._publisher = session.declare_publisher(keys.robot_stereo_frames(robot_id))
        self._subs = []
        for side, topic in self.topics.items():
            node.announce_subscription(topic, self._types[side].msgtype)
            self._subs.append(session.declare_subscriber(
                f"{node.domain_id}/{topic.strip('/')}/*/*",  # any type: a wrong one is logged
                self._listener(side)))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._work, name=f"ros-camera-{robot_id}",
                                        daemon=True)
        self._thread.start()
        log.info("camera of %s from ROS 2: %s", robot_id, ", ".join(self.topics.values()))

    def _listener(self, side: str) -> Callable[[zenoh.Sample], None]:
        return lambda sample: self._enqueue(side, sample)

    def _enqueue(self, side: str, sample: zenoh.Sample) -> None:
        """Queue for the camera's thread (never convert images in a Zenoh callback)."""
        try:
            self._inbox.put_nowait((side, str(sample.key_expr), sample.payload.to_bytes()))
        except queue.Full:
            self._reject("camera_queue", self.topics[side],
                         "dropping a camera message on %s: %d wait already", INBOX)

    def _work(self) -> None:
        while not self._stop.is_set():
            try:
                side, key, payload = self._inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            self.take(side, key, payload)

    def take(self, side: str, key: str, payload: bytes) -> StereoFrame | None:
        """One message of ``side`` on ``key``: the frame it completes, or None."""
        read = read_message(key, payload, self._types[side].msgtype, "a camera message",
                            self._reject)
        if read is None:
            return None
        topic, msg = read
        if side.endswith("info"):
            self._note_info(side, msg)
            return None
        try:
            grey = image_grey(msg)
        except CameraInputError as e:
            self._reject("image", topic, "dropping an image on %s: %s", e)
            return None
        pair, dropped = self._pairer.add(side, stamp_s(msg.header), grey)
        for reason in dropped:
            self._reject("sync", topic, "dropping an image on %s: %s", reason)
        return None if pair is None else self._publish(*pair)

    def _note_info(self, side: str, msg: Any) -> None:
        self._info[side] = msg
        if len(self._info) < 2:
            return
        try:
            rig = rig_from_camera_info(self._info["left_info"], self._info["right_info"])
        except CameraInputError as e:
            self._reject("camera_info", self.topics[side], "ignoring the camera info on %s: %s",
                         e)
            return
        calib_id = rig_id(rig)
        if self._rig is not None and self._rig[0] == calib_id:
            return
        self._rig = (calib_id, rig)
        if calib_id not in self._calib_servers:
            payload = encode(to_message(calib_id, rig))
            self._calib_servers[calib_id] = self.session.declare_queryable(
                keys.camera_calibration(calib_id),
                lambda query: query.reply(query.key_expr, payload))
        log.info("camera of %s: calibration %s, f %.1f px, baseline %.4f m, %d x %d px",
                 self.robot_id, calib_id, rig.focal_px, rig.baseline_m, rig.width_px,
                 rig.height_px)

    def _publish(self, t_left: float, left: np.ndarray, t_right: float, right: np.ndarray
                 ) -> StereoFrame | None:
        if self._rig is None:
            self._reject("camera_info", self.topics["left_info"],
                         "dropping a stereo pair: no camera info on %s yet (it holds the rig)")
            return None
        calib_id, rig = self._rig
        if left.shape != (rig.height_px, rig.width_px) or right.shape != left.shape:
            self._reject("image", self.topics["left"],
                         "dropping a stereo pair on %s: %s and %s px images, the camera info "
                         "says %d x %d", left.shape, right.shape, rig.width_px, rig.height_px)
            return None
        try:
            frame = StereoFrame(robot_id=self.robot_id, seq=self.frames, stamp_s=t_left,
                                right_stamp_s=t_right, calibration_id=calib_id, left=left,
                                right=right)
        except FieldError as e:
            self._reject("image", self.topics["left"], "dropping a stereo pair on %s: %s", e)
            return None
        self.frames += 1
        self._publisher.put(encode(frame))
        return frame

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        for sub in self._subs:
            sub.undeclare()
        for server in self._calib_servers.values():
            server.undeclare()
        self._publisher.undeclare()
