"""The front end service (issue #24): captures from a camera's stereo frames on the bus, no
simulator anywhere, and the bad frames and calibrations it survives (item 7)."""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator
from pathlib import Path

import cv2
import msgpack
import numpy as np
import pytest
import zenoh

from services import frontend as frontend_service
from services.cli.camera import Recording, publish
from services.common import ServiceError, request
from services.common.calibrations import SIM_CALIBRATION_ID, calibration_id
from services.frontend import FrontEndSettings
from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.schemas import (
    CameraCalibration,
    CaptureReply,
    CaptureRequest,
    ErrorCode,
    StereoFrame,
)
from shared.bus.session import Router
from shared.method.stereo import scene_lines, stereo_edges
from shared.method.stereo.calibration import rectification
from shared.method.stereo.calibration_file import read_calibration, write_calibration
from tests.support.service_harness import running, settings_for
from tests.support.wait import wait_until


def capture(session: zenoh.Session, pan_rad: float = 0.0, want_model: bool = False
            ) -> CaptureReply:
    return request(session, keys.robot_capture("robot-1"),
                   CaptureRequest(robot_id="robot-1", pan_rad=pan_rad, want_model=want_model),
                   CaptureReply, timeout_s=20.0)


# --- frames from a camera on the bus (no simulator) -----------------------------------------


def _boards(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A rectified pair of flat boards at 2 m and 4 m (disparity 30 and 15 px at f 500 px,
    B 0.12 m) in front of a plain wall: what a real camera of an ideal rig would see."""
    left = np.full((480, 640), 90, np.uint8)
    right = left.copy()
    for (x0, y0, x1, y1), d, grey in (((100, 120, 300, 360), 30, 200), ((380, 80, 560, 300),
                                                                        15, 40)):
        cv2.rectangle(left, (x0, y0), (x1, y1), grey, -1)
        cv2.rectangle(right, (x0 - d, y0), (x1 - d, y1), grey, -1)
    noise = [rng.normal(0, 2, left.shape) for _ in range(2)]
    return (np.clip(left + noise[0], 0, 255).astype(np.uint8),
            np.clip(right + noise[1], 0, 255).astype(np.uint8))


@pytest.fixture
def camera_files(tmp_path: Path) -> tuple[Path, Path, Path, np.ndarray, np.ndarray]:
    left, right = _boards(np.random.default_rng(4))
    (tmp_path / "L").mkdir()
    (tmp_path / "R").mkdir()
    cv2.imwrite(str(tmp_path / "L" / "0.png"), left)
    cv2.imwrite(str(tmp_path / "R" / "0.png"), right)
    k = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
    calib = tmp_path / "rig.yml"
    write_calibration(calib, rectification(640, 480, k, np.zeros(5), k, np.zeros(5), np.eye(3),
                                           np.array([-0.12, 0.0, 0.0])))
    return tmp_path / "L", tmp_path / "R", calib, left, right


@pytest.fixture
def bus_frontend(router: Router, session: zenoh.Session) -> Iterator[None]:
    with running(session, frontend_service.run, settings_for(router, "frontend"),
                 fe=FrontEndSettings(source="bus")):
        yield


def _camera(router: Router, recording: Recording, stop: threading.Event) -> threading.Thread:
    t = threading.Thread(target=publish, args=(recording, router.client_settings(), "robot-1",
                                               20.0, stop), daemon=True)
    t.start()
    return t


def test_a_camera_s_frames_make_the_capture_with_the_rig_it_serves(
        router, session, bus_frontend, camera_files) -> None:
    left_dir, right_dir, calib, left, right = camera_files
    one = Recording.open(left_dir, right_dir, calib)
    recording = Recording(one.pairs * 400, one.calibration, one.calibration_id)
    stop = threading.Event()
    camera = _camera(router, recording, stop)
    try:
        reply = wait_until(lambda: _try_capture(session, want_model=True), 20.0,
                           message="a capture from the camera's frames")
    finally:
        stop.set()
        camera.join(10.0)
    edges = stereo_edges(left, right, read_calibration(calib).rectified_rig())
    np.testing.assert_allclose(reply.scene.lines_px, edges.lines_px, atol=1e-3)
    assert len(reply.scene.lines_px) >= 8  # the boards' sides
    assert reply.model is not None
    np.testing.assert_allclose(reply.model.segments_cam_m, edges.segments_cam_m[edges.lifted],
                               atol=1e-5)
    depths = np.sort(np.unique(np.round(reply.model.segments_cam_m[..., 2].ravel())))
    assert {2.0, 4.0} <= set(depths.tolist())  # the boards' vertical sides, lifted


def _try_capture(session: zenoh.Session, want_model: bool = False) -> CaptureReply | None:
    try:
        return capture(session, want_model=want_model)
    except ServiceError as e:
        assert e.code == ErrorCode.UNAVAILABLE, e
        return None


def test_without_frames_a_capture_says_so(session, bus_frontend) -> None:
    with pytest.raises(ServiceError, match="no stereo frame of robot-1 yet"):
        capture(session)


# --- bad input (issue #24 item 7) -----------------------------------------------------------


def put_frame(session: zenoh.Session, payload: bytes) -> None:
    """A frame's bytes on robot-1's stereo key, waiting for room on the link: zenoh's default
    drops a large sample under congestion, and a test's one frame must arrive."""
    session.put(keys.robot_stereo_frames("robot-1"), payload,
                congestion_control=zenoh.CongestionControl.BLOCK)


def _raw_frame(**changes: object) -> bytes:
    """A frame's bytes with ``changes`` made on the wire (a sender that does not validate)."""
    img = np.zeros((480, 640), np.uint8)
    good = msgpack.unpackb(encode(StereoFrame(
        robot_id="robot-1", seq=1, stamp_s=5.0, right_stamp_s=5.0,
        calibration_id=SIM_CALIBRATION_ID, left=img, right=img)))
    for name, value in changes.items():
        good["body"][name] = ({"dtype": value.dtype.name, "shape": list(value.shape),
                               "data": value.tobytes()} if isinstance(value, np.ndarray)
                              else value)
    return msgpack.packb(good, use_bin_type=True)


@pytest.mark.parametrize(("changes", "logged"), [
    ({"left": np.zeros((480, 640), np.float32), "right": np.zeros((480, 640), np.float32)},
     "uint8"),
    ({"right_stamp_s": 5.02}, "20.0 ms apart, out of sync"),
    ({"left": np.zeros((480, 640, 3), np.uint8)}, "shape"),
])
def test_a_frame_that_does_not_decode_is_logged_and_dropped(
        router, session, bus_frontend, camera_files, caplog, changes, logged) -> None:
    with caplog.at_level(logging.ERROR, logger="services.frontend.service"):
        put_frame(session, _raw_frame(**changes))
        wait_until(lambda: any(logged in r.getMessage() for r in caplog.records), 10.0,
                   message=f"a log saying {logged!r}")
    assert "dropping a stereo frame of robot-1" in caplog.records[-1].getMessage()
    with pytest.raises(ServiceError, match="no stereo frame"):  # nothing was kept
        capture(session)
    _still_serves(router, session, camera_files)


def _still_serves(router: Router, session: zenoh.Session, camera_files) -> None:
    left_dir, right_dir, calib, left, _ = camera_files
    one = Recording.open(left_dir, right_dir, calib)
    stop = threading.Event()
    camera = _camera(router, Recording(one.pairs * 400, one.calibration, one.calibration_id),
                     stop)
    try:
        reply = wait_until(lambda: _try_capture(session), 20.0, message="a good capture")
    finally:
        stop.set()
        camera.join(10.0)
    np.testing.assert_allclose(reply.scene.lines_px, scene_lines(left), atol=1e-3)


@pytest.mark.parametrize(("frame", "said"), [
    ({"calibration_id": "calib-000000000000"}, "calibration 'calib-000000000000' is unknown"),
    ({"calibration_id": SIM_CALIBRATION_ID}, "are 320 x 240 px but the calibration is for "
                                             "640 x 480 px"),
])
def test_a_frame_of_an_unknown_rig_or_the_wrong_size_fails_its_capture(
        router, session, bus_frontend, camera_files, caplog, frame, said) -> None:
    small = np.zeros((240, 320), np.uint8)
    calib = CameraCalibration(calibration_id=SIM_CALIBRATION_ID, focal_px=500.0, cx_px=320.0,
                              cy_px=240.0, baseline_m=0.12, doffs_px=0.0, width_px=640,
                              height_px=480)
    served = session.declare_queryable(keys.camera_calibration(SIM_CALIBRATION_ID),
                                       lambda q: q.reply(q.key_expr, encode(calib)))
    try:
        put_frame(session, encode(StereoFrame(
            robot_id="robot-1", seq=1, stamp_s=5.0, right_stamp_s=5.0, left=small,
            right=small, **frame)))
        with caplog.at_level(logging.ERROR, logger="services.frontend.service"):
            err = wait_until(lambda: _capture_error(session), 20.0, message="a failed capture")
        assert err.code == ErrorCode.UNAVAILABLE and said in err.message
        assert any(said in r.getMessage() for r in caplog.records)
    finally:
        served.undeclare()
    _still_serves(router, session, camera_files)


def _capture_error(session: zenoh.Session) -> ServiceError | None:
    try:
        capture(session)
    except ServiceError as e:
        return None if "no stereo frame" in e.message else e
    raise AssertionError("a bad frame made a capture")


def test_a_calibration_file_that_does_not_parse_is_logged_and_left_out(
        router, session, camera_files, tmp_path, caplog) -> None:
    left_dir, right_dir, calib, left, right = camera_files
    bad = tmp_path / "broken.yml"
    bad.write_text("%YAML:1.0\nM1: [unterminated\n")
    fe = FrontEndSettings(source="bus", calibration_files=(str(bad), str(calib)))
    with caplog.at_level(logging.ERROR, logger="services.common.calibrations"), \
            running(session, frontend_service.run, settings_for(router, "frontend"), fe=fe):
        assert any("calibration file left out" in r.getMessage() and "broken.yml" in
                   r.getMessage() for r in caplog.records)
        # the good file's rig serves frames stamped with its id, no camera asked
        put_frame(session, encode(StereoFrame(
            robot_id="robot-1", seq=1, stamp_s=5.0, right_stamp_s=5.0,
            calibration_id=calibration_id(calib), left=left, right=right)))
        reply = wait_until(lambda: _try_capture(session), 10.0, message="a capture")
    np.testing.assert_allclose(reply.scene.lines_px, scene_lines(left), atol=1e-3)
