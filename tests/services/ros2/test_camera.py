"""A ROS 2 stereo camera as the camera of sensor mode images (issue #28 item 2).

The camera is played by the test: sensor_msgs/Image and sensor_msgs/CameraInfo built and
serialised by rosbags (the test's own type store), put on the rmw_zenoh keys of
``/robot_1/stereo/...`` with zenoh-ext attachments, as a ROS 2 stereo driver on rmw_zenoh
would send them. The bridge pairs and converts them into StereoFrames and the front end
service (frame source bus) makes the robot's captures from them: the scene and the model are
the front end's on the same pixels with the rig of the P matrices. Bad input is logged and
dropped and the bridge goes on.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Iterator

import cv2
import numpy as np
import pytest
import zenoh
import zenoh.ext as zext
from rosbags.typesys import Stores, get_typestore

from services import frontend, ros2
from services.common import ServiceError, request
from services.frontend import FrontEndSettings
from services.ros2 import Ros2Settings
from shared.bus import keys
from shared.bus.codec import decode
from shared.bus.schemas import CameraCalibration, CaptureReply, CaptureRequest, StereoFrame
from shared.bus.session import Router
from shared.method.stereo import RigCalibration, stereo_edges
from tests.services.frontend.test_frontend import _boards
from tests.support.service_harness import running, settings_for
from tests.support.wait import wait_until

ROS = get_typestore(Stores.ROS2_JAZZY)
T = ROS.types
IMAGE, INFO = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo"
F_PX, CX, CY, B_M = 500.0, 320.0, 240.0, 0.12


def key(topic: str, msgtype: str) -> str:
    pkg, _, name = msgtype.split("/")
    return f"0/{topic.strip('/')}/{pkg}::msg::dds_::{name}_/{ROS.hash_rihs01(msgtype)}"


LEFT = key("/robot_1/stereo/left/image_rect", IMAGE)
RIGHT = key("/robot_1/stereo/right/image_rect", IMAGE)
LEFT_INFO = key("/robot_1/stereo/left/camera_info", INFO)
RIGHT_INFO = key("/robot_1/stereo/right/camera_info", INFO)


def header(t_s: float, frame: str) -> object:
    ns = round(t_s * 1e9)
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
        sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=frame)


def image_cdr(grey: np.ndarray, t_s: float, encoding: str = "mono8") -> bytes:
    data = {"mono8": grey, "rgb8": cv2.cvtColor(grey, cv2.COLOR_GRAY2RGB),
            "bgr8": cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR),
            "mono16": grey.astype(np.uint16)}[encoding]
    h, w = grey.shape
    msg = T[IMAGE](header=header(t_s, "stereo_left"), height=h, width=w, encoding=encoding,
                   is_bigendian=0, step=data.strides[0],
                   data=np.frombuffer(data.tobytes(), np.uint8))
    return bytes(ROS.serialize_cdr(msg, IMAGE))


def info_cdr(right: bool) -> bytes:
    tx = -F_PX * B_M if right else 0.0  # P[0, 3] = -fx * B for the right camera (REP 104)
    msg = T[INFO](
        header=header(0.0, "stereo_right" if right else "stereo_left"), height=480, width=640,
        distortion_model="plumb_bob", d=np.zeros(5), k=np.array([F_PX, 0, CX, 0, F_PX, CY, 0, 0, 1.0]),
        r=np.eye(3).ravel(), p=np.array([F_PX, 0, CX, tx, 0, F_PX, CY, 0, 0, 0, 1, 0.0]),
        binning_x=0, binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                  do_rectify=False))
    return bytes(ROS.serialize_cdr(msg, INFO))


class Camera:
    """The test's ROS 2 stereo driver: puts rosbags' CDR on rmw_zenoh keys."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session, self.seq = session, 0

    def put(self, k: str, payload: bytes) -> None:
        self.seq += 1
        att = zext.z_serialize((zext.Int64(self.seq), zext.Int64(time.time_ns()), bytes(16)))
        # a test's every message must arrive: wait for room rather than drop a large one
        self.session.put(k, payload, attachment=att,
                         congestion_control=zenoh.CongestionControl.BLOCK)

    def infos(self) -> None:
        self.put(LEFT_INFO, info_cdr(False))
        self.put(RIGHT_INFO, info_cdr(True))

    def pair(self, left: np.ndarray, right: np.ndarray, t_s: float, *,
             right_t_s: float | None = None, encoding: str = "mono8") -> None:
        self.put(LEFT, image_cdr(left, t_s))
        self.put(RIGHT, image_cdr(right, t_s if right_t_s is None else right_t_s, encoding))


@pytest.fixture
def system(router: Router, session: zenoh.Session) -> Iterator[Camera]:
    ros = Ros2Settings(camera_robots=("robot-1",))
    with running(session, ros2.run, settings_for(router, "ros2"), ros=ros), \
            running(session, frontend.run, settings_for(router, "frontend", instance="robot-1"),
                    fe=FrontEndSettings(source="bus")):
        camera = Camera(session)
        _wait_subscribed(session)
        yield camera


def _wait_subscribed(session: zenoh.Session) -> None:
    """Until the bridge announces its subscription to the right camera_info topic."""
    def announced() -> bool:
        return any("%robot_1%stereo%right%camera_info" in str(r.ok.key_expr)
                   for r in session.liveliness().get("@ros2_lv/0/**", timeout=2.0)
                   if r.ok is not None)
    wait_until(announced, 20.0, message="the bridge's MS token of the camera topics")


class Frames:
    """The StereoFrames published for robot-1."""

    def __init__(self, session: zenoh.Session) -> None:
        self.got: list[StereoFrame] = []
        self.came = threading.Event()
        self.sub = session.declare_subscriber(keys.robot_stereo_frames("robot-1"), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        self.got.append(decode(sample.payload.to_bytes(), expected=StereoFrame))
        self.came.set()


def test_a_ros_stereo_camera_makes_the_robot_s_captures(session, system) -> None:
    left, right = _boards(np.random.default_rng(7))
    frames = Frames(session)
    system.infos()
    # the right image in rgb8, the left mono8: both reach the front end as the same grey;
    # pairs at 5 Hz until three came through (each topic has its own subscriber, so the first
    # images may overtake the small camera infos and be dropped for want of a rig)
    sent = itertools.count()

    def three() -> bool:
        t_s = 10.0 + 0.2 * next(sent)
        system.pair(left, right, t_s, right_t_s=t_s + 0.001, encoding="rgb8")
        return len(frames.got) >= 3

    wait_until(three, 20.0, interval_s=0.2, message="three frames")
    frame = frames.got[-1]
    assert frame.right_stamp_s - frame.stamp_s == pytest.approx(0.001, abs=1e-6)
    assert round((frame.stamp_s - 10.0) / 0.2, 6).is_integer()  # one of the stamps sent
    np.testing.assert_array_equal(frame.left, left)
    np.testing.assert_array_equal(frame.right, right)  # rgb of a grey: back exactly
    calib = request(session, keys.camera_calibration(frame.calibration_id), None,
                    CameraCalibration)
    assert (calib.focal_px, calib.cx_px, calib.cy_px, calib.width_px, calib.height_px) == (
        F_PX, CX, CY, 640, 480)
    assert calib.baseline_m == pytest.approx(B_M) and calib.doffs_px == 0.0
    # the system's capture from the ROS camera: the front end on those pixels, that rig
    system.pair(left, right, 11.0)
    reply = wait_until(lambda: _capture(session), 20.0, message="a capture")
    edges = stereo_edges(left, right, RigCalibration(F_PX, CX, CY, B_M))
    np.testing.assert_allclose(reply.scene.lines_px, edges.lines_px, atol=1e-3)
    assert reply.model is not None and len(reply.model.segments_cam_m) >= 4
    np.testing.assert_allclose(reply.model.segments_cam_m, edges.segments_cam_m[edges.lifted],
                               atol=1e-5)
    frames.sub.undeclare()


def _capture(session: zenoh.Session) -> CaptureReply | None:
    try:
        return request(session, keys.robot_capture("robot-1"),
                       CaptureRequest(robot_id="robot-1", pan_rad=0.0, want_model=True),
                       CaptureReply, timeout_s=20.0)
    except ServiceError:
        return None


def test_bad_camera_input_is_logged_and_dropped(session, system, caplog) -> None:
    left, right = _boards(np.random.default_rng(8))
    frames = Frames(session)
    with caplog.at_level(logging.WARNING, logger="services.ros2.service"):
        system.pair(left, right, 1.0)  # before any camera_info: no rig yet
        # (each topic has its own subscriber: wait, or a small info may overtake an image)
        wait_until(lambda: "no camera info on /robot_1/stereo/left/camera_info yet" in
                   caplog.text, 20.0, message=lambda: f"the no-rig log in:\n{caplog.text}")
        system.infos()
        good = image_cdr(left, 2.0)
        system.put(LEFT, good[: len(good) // 2])  # truncated CDR
        system.put(RIGHT, image_cdr(right, 2.0, "mono16"))  # an encoding it cannot take
        system.put(key("/robot_1/stereo/left/image_rect", "sensor_msgs/msg/CompressedImage"),
                   good)  # another type on the topic
        for k in range(6):  # left and right 20 ms apart: never one pair
            system.pair(left, right, 3.0 + 0.1 * k, right_t_s=3.02 + 0.1 * k)
        for text in ("no camera info on /robot_1/stereo/left/camera_info yet",
                     "dropping a camera message on /robot_1/stereo/left/image_rect: not a CDR",
                     "encoding 'mono16': expected one of mono8, rgb8, bgr8",
                     "CompressedImage_",
                     # (which side's image is given up first depends on arrival order)
                     "image within 5 ms (the nearest is ", "ms apart): out of sync"):
            wait_until(lambda text=text: text in caplog.text, 20.0,
                       message=lambda text=text: f"a log of {text!r} in:\n{caplog.text}")
    assert frames.got == []
    system.pair(left, right, 5.0)  # and the bridge goes on
    wait_until(lambda: frames.got, 20.0, message="a frame after the bad input")
    assert frames.got[0].stamp_s == pytest.approx(5.0)
    frames.sub.undeclare()


# --- the conversions on their own -----------------------------------------------------------


def _image(data: np.ndarray, encoding: str, step: int, width: int = 5) -> object:
    h, w = data.shape[0], width
    return T[IMAGE](header=header(0.0, "x"), height=h, width=w, encoding=encoding,
                    is_bigendian=0, step=step, data=np.frombuffer(data.tobytes(), np.uint8))


def test_images_become_grey_by_the_usual_weights_and_row_padding_is_skipped() -> None:
    from services.ros2.camera import CameraInputError, image_grey

    rgb = np.random.default_rng(3).integers(0, 256, (6, 5, 3), dtype=np.uint8)
    # the plain-Python oracle: ITU-R 601 weights, rounded
    expected = np.rint(rgb @ np.array([0.299, 0.587, 0.114])).astype(np.uint8)
    np.testing.assert_allclose(image_grey(_image(rgb, "rgb8", 15)), expected, atol=1)
    np.testing.assert_allclose(image_grey(_image(rgb[..., ::-1].copy(), "bgr8", 15)), expected,
                               atol=1)
    padded = np.zeros((6, 8), np.uint8)  # a driver's rows of 8 bytes for 5 pixels
    padded[:, :5] = expected
    np.testing.assert_array_equal(image_grey(_image(padded, "mono8", 8)), expected)
    with pytest.raises(CameraInputError, match="with step 4 and 48 bytes"):
        image_grey(_image(padded, "mono8", 4))


def test_the_rig_comes_from_the_two_projection_matrices() -> None:
    from services.ros2.camera import CameraInputError, rig_from_camera_info

    def info(p: list[float], w: int = 640) -> object:
        return T[INFO](header=header(0.0, "x"), height=480, width=w, distortion_model="",
                       d=np.zeros(0), k=np.zeros(9), r=np.zeros(9), p=np.array(p, float),
                       binning_x=0, binning_y=0, roi=T["sensor_msgs/msg/RegionOfInterest"](
                           x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))

    left = info([700, 0, 300, 0, 0, 700, 250, 0, 0, 0, 1, 0])
    right = info([700, 0, 310, -700 * 0.2, 0, 700, 250, 0, 0, 0, 1, 0])
    rig = rig_from_camera_info(left, right)
    assert (rig.focal_px, rig.cx_px, rig.cy_px, rig.doffs_px) == (700, 300, 250, 10)
    assert rig.baseline_m == pytest.approx(0.2)
    with pytest.raises(CameraInputError, match="not calibrated"):
        rig_from_camera_info(info([0] * 12), right)
    with pytest.raises(CameraInputError, match="the right 320 x 480"):
        rig_from_camera_info(left, info([700, 0, 310, -140, 0, 700, 250, 0, 0, 0, 1, 0], 320))


def test_the_camera_s_robots_and_topics_come_from_the_environment() -> None:
    from services.ros2.__main__ import ros2_settings

    ros = ros2_settings({"STEREONAV_ROS_CAMERA": "robot-1, robot-2",
                         "STEREONAV_ROS_LEFT_IMAGE": "/{ns}/cam/left/image"})
    assert ros.camera_robots == ("robot-1", "robot-2")
    assert ros.camera_topics.of("robot-2")["left"] == "/robot_2/cam/left/image"
    assert ros.camera_topics.of("robot-2")["right"] == "/robot_2/stereo/right/image_rect"
    with pytest.raises(ValueError, match="ROS topic 'robot_1/left'"):
        ros2_settings({"STEREONAV_ROS_CAMERA": "robot-1", "STEREONAV_ROS_LEFT_IMAGE": "{ns}/left"})
    with pytest.raises(ValueError, match="camera of 'bad id!'"):
        ros2_settings({"STEREONAV_ROS_CAMERA": "bad id!"})
