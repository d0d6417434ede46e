"""Disparity along a segment by a robust linear fit (DESIGN §10's standard recipe).

The image of a 3D line is a 2D line whose disparity is affine in the image position along it
(1/Z is affine along the image of a 3D line, and d = f·B/Z − doffs). So the dense disparity
is sampled at K points along each segment and d(t) = a + b·t is fitted, t ∈ [0, 1] from
endpoint 1 to endpoint 2, by iteratively reweighted least squares (Huber weights, samples
beyond 3 robust standard deviations dropped): mismatches and the background seen past an
occluding edge do not drag the fit. A segment is lifted when enough samples agree, spread over
both halves of it, and the fit's robust residual is small: a segment that straddles a depth
jump is not a 3D line and is left out.

Segments within `epipolar_angle_deg` of the image rows lie along the epipolar lines: matched
on their own they are ill-conditioned (the aperture problem). SGBM's disparity along them comes
from the texture around them and its smoothness paths, and on the motorcycle pair it was
nearly as good (fitted with no bound on the residual, those within 5° of the rows: median
error 0.36 px against 0.30 px for the rest, 15 % against 11 % off by more than 3 px), so they
are handled apart rather than dropped: lifted only under a stricter fit (a smaller residual,
more inliers), which brought those within 10° to 0.22 px, as good as the rest. Where the faces beside
them have no texture at all (flat-shaded synthetic boards) they still come back, up to 0.9 px
off where vertical sides stay within 0.35 px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SegmentDisparityParams:
    """The fit along a segment. px; the angle in degrees."""

    #: samples along each segment (evenly spaced cell centres, nearest pixel)
    samples: int = 16
    iterations: int = 4
    #: a segment is lifted when at least this share of its samples are inliers
    min_inlier_frac: float = 0.5
    #: the floor of the robust residual scale: samples a quarter pixel off the line (SGBM's
    #: sub-pixel noise) are never outliers, however well the others agree
    min_sigma_px: float = 0.25
    #: segments whose robust residual is larger than this straddle a depth jump
    max_sigma_px: float = 1.0
    #: segments closer than this to the image rows (the epipolar lines) are handled apart:
    #: lifted only when their fit meets the two stricter bounds below
    epipolar_angle_deg: float = 10.0
    epipolar_max_sigma_px: float = 0.5
    epipolar_min_inlier_frac: float = 0.75


@dataclass(frozen=True, eq=False)  # arrays: compare them with numpy
class SegmentDisparity:
    """Endpoint disparities of N segments."""

    disparity_px: np.ndarray  # (N, 2) at endpoints 1 and 2; NaN where not lifted
    lifted: np.ndarray  # (N,) bool
    inliers: np.ndarray  # (N,) samples that agreed with the fit


def sample_points(lines: np.ndarray, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """The fractions t (K,) and image points (N, K, 2) px of K samples along each line."""
    t = (np.arange(samples) + 0.5) / samples
    p1, p2 = lines[:, None, :2], lines[:, None, 2:]
    return t, p1 + t[None, :, None] * (p2 - p1)


def _weighted_line_fit(t: np.ndarray, d: np.ndarray, w: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row: a, b of the weighted least-squares line d = a + b t, and whether it is posed."""
    s0 = w.sum(axis=1)
    s1 = w @ t
    s2 = w @ (t * t)
    sd = (w * d).sum(axis=1)
    std = (w * d) @ t
    det = s0 * s2 - s1 * s1
    posed = det > 1e-9
    det = np.where(posed, det, 1.0)
    b = (s0 * std - s1 * sd) / det
    a = (sd - b * s1) / np.where(s0 > 0, s0, 1.0)
    return a, b, posed


def sample_dense(disparity: np.ndarray, points_px: np.ndarray) -> np.ndarray:
    """The dense disparity (H, W) px at points (..., 2) px, nearest pixel: (...)."""
    h, w_px = disparity.shape
    col = np.clip(np.rint(points_px[..., 0]).astype(np.intp), 0, w_px - 1)
    row = np.clip(np.rint(points_px[..., 1]).astype(np.intp), 0, h - 1)
    return disparity[row, col].astype(np.float64)


def fit_segment_disparity(lines: np.ndarray, disparity: np.ndarray,
                          params: SegmentDisparityParams | None = None) -> SegmentDisparity:
    """Endpoint disparities of lines (N, 4) px from a dense disparity (H, W) px (NaN: none)."""
    p = params or SegmentDisparityParams()
    lines = np.asarray(lines, dtype=np.float64).reshape(-1, 4)
    _, pts = sample_points(lines, p.samples)
    return fit_sampled_disparity(lines, sample_dense(disparity, pts), p)


def fit_sampled_disparity(lines: np.ndarray, d: np.ndarray,
                          params: SegmentDisparityParams | None = None) -> SegmentDisparity:
    """Endpoint disparities of lines (N, 4) px from disparities (N, K) px at their K samples
    (:func:`sample_points`; NaN: none)."""
    p = params or SegmentDisparityParams()
    lines = np.asarray(lines, dtype=np.float64).reshape(-1, 4)
    n = len(lines)
    t = (np.arange(p.samples) + 0.5) / p.samples
    d = np.asarray(d, dtype=np.float64).reshape(n, p.samples)
    valid = np.isfinite(d)
    d0 = np.where(valid, d, 0.0)
    # step 1: a robust start, the line through the medians of the two halves
    half = p.samples // 2
    m1 = _row_medians(d[:, :half], valid[:, :half])
    m2 = _row_medians(d[:, half:], valid[:, half:])
    t1, t2 = float(np.mean(t[:half])), float(np.mean(t[half:]))
    b = (m2 - m1) / (t2 - t1)
    a = m1 - b * t1
    posed = np.isfinite(a) & np.isfinite(b)
    a, b = np.where(posed, a, 0.0), np.where(posed, b, 0.0)
    # step 2: IRLS with Huber weights; samples beyond 3 sigma get none
    weight = np.zeros_like(d0)
    sigma = np.full(n, np.inf)
    for _ in range(p.iterations):
        res = np.abs(d0 - (a[:, None] + b[:, None] * t[None, :]))
        mad = _row_medians(res, valid)
        sigma = np.maximum(1.4826 * np.nan_to_num(mad, nan=np.inf), p.min_sigma_px)
        scaled = res / sigma[:, None]
        weight = np.where(valid & (scaled < 3.0), np.minimum(1.0, 1.0 / np.maximum(scaled,
                                                                                1e-12)), 0.0)
        a_new, b_new, ok = _weighted_line_fit(t, d0, weight)
        a, b = np.where(ok, a_new, a), np.where(ok, b_new, b)
        posed &= ok
    # step 3: accept fits that enough samples on both halves agree with, and that are lines
    inlier = weight > 0
    count = inlier.sum(axis=1)
    both_halves = inlier[:, :half].any(axis=1) & inlier[:, half:].any(axis=1)
    dx, dy = lines[:, 2] - lines[:, 0], lines[:, 3] - lines[:, 1]
    along_rows = np.abs(dy) < np.hypot(dx, dy) * math.sin(math.radians(p.epipolar_angle_deg))
    max_sigma = np.where(along_rows, p.epipolar_max_sigma_px, p.max_sigma_px)
    min_inliers = np.where(along_rows, p.epipolar_min_inlier_frac, p.min_inlier_frac)
    lifted = (posed & both_halves & (count >= min_inliers * p.samples) & (sigma <= max_sigma))
    ends = np.stack([a, a + b], axis=1)
    ends[~lifted] = np.nan
    return SegmentDisparity(ends, lifted, count)


def _row_medians(x: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The lower median of each row's valid entries (N,); NaN for a row with none.

    A sort of the (N, K) block: ``np.nanmedian`` is several times slower on many short rows.
    """
    count = valid.sum(axis=1)
    ordered = np.sort(np.where(valid, x, np.inf), axis=1)
    mid = ordered[np.arange(len(x)), np.maximum(count - 1, 0) // 2]
    return np.where(count > 0, mid, np.nan)
