"""The stereo front end (DESIGN §10): a rectified grey pair to a scene and a 3D edge model.

The paper's robot used Canny edges and a "stretch window correlation" stereo match; here:

1. segments of the left image (:mod:`~shared.method.stereo.segments`, LSD by default);
2. a dense disparity of the pair (:mod:`~shared.method.stereo.disparity`, SGBM by default);
3. each segment's endpoint disparities by a robust linear fit of the disparity sampled along
   it (:mod:`~shared.method.stereo.segment_disparity`);
4. the endpoints triangulated with the rig (:mod:`~shared.method.stereo.rig`).

Why this recipe and not epipolar segment matching (segments detected in both images, paired
along the rows by angle and overlap, scored by correlation): on the Middlebury motorcycle pair
(`stereonav edges`, 431 LSD segments longer than 20 px) the fit along SGBM's disparity lifted
93 % of them with a median endpoint disparity error of 0.23 px, while a prototype segment
matcher lifted 59 % at 0.36 px: a segment broken differently in the two images, or missing in
one, has no partner, where the dense disparity still holds along it. The block matcher
(``bm``) lifted 78 % at 0.18 px for about half of SGBM's cost; SGBM at half size
(``pyramid_levels=1``) 86 % at 0.41 px for about a fifth of it. The dense match is the
costly step (measured with ``python -m services.cli.bench.stereo_frontend``).

The outputs are what the recognition already consumes: the scene is the left image's
segments ``(K, 4)`` px (:func:`scene_lines`, like ``shared.sim.stereo_head.capture_scene``), the model
a :class:`~shared.method.topomap.StereoModel` of ``(N, 2, 3)`` float32 segments in the left camera
frame, m (:func:`stereo_model`, like ``shared.sim.stereo_head.capture_model``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shared.method.stereo.disparity import DisparityParams, dense_disparity
from shared.method.stereo.rig import RigCalibration
from shared.method.stereo.segment_disparity import (
    SegmentDisparityParams,
    fit_sampled_disparity,
    fit_segment_disparity,
    sample_dense,
    sample_points,
)
from shared.method.stereo.segment_match import SegmentMatchParams, match_at_points
from shared.method.stereo.segments import SegmentParams, check_grey_image, detect_segments
from shared.method.topomap import StereoModel


@dataclass(frozen=True)
class FrontEndParams:
    """Every setting of the front end, by step."""

    segments: SegmentParams = field(default_factory=SegmentParams)
    disparity: DisparityParams = field(default_factory=DisparityParams)
    fit: SegmentDisparityParams = field(default_factory=SegmentDisparityParams)
    #: None: the fit reads the dense disparity; set: the dense disparity (at half size, say)
    #: is only a prior, matched again at full size at the fit's samples
    #: (:mod:`~shared.method.stereo.segment_match`)
    match: SegmentMatchParams | None = None
    #: lifted endpoints nearer or farther than this are not kept in a model (m)
    near_m: float = 0.3
    far_m: float = 24.0


@dataclass(frozen=True, eq=False)  # arrays: compare them with numpy
class StereoEdges:
    """Every left-image segment of a pair, with what stereo made of it."""

    lines_px: np.ndarray  # (N, 4) x1, y1, x2, y2 px in the left image
    disparity_px: np.ndarray  # (N, 2) endpoint disparities; NaN where not lifted
    segments_cam_m: np.ndarray  # (N, 2, 3) left-camera frame, m; NaN where not lifted
    lifted: np.ndarray  # (N,) bool

    def model(self, pan_rad: float = 0.0) -> StereoModel:
        """The 3D stereo edge model of the lifted segments."""
        return StereoModel(self.segments_cam_m[self.lifted].astype(np.float32), pan_rad)


def check_pair(left: np.ndarray, right: np.ndarray, calib: RigCalibration
               ) -> tuple[np.ndarray, np.ndarray]:
    """Both images as (H, W) uint8 of the calibration's size, or a ValueError saying why."""
    left = check_grey_image(left, "left image")
    right = check_grey_image(right, "right image")
    if left.shape != right.shape:
        raise ValueError(f"left and right images differ in size: {left.shape} vs {right.shape}")
    expected = (calib.height_px, calib.width_px)
    if left.shape != expected:
        raise ValueError(f"the images are {left.shape[1]} x {left.shape[0]} px but the "
                         f"calibration is for {calib.width_px} x {calib.height_px} px")
    return left, right


def stereo_edges(left: np.ndarray, right: np.ndarray, calib: RigCalibration,
                 params: FrontEndParams | None = None) -> StereoEdges:
    """The front end, steps 1-4, on a rectified grey pair (H, W) uint8."""
    p = params or FrontEndParams()
    left, right = check_pair(left, right, calib)
    # step 1: the left image's segments
    lines = detect_segments(left, p.segments)
    # steps 2-3: the disparity along each (a dense match, or a coarse one refined at the
    # samples), fitted as a line
    dense = dense_disparity(left, right, p.disparity)
    if p.match is None:
        fit = fit_segment_disparity(lines, dense, p.fit)
    else:
        _, points = sample_points(lines, p.fit.samples)
        sampled = match_at_points(left, right, points, sample_dense(dense, points), p.match)
        fit = fit_sampled_disparity(lines, sampled, p.fit)
    # step 4: triangulate the endpoints; drop what lies outside the working depth range
    segments = calib.triangulate(lines.reshape(-1, 2, 2), fit.disparity_px)
    z = segments[..., 2]
    with np.errstate(invalid="ignore"):
        lifted = fit.lifted & np.all((z > p.near_m) & (z < p.far_m), axis=1)
    disparity = np.where(lifted[:, None], fit.disparity_px, np.nan)
    segments[~lifted] = np.nan
    return StereoEdges(lines, disparity, segments, lifted)


def scene_lines(left: np.ndarray, params: FrontEndParams | None = None) -> np.ndarray:
    """The sampled scene (K, 4) px of a left image: what ``capture_scene`` gives the
    recognition."""
    p = params or FrontEndParams()
    return detect_segments(left, p.segments)


def stereo_model(left: np.ndarray, right: np.ndarray, calib: RigCalibration,
                 pan_rad: float = 0.0, params: FrontEndParams | None = None) -> StereoModel:
    """The 3D stereo edge model of a pair: what ``capture_model`` gives exploration."""
    return stereo_edges(left, right, calib, params).model(pan_rad)
