"""The rectified stereo rig a pair of images was taken with (DESIGN §2, §10).

After rectification both cameras share the focal length and the image rows; the right camera
sits `baseline_m` along the left camera's x axis. Its principal point may lie `doffs_px` further
right than the left one's (Middlebury's ``doffs``, OpenCV's ``P2[0, 2] - P1[0, 2]``), so a point
at depth Z has disparity d = u_left − u_right = f·B / Z − doffs, i.e. Z = f·B / (d + doffs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.method.camera import StereoRig, triangulate


@dataclass(frozen=True)
class RigCalibration:
    """Intrinsics of the rectified left camera and the stereo geometry (px, m)."""

    focal_px: float
    cx_px: float
    cy_px: float
    baseline_m: float
    doffs_px: float = 0.0
    width_px: int = 640
    height_px: int = 480

    def __post_init__(self) -> None:
        if not (self.focal_px > 0 and self.baseline_m > 0):
            raise ValueError(f"a rig needs focal_px > 0 and baseline_m > 0, got "
                             f"{self.focal_px} px and {self.baseline_m} m")
        if not (self.width_px > 0 and self.height_px > 0):
            raise ValueError(f"a rig needs a positive image size, got "
                             f"{self.width_px} x {self.height_px} px")

    def stereo_rig(self) -> StereoRig:
        """The same rig as the simulation's :class:`StereoRig` (square pixels, no doffs)."""
        return StereoRig(width_px=self.width_px, height_px=self.height_px, fx_px=self.focal_px,
                         fy_px=self.focal_px, cx_px=self.cx_px, cy_px=self.cy_px,
                         baseline_m=self.baseline_m)

    def depth_m(self, disparity_px: np.ndarray) -> np.ndarray:
        """Depth Z (m) of disparities (px); not finite where d + doffs ≤ 0."""
        d = np.asarray(disparity_px, dtype=np.float64) + self.doffs_px
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(d > 0, self.focal_px * self.baseline_m / d, np.nan)

    def disparity_px(self, depth_m: np.ndarray) -> np.ndarray:
        """The disparity (px) of points at depth Z (m): the inverse of :meth:`depth_m`."""
        return self.focal_px * self.baseline_m / np.asarray(depth_m, np.float64) - self.doffs_px

    def triangulate(self, left_px: np.ndarray, disparity_px: np.ndarray) -> np.ndarray:
        """(..., 2) left-image points and (...) disparities -> (..., 3) left-camera points (m).

        Points with d + doffs ≤ 0 (at or beyond infinity) come back NaN.
        """
        d = np.asarray(disparity_px, dtype=np.float64) + self.doffs_px
        safe = np.where(d > 0, d, np.nan)
        return triangulate(left_px, safe, self.stereo_rig())
