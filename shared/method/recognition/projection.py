"""Model views (paper §3.2, step 2's input, and Fig. 2's model lines): a 3D stereo edge model
clipped to the camera's view frustum, projected to image lines, and rotated out of plane about
its vertical axis (the model views of the out-of-plane orientation search, Eq. 3/4).

Segments are camera-frame ``(N, 2, 3)`` m (x right, y down, z forward); lines ``(N, 4)`` px.
"""

from __future__ import annotations

import math

import numpy as np

from shared.method.camera import StereoRig, project_points
from shared.method.geometry import clip_interval


def clip_to_view(segments_cam: np.ndarray, rig: StereoRig) -> tuple[np.ndarray, np.ndarray]:
    """Clip camera-frame segments (N, 2, 3) m to the view frustum of the rig.

    Exact Liang–Barsky in 3D against the near plane and the four planes through the camera
    centre and the image border (each a half-space linear in the point, so linear along a
    segment). Returns the clipped segments (K, 2, 3) and their indices (K,) into the input.
    """
    seg = np.asarray(segments_cam, dtype=np.float64).reshape(-1, 2, 3)
    p0, p1 = seg[:, 0], seg[:, 1]
    w, h = float(rig.width_px), float(rig.height_px)
    # half-spaces g(p) = c · p + c0 >= 0 in camera coordinates
    planes = np.array(
        [
            [0.0, 0.0, 1.0, -rig.near_m],
            [rig.fx_px, 0.0, rig.cx_px, 0.0],  # u >= 0
            [-rig.fx_px, 0.0, w - rig.cx_px, 0.0],  # u <= W
            [0.0, rig.fy_px, rig.cy_px, 0.0],  # v >= 0
            [0.0, -rig.fy_px, h - rig.cy_px, 0.0],  # v <= H
        ]
    )
    g0 = p0 @ planes[:, :3].T + planes[:, 3]  # (N, 5)
    dg = p1 @ planes[:, :3].T + planes[:, 3] - g0
    t_lo, t_hi = clip_interval(g0, dg)
    idx = np.flatnonzero(t_hi > t_lo)
    d = p1[idx] - p0[idx]
    out = np.stack([p0[idx] + t_lo[idx, None] * d, p0[idx] + t_hi[idx, None] * d], axis=1)
    return out, idx


def project_segments(
    segments_cam: np.ndarray, rig: StereoRig, min_length_px: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Clip camera-frame segments (N, 2, 3) m to the view (:func:`clip_to_view`) and project.

    Returns lines (K, 4) px and index (K,) into the input; lines shorter than `min_length_px`
    (default: the rig's) are dropped.
    """
    min_len = rig.min_length_px if min_length_px is None else min_length_px
    clipped, idx = clip_to_view(segments_cam, rig)
    if idx.size == 0:
        return np.zeros((0, 4)), idx
    uv = project_points(clipped, rig).reshape(-1, 4)
    keep = np.hypot(uv[:, 2] - uv[:, 0], uv[:, 3] - uv[:, 1]) >= min_len
    return uv[keep], idx[keep]


def rotate_model(segments_cam: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotate a 3D model (N, 2, 3) about the vertical axis through its 3D centroid.

    The vertical axis is camera −y (world z, up); a positive angle turns the model
    counter-clockwise seen from above (its forward side towards camera −x). Seeing the model
    so rotated is (to first order) seeing the scene from a camera orbited clockwise about the
    centroid: displaced to the robot's LEFT by ≈ depth·angle and turned right to face it.
    """
    seg = np.asarray(segments_cam, dtype=np.float64)
    if seg.size == 0:
        return seg.reshape(0, 2, 3)
    centre = seg.reshape(-1, 3).mean(axis=0)
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    # rotation about -y by +angle: x' = x c - z s, z' = x s + z c
    rot = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
    return (seg - centre) @ rot.T + centre


def model_view(
    segments_cam: np.ndarray, angle_deg: float, rig: StereoRig | None = None
) -> np.ndarray:
    """The 2D lines (K, 4) px of a 3D model rotated out of plane by `angle_deg`, reprojected
    with the nominal rig, clipped to the image and the near plane, short lines dropped."""
    rig = rig or StereoRig()
    lines, _ = project_segments(rotate_model(segments_cam, math.radians(angle_deg)), rig)
    return lines
