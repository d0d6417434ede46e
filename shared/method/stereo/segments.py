"""2D scene segments from one rectified grey image (DESIGN §10; the paper's Canny step).

Two detectors: OpenCV's line segment detector (LSD, ``createLineSegmentDetector``: sub-pixel
endpoints, one segment per straight edge) and Canny + probabilistic Hough (``HoughLinesP``:
integer endpoints, cheaper on sparse images). On the Middlebury motorcycle pair LSD's segments
lifted with a lower endpoint disparity error, so it is the default (see
:mod:`shared.method.stereo.frontend`). OpenCV 4.x returns ``(N, 1, 4)``, OpenCV 5 ``(N, 4)``:
both are reshaped to ``(N, 4)`` x1, y1, x2, y2 px (pixel centres at integers).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

DETECTORS = ("lsd", "hough")


@dataclass(frozen=True)
class SegmentParams:
    """How segments are detected. Lengths in px, angles in degrees."""

    detector: str = "lsd"
    #: segments shorter than this are not seen (DESIGN §3's 10 px)
    min_length_px: float = 10.0
    #: LSD works on the image scaled by this (OpenCV's default 0.8): smaller is cheaper (about
    #: as the square) and finds fewer, coarser segments
    lsd_scale: float = 0.8
    #: Canny's hysteresis thresholds (grey levels) and Hough's votes, for ``hough``
    canny_low: float = 50.0
    canny_high: float = 150.0
    hough_votes: int = 30
    hough_max_gap_px: float = 3.0

    def __post_init__(self) -> None:
        if self.detector not in DETECTORS:
            raise ValueError(f"unknown segment detector {self.detector!r}: one of {DETECTORS}")
        if not 0.1 <= self.lsd_scale <= 1.0:
            raise ValueError(f"lsd_scale must be in [0.1, 1], got {self.lsd_scale}")


def check_grey_image(image: np.ndarray, name: str = "image") -> np.ndarray:
    """The image as a contiguous (H, W) uint8 array, or a ValueError saying what is wrong."""
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise ValueError(f"{name} must be 8-bit grey (uint8), got {a.dtype}")
    if a.ndim != 2 or min(a.shape) < 8:
        raise ValueError(f"{name} must be one (H, W) grey channel of at least 8 x 8 px, "
                         f"got shape {a.shape}")
    return np.ascontiguousarray(a)


def _as_lines(found: np.ndarray | None) -> np.ndarray:
    if found is None:
        return np.zeros((0, 4))
    return np.asarray(found, dtype=np.float64).reshape(-1, 4)


def detect_segments(image: np.ndarray, params: SegmentParams | None = None) -> np.ndarray:
    """Line segments (N, 4) px of a grey (H, W) uint8 image, those shorter than the minimum
    length dropped."""
    p = params or SegmentParams()
    grey = check_grey_image(image)
    if p.detector == "lsd":
        lsd = cv2.createLineSegmentDetector(cv2.LSD_REFINE_STD, p.lsd_scale)
        lines = _as_lines(lsd.detect(grey)[0])
    else:
        edges = cv2.Canny(grey, p.canny_low, p.canny_high)
        lines = _as_lines(cv2.HoughLinesP(edges, 1.0, np.pi / 180.0, p.hough_votes,
                                          minLineLength=p.min_length_px,
                                          maxLineGap=p.hough_max_gap_px))
    length = np.hypot(lines[:, 2] - lines[:, 0], lines[:, 3] - lines[:, 1])
    return lines[length >= p.min_length_px]
