"""Frames and rigid transforms (DESIGN §2), and the Liang–Barsky interval every clipper of
segments to half-spaces uses (image, view frustum, depth range, a face's quad).

World frame: x east, y north, z up. Robot frame: x forward, y left, z up (REP-103).
Camera frame: OpenCV convention, z along the optical axis, x right, y down.
All angles in radians, all lengths in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pose2D:
    """A planar pose: position (m) and heading (rad, CCW from world x)."""

    x_m: float
    y_m: float
    theta_rad: float

    def as_array(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m, self.theta_rad], dtype=np.float64)

    @staticmethod
    def from_array(a: np.ndarray | list[float] | tuple[float, ...]) -> Pose2D:
        return Pose2D(float(a[0]), float(a[1]), float(a[2]))


def wrap_angle(angle_rad: float | np.ndarray) -> float | np.ndarray:
    """Wrap to [-pi, pi)."""
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi if isinstance(
        angle_rad, np.ndarray
    ) else (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def rot2(theta_rad: float) -> np.ndarray:
    """2x2 rotation matrix R(theta)."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[c, -s], [s, c]])


def world_to_robot(points_xy: np.ndarray, pose: Pose2D) -> np.ndarray:
    """Paper Eq. 2 written the standard way: p_robot = R(theta)^T (p_world - t).

    points_xy: (..., 2) world coordinates (m). Returns (..., 2) robot-frame coordinates.
    """
    d = np.asarray(points_xy, dtype=np.float64) - np.array([pose.x_m, pose.y_m])
    return d @ rot2(pose.theta_rad)  # row vectors: (R^T d^T)^T = d R


def robot_to_world(points_xy: np.ndarray, pose: Pose2D) -> np.ndarray:
    """Inverse of :func:`world_to_robot`."""
    p = np.asarray(points_xy, dtype=np.float64)
    return p @ rot2(pose.theta_rad).T + np.array([pose.x_m, pose.y_m])


def compose(pose: Pose2D, delta_robot: Pose2D) -> Pose2D:
    """Apply a robot-frame displacement to a pose (pose ⊕ delta)."""
    dx, dy = rot2(pose.theta_rad) @ np.array([delta_robot.x_m, delta_robot.y_m])
    return Pose2D(
        pose.x_m + float(dx),
        pose.y_m + float(dy),
        float(wrap_angle(pose.theta_rad + delta_robot.theta_rad)),
    )


def relative_pose(reference: Pose2D, pose: Pose2D) -> Pose2D:
    """`pose` expressed in the frame of `reference` (reference ⊖ pose)."""
    dx, dy = world_to_robot(np.array([pose.x_m, pose.y_m]), reference)
    return Pose2D(float(dx), float(dy), float(wrap_angle(pose.theta_rad - reference.theta_rad)))


def clip_interval(g0: np.ndarray, dg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Liang–Barsky: the interval [t_lo, t_hi] ⊂ [0, 1] of each segment p(t) = p0 + t·d that
    lies in every half-space g(p) >= 0, given g along the segment, g0 + t·dg (N, K): a row a
    segment, a column a half-space linear in the point. Empty (t_hi <= t_lo) where none of
    the segment is inside; t_hi = -1 where a half-space's border is parallel to the segment
    and the segment is outside it."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -g0 / dg
    t_lo = np.max(np.where(dg > 0, t, 0.0), axis=1, initial=0.0)
    t_hi = np.min(np.where(dg < 0, t, 1.0), axis=1, initial=1.0)
    return t_lo, np.where(np.any((dg == 0) & (g0 < 0), axis=1), -1.0, t_hi)


def rotation_xyz(rx_rad: float, ry_rad: float, rz_rad: float) -> np.ndarray:
    """3x3 rotation R = Rz @ Ry @ Rx (small calibration rotations about each axis)."""
    cx, sx = math.cos(rx_rad), math.sin(rx_rad)
    cy, sy = math.cos(ry_rad), math.sin(ry_rad)
    cz, sz = math.cos(rz_rad), math.sin(rz_rad)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx
