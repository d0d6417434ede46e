"""The Foxglove view shows a robot's camera images (issue #24 item 6): a StereoFrame on the
bus becomes the left image, as PNG, on ``/robots/<id>/camera`` (under the scene and match
annotations), and the black stand-in frame stops once a robot's frames come."""

from __future__ import annotations

from pathlib import Path

import cv2
import foxglove
import numpy as np
from mcap.reader import make_reader

from services.viz.bridge import VIEW_KEYS, BusDispatcher, FoxgloveBridge, robot_topics
from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.schemas import StereoFrame
from tests.services.ros2.messages import step_report

ROBOT = "robot-1"


def _png_in(data: bytes) -> np.ndarray:
    """The PNG a CompressedImage message carries (from its signature to its IEND chunk)."""
    start = data.index(b"\x89PNG\r\n\x1a\n")
    end = data.index(b"IEND", start) + 8  # the chunk's type and CRC
    image = cv2.imdecode(np.frombuffer(data[start:end], np.uint8), cv2.IMREAD_UNCHANGED)
    assert image is not None
    return image


def test_a_robot_s_frames_are_its_camera_image(tmp_path: Path) -> None:
    context = foxglove.Context()
    bridge = FoxgloveBridge(context)
    dispatcher = BusDispatcher(bridge, lambda node, view: None)
    path = tmp_path / "view.mcap"
    writer = foxglove.open_mcap(str(path), context=context)  # a sink, as a viewer is
    left = np.random.default_rng(2).integers(0, 256, (48, 64), dtype=np.uint8)
    frame = StereoFrame(robot_id=ROBOT, seq=1, stamp_s=2.0, right_stamp_s=2.0,
                        calibration_id="sim-nominal", left=left, right=left)
    other = StereoFrame(robot_id="robot-2", seq=1, stamp_s=2.0, right_stamp_s=2.0,
                        calibration_id="sim-nominal", left=left, right=left)
    step = encode(step_report(robot_id=ROBOT))
    dispatcher.dispatch(keys.controller_step(ROBOT), step, 1)  # no frame yet: black
    dispatcher.dispatch(keys.robot_stereo_frames(ROBOT), encode(frame), 2)
    dispatcher.dispatch(keys.controller_step(ROBOT), step, 3)  # frames now: no black one
    dispatcher.dispatch(keys.robot_stereo_frames(ROBOT), encode(other), 4)  # refused
    dispatcher.dispatch(keys.robot_stereo_frames(ROBOT), encode(frame), 5)
    writer.close()
    topic = robot_topics(ROBOT)["camera"]
    with open(path, "rb") as f:
        shown = [(m.log_time, _png_in(m.data)) for _, ch, m in make_reader(f).iter_messages()
                 if ch.topic == topic]
    assert [t for t, _ in shown] == [1, 2, 5]
    assert not shown[0][1].any()  # the stand-in
    for _, image in shown[1:]:
        np.testing.assert_array_equal(image, left)
    assert dispatcher.rejected[keys.robot_stereo_frames(ROBOT)] == 1
    assert dispatcher.handled["frame"] == 3
    assert keys.ROBOT_STEREO_FRAMES_ALL in VIEW_KEYS  # the live view subscribes to them
