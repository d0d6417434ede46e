"""The stereo front end (DESIGN §10): rectified grey pairs to scenes and 3D edge models.

:mod:`~shared.method.stereo.frontend` holds the pipeline and why it was chosen; one module per
step beside it (segments, disparity, the fit along a segment, the rig).
"""

from shared.method.stereo.disparity import DisparityParams, dense_disparity
from shared.method.stereo.frontend import (
    FrontEndParams,
    StereoEdges,
    check_pair,
    scene_lines,
    stereo_edges,
    stereo_model,
)
from shared.method.stereo.rig import RigCalibration
from shared.method.stereo.segment_disparity import (
    SegmentDisparity,
    SegmentDisparityParams,
    fit_segment_disparity,
)
from shared.method.stereo.segment_match import SegmentMatchParams, match_at_points
from shared.method.stereo.segments import SegmentParams, detect_segments

__all__ = [
    "DisparityParams",
    "FrontEndParams",
    "RigCalibration",
    "SegmentDisparity",
    "SegmentDisparityParams",
    "SegmentMatchParams",
    "SegmentParams",
    "StereoEdges",
    "check_pair",
    "dense_disparity",
    "detect_segments",
    "fit_segment_disparity",
    "match_at_points",
    "scene_lines",
    "stereo_edges",
    "stereo_model",
]
