"""Stereo calibration and rectification from chessboard pairs (OpenCV's recipe, DESIGN §10).

1. the inner corners of the chessboard in each image (``findChessboardCorners``, refined to
   sub-pixel by ``cornerSubPix``); a pair counts when the board is found in both images;
2. each camera's intrinsics and distortion (``calibrateCamera``);
3. the rig's extrinsics R, T of the right camera relative to the left, intrinsics fixed
   (``stereoCalibrate``); its RMS reprojection error (px) is the figure reported;
4. the rectification (``stereoRectify``): rotations R1, R2 and projections P1, P2 after which
   corresponding points share an image row; :meth:`StereoCalibration.rectified_rig` is the
   :class:`~shared.method.stereo.rig.RigCalibration` the front end runs with, and
   :func:`rectify_pair` warps raw images into it.

Conventions are OpenCV's: M1, D1, M2, D2 (intrinsics and distortion), T in metres (the
board's square size is in metres), the left camera the reference frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from shared.method.stereo.rig import RigCalibration
from shared.method.stereo.segments import check_grey_image

_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01)


@dataclass(frozen=True, eq=False)  # arrays: compare them with numpy
class StereoCalibration:
    """A calibrated and rectified stereo rig (OpenCV's matrices, metres)."""

    width_px: int
    height_px: int
    M1: np.ndarray  # (3, 3) left intrinsics  # noqa: N815 - OpenCV's names
    D1: np.ndarray  # (k,) left distortion  # noqa: N815
    M2: np.ndarray  # (3, 3)  # noqa: N815
    D2: np.ndarray  # (k,)  # noqa: N815
    R: np.ndarray  # (3, 3) right camera relative to the left  # noqa: N815
    T: np.ndarray  # (3,) m  # noqa: N815
    R1: np.ndarray  # (3, 3) rectifying rotations  # noqa: N815
    R2: np.ndarray  # noqa: N815
    P1: np.ndarray  # (3, 4) rectified projections  # noqa: N815
    P2: np.ndarray  # noqa: N815
    Q: np.ndarray  # (4, 4) disparity-to-depth  # noqa: N815
    rms_px: float = float("nan")  # stereoCalibrate's RMS reprojection error

    def rectified_rig(self) -> RigCalibration:
        """The rectified rig: focal and principal point of P1, baseline from P2, doffs."""
        f = float(self.P1[0, 0])
        return RigCalibration(focal_px=f, cx_px=float(self.P1[0, 2]), cy_px=float(self.P1[1, 2]),
                              baseline_m=float(-self.P2[0, 3] / self.P2[0, 0]),
                              doffs_px=float(self.P2[0, 2] - self.P1[0, 2]),
                              width_px=self.width_px, height_px=self.height_px)


def rectification(width_px: int, height_px: int, m1: np.ndarray, d1: np.ndarray,
                  m2: np.ndarray, d2: np.ndarray, r: np.ndarray, t: np.ndarray,
                  rms_px: float = float("nan")) -> StereoCalibration:
    """Step 4: the rectification of a calibrated rig (``stereoRectify``, every pixel of the
    rectified images valid: alpha 0)."""
    size = (int(width_px), int(height_px))
    m1, m2, r = (np.asarray(a, np.float64).reshape(3, 3) for a in (m1, m2, r))
    d1, d2 = (np.asarray(a, np.float64).ravel() for a in (d1, d2))
    t = np.asarray(t, np.float64).reshape(3)
    try:
        r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(m1, d1, m2, d2, size, r, t.reshape(3, 1),
                                                    alpha=0)
    except cv2.error as e:
        raise ValueError(f"this rig cannot be rectified: {str(e).strip().splitlines()[-1]}"
                         ) from None
    return StereoCalibration(size[0], size[1], m1, d1, m2, d2, r, t, r1, r2, p1, p2, q,
                             float(rms_px))


def board_points(pattern: tuple[int, int], square_m: float) -> np.ndarray:
    """The inner corners (cols·rows, 3) of a chessboard in its own plane, m."""
    cols, rows = pattern
    grid = np.zeros((cols * rows, 3), np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    return grid


def find_board(image: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Step 1: the board's inner corners (cols·rows, 2) px to sub-pixel, or None (OpenCV 4.x
    gives (n, 1, 2), OpenCV 5 (n, 2): reshaped)."""
    grey = check_grey_image(image)
    found, corners = cv2.findChessboardCorners(grey, pattern)
    if not found:
        return None
    refined = cv2.cornerSubPix(grey, corners, (11, 11), (-1, -1), _SUBPIX)
    return np.asarray(refined, np.float32).reshape(-1, 2)


@dataclass(frozen=True, eq=False)  # arrays: compare them with numpy
class ChessboardCalibration:
    """What calibrating on chessboard pairs gave: the rig and how it was got."""

    calibration: StereoCalibration
    pairs_used: tuple[int, ...]  # indices of the pairs with the board found in both images
    left_rms_px: float
    right_rms_px: float


def calibrate_chessboard_pairs(pairs: Sequence[tuple[np.ndarray, np.ndarray]],
                               pattern: tuple[int, int] = (9, 6), square_m: float = 0.025,
                               min_pairs: int = 3) -> ChessboardCalibration:
    """Steps 1-4 on raw grey (H, W) uint8 pairs of a chessboard with `pattern` inner corners
    (cols, rows) and squares of `square_m`. A ValueError when fewer than `min_pairs` pairs
    show the whole board in both images, or the images differ in size."""
    if not pairs:
        raise ValueError("no image pairs to calibrate on")
    h, w = check_grey_image(pairs[0][0]).shape
    grid = board_points(pattern, square_m)
    objects, lefts, rights, used = [], [], [], []
    for i, (left, right) in enumerate(pairs):
        if check_grey_image(left).shape != (h, w) or check_grey_image(right).shape != (h, w):
            raise ValueError(f"pair {i}: every image must be {w} x {h} px like the first")
        a, b = find_board(left, pattern), find_board(right, pattern)
        if a is not None and b is not None:
            objects.append(grid)
            lefts.append(a)
            rights.append(b)
            used.append(i)
    if len(used) < min_pairs:
        raise ValueError(f"the {pattern[0]} x {pattern[1]} board was found in both images of "
                         f"only {len(used)} of {len(pairs)} pairs; at least {min_pairs} needed")
    size = (w, h)
    left_rms, m1, d1, _, _ = cv2.calibrateCamera(objects, lefts, size, None, None)
    right_rms, m2, d2, _, _ = cv2.calibrateCamera(objects, rights, size, None, None)
    rms, m1, d1, m2, d2, r, t, _, _ = cv2.stereoCalibrate(
        objects, lefts, rights, m1, d1, m2, d2, size, flags=cv2.CALIB_FIX_INTRINSIC)
    return ChessboardCalibration(rectification(w, h, m1, d1, m2, d2, r, t, rms), tuple(used),
                                 float(left_rms), float(right_rms))


def rectify_pair(left: np.ndarray, right: np.ndarray, calib: StereoCalibration
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Raw images warped into the rectified rig (rows correspond), same size."""
    size = (calib.width_px, calib.height_px)
    out = []
    for image, m, d, r, p in ((left, calib.M1, calib.D1, calib.R1, calib.P1),
                              (right, calib.M2, calib.D2, calib.R2, calib.P2)):
        grey = check_grey_image(image)
        if grey.shape != (calib.height_px, calib.width_px):
            raise ValueError(f"an image of {grey.shape[1]} x {grey.shape[0]} px for a "
                             f"calibration of {calib.width_px} x {calib.height_px} px")
        map_x, map_y = cv2.initUndistortRectifyMap(m, d, r, p, size, cv2.CV_32FC1)
        out.append(cv2.remap(grey, map_x, map_y, cv2.INTER_LINEAR))
    return out[0], out[1]
