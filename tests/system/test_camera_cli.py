"""`stereonav camera`: a recorded sequence published as StereoFrames on a real bus."""

from __future__ import annotations

import logging
import threading

import cv2
import numpy as np
import pytest

from services.cli.camera import calibration_id
from services.cli.main import main
from services.common.entry import EXIT_CONFIG
from shared.bus import keys
from shared.bus.codec import decode
from shared.bus.schemas import StereoFrame
from shared.method.stereo.calibration import rectification
from shared.method.stereo.calibration_file import write_calibration


@pytest.fixture
def recording(tmp_path):
    """Four pairs, the second of the wrong size, and an ideal 640 x 480 rig's calibration."""
    rng = np.random.default_rng(2)
    left_dir, right_dir = tmp_path / "left", tmp_path / "right"
    left_dir.mkdir()
    right_dir.mkdir()
    images = []
    for i in range(4):
        shape = (240, 320) if i == 1 else (480, 640)
        pair = tuple(rng.integers(0, 256, shape, dtype=np.uint8) for _ in range(2))
        cv2.imwrite(str(left_dir / f"frame{i:03d}.png"), pair[0])
        cv2.imwrite(str(right_dir / f"frame{i:03d}.png"), pair[1])
        images.append(pair)
    k = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
    calib = tmp_path / "rig.yml"
    write_calibration(calib, rectification(640, 480, k, np.zeros(5), k, np.zeros(5), np.eye(3),
                                           np.array([-0.12, 0.0, 0.0])))
    return left_dir, right_dir, calib, images


def test_camera_publishes_the_readable_pairs_and_skips_a_bad_one(router, session, recording,
                                                                 caplog, capsys):
    left_dir, right_dir, calib, images = recording
    frames: list[StereoFrame] = []
    done = threading.Event()

    def on_sample(sample) -> None:
        frames.append(decode(bytes(sample.payload), expected=StereoFrame))
        if len(frames) == 3:
            done.set()

    sub = session.declare_subscriber(keys.robot_stereo_frames("robot-7"), on_sample)
    try:
        with caplog.at_level(logging.WARNING, logger="services.cli.camera"):
            rc = main(["camera", "--left-dir", str(left_dir), "--right-dir", str(right_dir),
                       "--calib", str(calib), "--robot-id", "robot-7", "--fps", "50",
                       "--zenoh-connect", router.endpoint])
        assert rc == 0
        assert done.wait(10.0), f"received {[f.seq for f in frames]}"
    finally:
        sub.undeclare()
    assert [f.seq for f in frames] == [0, 2, 3]
    assert "published 3 of 4 pairs" in capsys.readouterr().out
    assert any("pair 1" in r.message and "calibration is for 640" in r.message
               for r in caplog.records)
    for f in frames:
        assert f.robot_id == "robot-7" and f.calibration_id == calibration_id(calib)
        np.testing.assert_array_equal(f.left, images[f.seq][0])
        np.testing.assert_array_equal(f.right, images[f.seq][1])
    assert frames[0].stamp_s < frames[1].stamp_s < frames[2].stamp_s


def test_camera_refuses_a_broken_calibration_and_unpaired_folders(recording, tmp_path, capsys):
    left_dir, right_dir, calib, _ = recording
    bad = tmp_path / "bad.xml"
    bad.write_text("<opencv_storage><M1>")
    rc = main(["camera", "--left-dir", str(left_dir), "--right-dir", str(right_dir),
               "--calib", str(bad), "--zenoh-connect", "tcp/127.0.0.1:9"])
    assert rc == EXIT_CONFIG and "does not parse as OpenCV YAML/XML" in capsys.readouterr().err
    (right_dir / "frame003.png").unlink()
    rc = main(["camera", "--left-dir", str(left_dir), "--right-dir", str(right_dir),
               "--calib", str(calib), "--zenoh-connect", "tcp/127.0.0.1:9"])
    assert rc == EXIT_CONFIG and "4 images in" in capsys.readouterr().err
