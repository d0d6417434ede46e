"""The reference model placed over the scene at the estimated alignment (paper Fig. 8, live):
what the Foxglove view and the console draw over the camera.

A step report names the reference model (node, view), the best job's out-of-plane angle, and
where that job put the model's reference point in the scene and at which scale. The model
rotated by that angle and reprojected (``shared.method.recognition.model_view``) is then mapped
point by point: ``p -> position + scale · (p − model_reference)``.
"""

from __future__ import annotations

import math

import numpy as np

from shared.bus.schemas import NavigationStepReport
from shared.method.camera import StereoRig
from shared.method.recognition import model_view


def aligned_model_lines(segments_cam_m: np.ndarray, report: NavigationStepReport,
                        rig: StereoRig | None = None) -> np.ndarray:
    """(K, 4) px: the model's lines where the step's alignment puts them in the scene.

    Empty when the step has no finite alignment (an untrusted job may not place the model).
    """
    values = (report.angle_deg, report.scale, report.position_x_px, report.position_y_px,
              report.model_ref_x_px, report.model_ref_y_px)
    if not all(math.isfinite(v) for v in values) or report.scale <= 0.0:
        return np.zeros((0, 4))
    lines = model_view(segments_cam_m, report.angle_deg, rig or StereoRig())
    if len(lines) == 0:
        return np.zeros((0, 4))
    ref = np.array([report.model_ref_x_px, report.model_ref_y_px] * 2)
    pos = np.array([report.position_x_px, report.position_y_px] * 2)
    return pos + report.scale * (np.asarray(lines, float) - ref)
