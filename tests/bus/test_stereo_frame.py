"""The camera's StereoFrame (issue #24): round trip, and the bad frames it refuses."""

from __future__ import annotations

import numpy as np
import pytest

from shared.bus import keys
from shared.bus.codec import FieldError, WireError, decode, encode
from shared.bus.schemas import STEREO_SYNC_TOLERANCE_S, StereoFrame


def _frame(**changes) -> StereoFrame:
    rng = np.random.default_rng(1)
    fields = dict(robot_id="robot-1", seq=3, stamp_s=100.0, right_stamp_s=100.0,
                  calibration_id="calib-0123abcd",
                  left=rng.integers(0, 256, (480, 640), dtype=np.uint8),
                  right=rng.integers(0, 256, (480, 640), dtype=np.uint8))
    fields.update(changes)
    return StereoFrame(**fields)


def test_a_640x480_pair_round_trips_bit_for_bit():
    frame = _frame(right_stamp_s=100.0 + 0.8 * STEREO_SYNC_TOLERANCE_S)
    payload = encode(frame)
    assert len(payload) < 2 * 640 * 480 + 1024  # raw bytes, no inflation
    back = decode(payload, expected=StereoFrame)
    assert back == frame and back.left.dtype == np.uint8 and back.left.shape == (480, 640)
    np.testing.assert_array_equal(back.right, frame.right)


@pytest.mark.parametrize(("changes", "message"), [
    ({"left": np.zeros((480, 640), np.float32)}, "uint8"),
    ({"left": np.zeros((480, 640, 3), np.uint8)}, "shape"),
    ({"right": np.zeros((240, 320), np.uint8)}, "the right one 320 x 240 px"),
    ({"left": np.zeros((4, 4), np.uint8), "right": np.zeros((4, 4), np.uint8)}, "at least 8"),
    ({"left": np.zeros((1500, 1500), np.uint8), "right": np.zeros((1500, 1500), np.uint8)},
     "at most"),
    ({"right_stamp_s": 100.02}, "20.0 ms apart, out of sync"),
    ({"right_stamp_s": float("nan")}, "finite|out of sync"),
    ({"calibration_id": "../etc"}, "invalid"),
])
def test_bad_frames_are_refused_in_code_and_on_the_wire(changes, message):
    with pytest.raises(FieldError, match=message):
        _frame(**changes)
    # the same frame arriving as bytes (a sender that does not validate) is a WireError
    import msgpack

    good = msgpack.unpackb(encode(_frame()))
    for name, value in changes.items():
        good["body"][name] = ({"dtype": value.dtype.name, "shape": list(value.shape),
                               "data": value.tobytes()} if isinstance(value, np.ndarray)
                              else value)
    with pytest.raises(WireError):
        decode(msgpack.packb(good, use_bin_type=True), expected=StereoFrame)


def test_truncated_frame_bytes_are_a_wire_error():
    payload = encode(_frame())
    with pytest.raises(WireError):
        decode(payload[: len(payload) // 2], expected=StereoFrame)


def test_stereo_frames_key_is_per_robot_and_validated():
    assert keys.robot_stereo_frames("robot-1") == "stereonav/robot/robot-1/camera/stereo"
    with pytest.raises(keys.InvalidIdError):
        keys.robot_stereo_frames("robot/*")
