"""Stereo pairs for the front end's tests: real ones with ground truth, synthetic ones of known
geometry.

scikit-image ships the Middlebury 2014 motorcycle pair with its ground-truth disparity
(:func:`motorcycle_grey`); :func:`endpoint_errors` measures a front end against it.

The synthetic pairs are rectified pairs of flat-shaded 3D quads of known geometry. Each quad is a planar polygon with one albedo, so its edges are intensity steps; a nearer quad
hides what is behind it (painter's order, far to near). Rendering is supersampled ×4 and
area-averaged (anti-aliased edges), then blurred and given sensor noise. Beside the images: the
left image's true disparity as a per-face affine map (1/Z is affine in the image over a plane)
and the face seen at each pixel, so a test can ask the true disparity at any sub-pixel point.
Pixel centres are at integer coordinates, as in the camera model.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from shared.method.stereo import RigCalibration

SUPERSAMPLE = 4


@dataclass(frozen=True)
class Quad:
    corners_cam_m: np.ndarray  # (4, 3) left-camera frame, m, in order around the polygon
    albedo: float  # grey level 0-255


@dataclass(frozen=True)
class SyntheticPair:
    left: np.ndarray  # (H, W) uint8
    right: np.ndarray  # (H, W) uint8
    face_px: np.ndarray  # (H, W) int: index of the quad seen at each left pixel, -1 none
    planes: np.ndarray  # (Q, 3): disparity d = a·u + b·v + c over quad q's plane (left)
    calib: RigCalibration

    def disparity_at(self, points_px: np.ndarray, face: np.ndarray) -> np.ndarray:
        """True disparity (...) px at left points (..., 2) on faces (...)."""
        pl = self.planes[face]
        return pl[..., 0] * points_px[..., 0] + pl[..., 1] * points_px[..., 1] + pl[..., 2]


def _project(points_cam: np.ndarray, calib: RigCalibration, right: bool) -> np.ndarray:
    p = np.asarray(points_cam, dtype=np.float64)
    x = p[..., 0] - (calib.baseline_m if right else 0.0)
    cx = calib.cx_px + (calib.doffs_px if right else 0.0)
    return np.stack([calib.focal_px * x / p[..., 2] + cx,
                     calib.focal_px * p[..., 1] / p[..., 2] + calib.cy_px], axis=-1)


def _disparity_plane(corners: np.ndarray, calib: RigCalibration) -> np.ndarray:
    """a, b, c of d(u, v) over the quad's plane n·X = k: 1/Z = n·ray / k, d = f·B/Z − doffs."""
    n = np.cross(corners[1] - corners[0], corners[2] - corners[0])
    k = float(n @ corners[0])
    f, fb = calib.focal_px, calib.focal_px * calib.baseline_m
    a = fb * n[0] / (f * k)
    b = fb * n[1] / (f * k)
    c = fb * (n[2] - n[0] * calib.cx_px / f - n[1] * calib.cy_px / f) / k - calib.doffs_px
    return np.array([a, b, c])


def _fill(canvas: np.ndarray, uv: np.ndarray, value: float) -> None:
    # supersampled pixel k covers [k, k+1) of the fine grid: a point at u (centre-integer,
    # coarse) lies at (u + 0.5)·S − 0.5 in fillPoly's centre-integer fine coordinates
    fine = ((uv + 0.5) * SUPERSAMPLE - 0.5) * 256.0
    cv2.fillPoly(canvas, [np.rint(fine).astype(np.int32)], float(value), lineType=cv2.LINE_8,
                 shift=8)


def render_pair(quads: list[Quad], calib: RigCalibration, rng: np.random.Generator, *,
                background: float = 90.0, noise_sigma: float = 1.0,
                blur_sigma_px: float = 0.6) -> SyntheticPair:
    """Render the quads (all in front of both cameras) into a rectified pair."""
    h, w = calib.height_px, calib.width_px
    order = sorted(range(len(quads)), key=lambda i: -float(quads[i].corners_cam_m[:, 2].mean()))
    images = []
    face = np.full((h * SUPERSAMPLE, w * SUPERSAMPLE), -1, np.int32)
    for right in (False, True):
        fine = np.full((h * SUPERSAMPLE, w * SUPERSAMPLE), background, np.float32)
        for i in order:
            uv = _project(quads[i].corners_cam_m, calib, right)
            _fill(fine, uv, quads[i].albedo)
            if not right:
                _fill(face, uv, i)
        coarse = cv2.resize(fine, (w, h), interpolation=cv2.INTER_AREA)
        if blur_sigma_px > 0:
            coarse = cv2.GaussianBlur(coarse, (0, 0), blur_sigma_px)
        coarse = coarse + rng.normal(0.0, noise_sigma, coarse.shape)
        images.append(np.clip(np.rint(coarse), 0, 255).astype(np.uint8))
    centre = SUPERSAMPLE // 2  # the fine pixel nearest each coarse pixel's centre
    planes = np.array([_disparity_plane(q.corners_cam_m, calib) for q in quads])
    return SyntheticPair(images[0], images[1], face[centre::SUPERSAMPLE, centre::SUPERSAMPLE],
                         planes, calib)


def rectangle(centre_m: tuple[float, float, float], width_m: float, height_m: float,
              yaw_rad: float, albedo: float) -> Quad:
    """An upright rectangle (vertical sides) centred at a camera-frame point, turned by yaw
    about the vertical (camera y) axis."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    along = np.array([c, 0.0, s]) * width_m / 2.0
    up = np.array([0.0, height_m / 2.0, 0.0])
    o = np.asarray(centre_m, dtype=np.float64)
    return Quad(np.array([o - along - up, o + along - up, o + along + up, o - along + up]),
                albedo)


def motorcycle_grey() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """scikit-image's Middlebury motorcycle pair in grey and its ground-truth disparity."""
    data = pytest.importorskip("skimage.data", reason="scikit-image (the dev extra) ships "
                               "the Middlebury motorcycle pair")
    left, right, disparity = data.stereo_motorcycle()
    return (cv2.cvtColor(left, cv2.COLOR_RGB2GRAY), cv2.cvtColor(right, cv2.COLOR_RGB2GRAY),
            disparity)


def endpoint_errors(lines: np.ndarray, disparity_px: np.ndarray, truth: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The segments longer than 20 px (mask) and, at the endpoints of those lifted, the
    absolute disparity error against the ground truth at the nearest pixel (where known)."""
    lines = np.asarray(lines, np.float64).reshape(-1, 4)
    disparity_px = np.asarray(disparity_px, np.float64).reshape(-1, 2)
    long = np.hypot(lines[:, 2] - lines[:, 0], lines[:, 3] - lines[:, 1]) > 20.0
    ends = lines.reshape(-1, 2, 2)
    col = np.clip(np.rint(ends[..., 0]).astype(int), 0, truth.shape[1] - 1)
    row = np.clip(np.rint(ends[..., 1]).astype(int), 0, truth.shape[0] - 1)
    lifted = long & np.all(np.isfinite(disparity_px), axis=1)
    err = np.abs(disparity_px[lifted] - truth[row, col][lifted]).ravel()
    return long, err[np.isfinite(err)]
