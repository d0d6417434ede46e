"""Stereo calibration (DESIGN §10): OpenCV YAML/XML files read and written, and Debian
opencv-doc's real chessboard pairs calibrated and rectified end to end."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from services.cli.main import main
from services.common.entry import EXIT_CONFIG
from shared.method.stereo.calibration import (
    StereoCalibration,
    board_points,
    calibrate_chessboard_pairs,
    find_board,
    rectification,
    rectify_pair,
)
from shared.method.stereo.calibration_file import (
    CalibrationFormatError,
    read_calibration,
    write_calibration,
)

OPENCV_DOC = Path("/usr/share/doc/opencv-doc/examples/data")
BOARD = (9, 6)


def _pair_files() -> tuple[list[Path], list[Path]]:
    lefts = sorted(OPENCV_DOC.glob("left[0-9]*.jpg"))
    rights = sorted(OPENCV_DOC.glob("right[0-9]*.jpg"))
    if len(lefts) < 13 or len(lefts) != len(rights):
        pytest.skip("Debian's opencv-doc (its 13 chessboard stereo pairs under "
                    f"{OPENCV_DOC}) is not installed: apt-get install opencv-doc")
    return lefts, rights


@pytest.fixture(scope="module")
def chessboard_pairs() -> list[tuple[np.ndarray, np.ndarray]]:
    lefts, rights = _pair_files()
    return [(cv2.imread(str(a), cv2.IMREAD_GRAYSCALE), cv2.imread(str(b), cv2.IMREAD_GRAYSCALE))
            for a, b in zip(lefts, rights, strict=True)]


@pytest.fixture(scope="module")
def calibrated(chessboard_pairs):
    return calibrate_chessboard_pairs(chessboard_pairs, BOARD, 0.025)


def _synthetic_calibration() -> StereoCalibration:
    m = np.array([[500.0, 0.0, 320.0], [0.0, 502.0, 238.0], [0.0, 0.0, 1.0]])
    r, _ = cv2.Rodrigues(np.array([0.002, -0.004, 0.001]))
    return rectification(640, 480, m, np.array([-0.2, 0.05, 0.0, 0.0, 0.0]), m * [1.01, 1, 1],
                         np.zeros(5), r, np.array([-0.12, 0.001, 0.0]), rms_px=0.3)


@pytest.mark.parametrize("suffix", [".yml", ".xml", ".yaml.gz"])
def test_calibration_file_round_trips(tmp_path, suffix):
    calib = _synthetic_calibration()
    path = tmp_path / f"rig{suffix}"
    write_calibration(path, calib)
    back = read_calibration(path)
    for name in ("M1", "D1", "M2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q"):
        np.testing.assert_allclose(getattr(back, name), getattr(calib, name), rtol=1e-12,
                                   err_msg=name)
    assert (back.width_px, back.height_px, back.rms_px) == (640, 480, 0.3)
    rig = back.rectified_rig()
    assert rig.baseline_m == pytest.approx(0.12, rel=0.01) and rig.width_px == 640


def test_a_file_without_the_rectification_is_rectified_on_reading(tmp_path):
    """OpenCV's sample writes intrinsics and extrinsics; R1..Q may be absent."""
    calib = _synthetic_calibration()
    path = tmp_path / "raw.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    for name in ("M1", "D1", "M2", "D2", "R", "T"):
        fs.write(name, np.asarray(getattr(calib, name)).reshape(3, -1) if name in ("M1", "M2", "R")
                 else np.asarray(getattr(calib, name)).reshape(-1, 1))
    fs.release()
    back = read_calibration(path)
    np.testing.assert_allclose(back.P2, calib.P2, rtol=1e-9)
    assert np.isnan(back.rms_px)


@pytest.mark.parametrize(("text", "message"), [
    ("not: [valid yaml", "does not parse"),
    ("%YAML:1.0\n---\nimage_width: 640\n", "no matrix 'M1'"),
    ("%YAML:1.0\n---\nM1: !!opencv-matrix\n  rows: 3\n", "M1 is not a matrix"),
    ("", "does not parse"),
])
def test_a_calibration_file_that_does_not_parse_gets_a_clear_error(tmp_path, text, message):
    path = tmp_path / "bad.yml"
    path.write_text(text)
    with pytest.raises(CalibrationFormatError, match=message):
        read_calibration(path)


def test_calibration_file_names_and_missing_files(tmp_path):
    with pytest.raises(CalibrationFormatError, match="named .yml, .yaml or .xml"):
        read_calibration(tmp_path / "rig.json")
    with pytest.raises(CalibrationFormatError, match="no such calibration file"):
        read_calibration(tmp_path / "absent.yml")
    calib = _synthetic_calibration()
    path = tmp_path / "wrong.yml"
    write_calibration(path, calib)
    text = path.read_text().replace("P1: !!opencv-matrix\n   rows: 3\n   cols: 4",
                                    "P1: !!opencv-matrix\n   rows: 4\n   cols: 3")
    path.write_text(text)
    with pytest.raises(CalibrationFormatError, match="P1 is 4 x 3"):
        read_calibration(path)


def _board_rows(pair: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """|v_left − v_right| (54,) px of the board's corners in a pair."""
    a, b = find_board(pair[0], BOARD), find_board(pair[1], BOARD)
    assert a is not None and b is not None
    return np.abs(a[:, 1] - b[:, 1])


def test_chessboard_pairs_calibrate_and_rectify_end_to_end(chessboard_pairs, calibrated):
    """All 13 real pairs used, sub-pixel RMS reprojection error, a baseline of the size of the
    rig that took them, and after rectification the board's corners share their rows (measured:
    median row difference 12.5-13.2 px raw, 0.06-0.14 px rectified)."""
    calib = calibrated.calibration
    assert calibrated.pairs_used == tuple(range(13))
    assert calib.rms_px < 1.0 and calibrated.left_rms_px < 1.0
    rig = calib.rectified_rig()
    assert 0.06 < rig.baseline_m < 0.11  # the board's 25 mm squares set the scale
    for pair in chessboard_pairs[:4]:
        rectified = rectify_pair(*pair, calib)
        raw_rows, rows = _board_rows(pair), _board_rows(rectified)
        assert np.median(rows) < 0.25 and np.median(raw_rows) > 5.0, (np.median(rows),
                                                             np.median(raw_rows))


def test_rectified_board_triangulates_to_its_true_size(chessboard_pairs, calibrated):
    """The front end's rig on a rectified pair: neighbouring corners 25 mm apart in 3D
    (measured 24.90-25.05 mm over the 13 pairs)."""
    calib = calibrated.calibration
    rig = calib.rectified_rig()
    left, right = rectify_pair(*chessboard_pairs[0], calib)
    a, b = find_board(left, BOARD), find_board(right, BOARD)
    assert a is not None and b is not None
    points = rig.triangulate(a, a[:, 0] - b[:, 0]).reshape(BOARD[1], BOARD[0], 3)
    steps = np.linalg.norm(np.diff(points, axis=1), axis=2)
    assert np.median(steps) == pytest.approx(0.025, rel=0.01)
    assert board_points(BOARD, 0.025).shape == (54, 3)


def test_too_few_boards_is_a_clear_error():
    blank = np.full((480, 640), 128, np.uint8)
    with pytest.raises(ValueError, match="found in both images of only 0 of 2 pairs"):
        calibrate_chessboard_pairs([(blank, blank), (blank, blank)], BOARD)


def test_stereonav_calibrate_writes_a_file_the_front_end_reads(tmp_path, capsys):
    lefts, rights = _pair_files()
    out = tmp_path / "rig.xml"
    rc = main(["calibrate", "--left", *map(str, lefts), "--right", *map(str, rights),
               "--out", str(out), "--rectified-dir", str(tmp_path / "rect")])
    text = capsys.readouterr().out
    assert rc == 0 and "13 of 13 pairs" in text and "RMS reprojection error: stereo" in text
    assert read_calibration(out).rms_px < 1.0
    assert len(list((tmp_path / "rect").glob("*.png"))) == 26
    rc = main(["edges", "--calib", str(out), "--left", str(tmp_path / "rect" / "left01.png"),
               "--right", str(tmp_path / "rect" / "right01.png"), "--num-disparities", "128",
               "--json", str(tmp_path / "edges.json")])
    assert rc == 0 and (tmp_path / "edges.json").exists()


def test_stereonav_edges_refuses_a_broken_calibration(tmp_path, capsys):
    bad = tmp_path / "bad.yml"
    bad.write_text("not: [valid yaml")
    image = tmp_path / "img.png"
    cv2.imwrite(str(image), np.zeros((48, 64), np.uint8))
    rc = main(["edges", "--calib", str(bad), "--left", str(image), "--right", str(image),
               "--json", str(tmp_path / "e.json")])
    err = capsys.readouterr().err
    assert rc == EXIT_CONFIG and "does not parse as OpenCV YAML/XML" in err and "Traceback" not in err
    rc = main(["edges", "--left", str(image), "--right", str(image), "--json",
               str(tmp_path / "e.json")])
    assert rc == EXIT_CONFIG and "needs --calib FILE or --focal-px" in capsys.readouterr().err
