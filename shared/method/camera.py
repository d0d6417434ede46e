"""The stereo camera rig (DESIGN §3): pinhole projection and rectified triangulation.

The rig is rectified: the right camera sits `baseline_m` along the left camera's x axis
with the same orientation, so corresponding points share an image row and differ only by
the disparity d = u_left - u_right (px).

A rig mounted on a robot: optical centre `height_m` above the floor, looking along the
robot's x axis, panned about the vertical by `pan_rad` (the 12 views at a node).
`rotation_error` is the calibration error (perturbation source 8): the true optical axes
are rotated by it relative to where the robot believes them to be.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from shared.method.geometry import Pose2D


@dataclass(frozen=True)
class StereoRig:
    """Intrinsics and stereo geometry of the rig. Defaults are DESIGN §3's."""

    width_px: int = 640
    height_px: int = 480
    fx_px: float = 500.0
    fy_px: float = 500.0
    cx_px: float = 320.0
    cy_px: float = 240.0
    baseline_m: float = 0.12
    height_m: float = 1.2
    near_m: float = 0.3
    far_m: float = 12.0
    min_length_px: float = 10.0
    #: 3x3 rotation of the true camera relative to the nominal one (calibration error).
    rotation_error: np.ndarray = field(default_factory=lambda: np.eye(3))

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the usual name of the intrinsic matrix
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )

    def with_(self, **changes: object) -> StereoRig:
        return replace(self, **changes)  # type: ignore[arg-type]

    def __hash__(self) -> int:  # ndarray field: hash on the scalar part only
        return hash((self.width_px, self.height_px, self.fx_px, self.fy_px, self.cx_px,
                     self.cy_px, self.baseline_m, self.height_m))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, StereoRig):
            return NotImplemented
        return hash(self) == hash(other) and bool(
            np.array_equal(self.rotation_error, other.rotation_error)
        )


@dataclass(frozen=True)
class CameraPose:
    """Extrinsics of the left camera: world->camera rotation and optical centre (world, m)."""

    R_wc: np.ndarray  # (3, 3): p_cam = R_wc @ (p_world - centre_m)  # noqa: N815
    centre_m: np.ndarray  # (3,)

    def to_camera(self, points_world: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) camera-frame points."""
        return (np.asarray(points_world, dtype=np.float64) - self.centre_m) @ self.R_wc.T

    def to_world(self, points_cam: np.ndarray) -> np.ndarray:
        """(..., 3) camera-frame points -> (..., 3) world points."""
        return np.asarray(points_cam, dtype=np.float64) @ self.R_wc + self.centre_m

    def right(self, baseline_m: float) -> CameraPose:
        """The right camera of a rectified rig: same rotation, shifted along camera x."""
        return CameraPose(self.R_wc, self.centre_m + baseline_m * self.R_wc[0])

    @property
    def yaw_rad(self) -> float:
        z = self.R_wc[2]
        return math.atan2(z[1], z[0])


def camera_pose(robot: Pose2D, rig: StereoRig, pan_rad: float = 0.0) -> CameraPose:
    """Left-camera extrinsics for a robot pose and a head pan angle.

    The optical axis (camera z) points along yaw = theta + pan in the horizontal plane,
    camera x points to the robot's right, camera y down.
    """
    yaw = robot.theta_rad + pan_rad
    c, s = math.cos(yaw), math.sin(yaw)
    nominal = np.array([[s, -c, 0.0], [0.0, 0.0, -1.0], [c, s, 0.0]])
    return CameraPose(rig.rotation_error @ nominal, np.array([robot.x_m, robot.y_m, rig.height_m]))


def project_points(points_cam: np.ndarray, rig: StereoRig) -> np.ndarray:
    """Pinhole projection of (..., 3) camera-frame points to (..., 2) pixels (no clipping)."""
    p = np.asarray(points_cam, dtype=np.float64)
    z = p[..., 2]
    u = rig.fx_px * p[..., 0] / z + rig.cx_px
    v = rig.fy_px * p[..., 1] / z + rig.cy_px
    return np.stack([u, v], axis=-1)


def triangulate(left_px: np.ndarray, disparity_px: np.ndarray, rig: StereoRig) -> np.ndarray:
    """Rectified stereo triangulation.

    left_px: (..., 2) left-image points; disparity_px: (...) u_left - u_right (> 0).
    Returns (..., 3) points in the left camera frame (m).
    """
    left = np.asarray(left_px, dtype=np.float64)
    d = np.asarray(disparity_px, dtype=np.float64)
    z = rig.fx_px * rig.baseline_m / d
    x = (left[..., 0] - rig.cx_px) * z / rig.fx_px
    y = (left[..., 1] - rig.cy_px) * z / rig.fy_px
    return np.stack([x, y, z], axis=-1)


def pan_angles_rad(views: int = 12) -> np.ndarray:
    """The head pan angles of the views at a node: every 360/views degrees."""
    return np.arange(views) * (2.0 * np.pi / views)
