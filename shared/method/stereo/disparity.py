"""Dense disparity of a rectified grey pair (DESIGN §10): OpenCV's semi-global matcher.

``sgbm`` is ``StereoSGBM`` in its 3-way mode (the fastest of its modes; on the motorcycle pair
as accurate along segments as the full 8-path one); ``bm`` is the block matcher
``StereoBM``, cheaper, with fewer segments lifted. Disparity is d = u_left − u_right px,
measured for the left image; pixels without a match are NaN.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

MATCHERS = ("sgbm", "bm")


@dataclass(frozen=True)
class DisparityParams:
    """The dense matcher and its search range (px)."""

    matcher: str = "sgbm"
    min_disparity_px: int = 0
    #: the search range: a multiple of 16 (OpenCV's rule)
    num_disparities: int = 64
    #: matching window side (px, odd): 3 lifted as many segments as 5 or 7 at the same error
    block_size: int = 3
    uniqueness_ratio: int = 5
    #: match at 1/2**levels of the size (pyrDown), the disparity scaled back: each level
    #: makes the match ~8x cheaper (a quarter of the pixels, half the search range) and its
    #: disparities coarser
    pyramid_levels: int = 0

    def __post_init__(self) -> None:
        if self.matcher not in MATCHERS:
            raise ValueError(f"unknown disparity matcher {self.matcher!r}: one of {MATCHERS}")
        if self.num_disparities <= 0 or self.num_disparities % 16:
            raise ValueError(f"num_disparities must be a positive multiple of 16, got "
                             f"{self.num_disparities}")
        if self.block_size < 3 or self.block_size % 2 == 0:
            raise ValueError(f"block_size must be odd and at least 3, got {self.block_size}")
        if not 0 <= self.pyramid_levels <= 2:
            raise ValueError(f"pyramid_levels must be 0, 1 or 2, got {self.pyramid_levels}")


def dense_disparity(left: np.ndarray, right: np.ndarray,
                    params: DisparityParams | None = None) -> np.ndarray:
    """Disparity (H, W) float32 px of the left image of a rectified uint8 pair; NaN: no match."""
    p = params or DisparityParams()
    if p.pyramid_levels:
        factor = 2**p.pyramid_levels
        small_l, small_r = left, right
        for _ in range(p.pyramid_levels):
            small_l, small_r = cv2.pyrDown(small_l), cv2.pyrDown(small_r)
        coarse = replace(p, pyramid_levels=0, min_disparity_px=p.min_disparity_px // factor,
                         num_disparities=max(16, p.num_disparities // factor // 16 * 16))
        small = dense_disparity(small_l, small_r, coarse) * float(factor)
        # each fine pixel takes the coarse pixel it lies in (NaN stays NaN)
        rows = np.minimum(np.arange(left.shape[0]) // factor, small.shape[0] - 1)
        cols = np.minimum(np.arange(left.shape[1]) // factor, small.shape[1] - 1)
        return small[np.ix_(rows, cols)]
    if p.matcher == "sgbm":
        area = p.block_size * p.block_size
        matcher: cv2.StereoMatcher = cv2.StereoSGBM.create(
            minDisparity=p.min_disparity_px, numDisparities=p.num_disparities,
            blockSize=p.block_size, P1=8 * area, P2=32 * area,
            uniquenessRatio=p.uniqueness_ratio, speckleWindowSize=0,
            mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    else:
        # BM needs a window of at least 5 px and gets a noisier map from a smaller one
        bm = cv2.StereoBM.create(p.num_disparities, max(p.block_size, 9))
        bm.setMinDisparity(p.min_disparity_px)
        bm.setUniquenessRatio(p.uniqueness_ratio)
        matcher = bm
    raw = matcher.compute(left, right)  # int16, 4 fractional bits
    disparity = raw.astype(np.float32) / 16.0
    # OpenCV marks a pixel without a match with minDisparity - 1
    disparity[raw < 16 * p.min_disparity_px] = np.nan
    return disparity
