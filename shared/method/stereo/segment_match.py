"""Disparity matched only where it is used: at the samples along each segment (DESIGN §10).

The fit along a segment (:mod:`~shared.method.stereo.segment_disparity`) reads the disparity at
16 points of each segment, a few thousand points of a 0.3 Mpx image, yet the dense matcher
pays for every pixel and every disparity. Here a coarse dense disparity (SGBM at half size,
about a fifth of the full-size cost) gives each sample a prior, and a small window around the
sample is matched at full resolution against the right image only within `radius_px` of it:

1. d0 = the coarse disparity at the sample (NaN: the sample is left out);
2. for each integer candidate d within d0 ± radius, the sum of absolute differences of the
   (2h+1)² window at (x, y) in the left image and at (x − d, y) in the right one;
3. the best candidate, refined to sub-pixel by the equiangular fit through its cost and
   its neighbours'; a best candidate at the edge of the search (the prior was off by more than
   the radius) or a flat cost (no texture in the window) is left out.

This gives back the full-size match's precision where the coarse one halves it, for the
price of the coarse one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SegmentMatchParams:
    """The match at the samples. px."""

    #: candidates within this of the coarse disparity (the coarse match's error, px)
    radius_px: int = 3
    #: the window's half side: (2h+1)² px
    half_window_px: int = 2
    #: a best cost within this share of the worst one is a flat cost (no texture)
    min_contrast: float = 0.05

    def __post_init__(self) -> None:
        if not 1 <= self.radius_px <= 16:
            raise ValueError(f"radius_px must be 1-16, got {self.radius_px}")
        if not 1 <= self.half_window_px <= 5:
            raise ValueError(f"half_window_px must be 1-5, got {self.half_window_px}")


def match_at_points(left: np.ndarray, right: np.ndarray, points_px: np.ndarray,
                    prior_px: np.ndarray, params: SegmentMatchParams | None = None
                    ) -> np.ndarray:
    """Disparities (...) px at left-image points (..., 2) px (nearest pixel) of a rectified
    uint8 pair, searched within `radius_px` of `prior_px` (...); NaN where there is none."""
    p = params or SegmentMatchParams()
    h, r = p.half_window_px, p.radius_px
    shape = prior_px.shape
    pts = points_px.reshape(-1, 2)
    prior = prior_px.reshape(-1)
    out = np.full(len(prior), np.nan)
    rows_px, cols_px = left.shape
    x = np.rint(pts[:, 0]).astype(np.intp)
    y = np.rint(pts[:, 1]).astype(np.intp)
    d0 = np.rint(np.nan_to_num(prior, nan=-1e6)).astype(np.intp)
    # the window and every candidate's window inside both images
    ok = (np.isfinite(prior) & (y >= h) & (y < rows_px - h) & (x >= h) & (x < cols_px - h)
          & (x - d0 - r - h >= 0) & (x - d0 + r + h < cols_px))
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return out.reshape(shape)
    x, y, d0 = x[idx], y[idx], d0[idx]
    # step 2: the cost of every candidate, (P, 2r + 1), from one gather of each image: the
    # window, and the right image's strip that every candidate's window lies in
    w = 2 * h + 1
    rows = y[:, None] + np.arange(-h, h + 1)[None, :]  # (P, w)
    patch = left[rows[:, :, None], x[:, None, None] + np.arange(-h, h + 1)].astype(np.int16)
    start = x - d0 - r - h  # the strip's first column: the largest candidate's window
    strip = right[rows[:, :, None], start[:, None, None] + np.arange(w + 2 * r)]
    strip = strip.astype(np.int16)  # (P, w, w + 2r)
    n_c = 2 * r + 1
    cost = np.empty((len(idx), n_c))
    for c in range(n_c):  # candidate d0 + r - c starts c columns into the strip
        cost[:, n_c - 1 - c] = np.abs(strip[:, :, c:c + w] - patch).sum(axis=(1, 2))
    candidates = d0[:, None] + np.arange(-r, r + 1)[None, :]  # (P, C)
    # step 3: the best, to sub-pixel; none at the edge of the search or on a flat cost
    best = np.argmin(cost, axis=1)
    inner = (best > 0) & (best < 2 * r)
    flat = cost.min(axis=1) >= (1.0 - p.min_contrast) * cost.max(axis=1)
    keep = inner & ~flat
    b = np.clip(best, 1, 2 * r - 1)
    at = np.arange(len(best))
    c_m, c_0, c_p = cost[at, b - 1], cost[at, b], cost[at, b + 1]
    # a sum of absolute differences is V-shaped near its minimum: the equiangular fit (two
    # lines of opposite slope) has less pull to whole pixels than a parabola
    rise = np.maximum(c_m, c_p) - c_0
    shift = np.where(rise > 0, 0.5 * (c_m - c_p) / np.where(rise > 0, rise, 1.0), 0.0)
    found = candidates[at, b] + np.clip(shift, -0.5, 0.5)
    out[idx[keep]] = found[keep]
    return out.reshape(shape)
