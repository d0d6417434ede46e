"""The console's camera picture (issue #24 item 6): a robot's latest left image with the
front end's segments drawn over it, as PNG, and the matched reference model where the step
that recognised this very scene placed it (``services.common.model_overlay``).

Lifted segments (stereo gave them a depth: they enter a model) are green, the others orange,
the model red over them; the image stays grey beneath. OpenCV draws and encodes
(``cv2.line``, ``cv2.imencode``).
"""

from __future__ import annotations

import cv2
import numpy as np

from services.gateway.backend import CameraPicture

LIFTED_BGR = (80, 200, 40)  #: segments stereo lifted
FLAT_BGR = (0, 150, 255)  #: segments with no depth (the scene only)
MODEL_BGR = (40, 40, 230)  #: the matched model, reprojected at the step's alignment


def _draw(image: np.ndarray, lines_px: np.ndarray, bgr: tuple[int, int, int]) -> None:
    for line in np.asarray(lines_px, float).reshape(-1, 4):
        if not np.all(np.isfinite(line)) or np.any(np.abs(line) > 1e5):  # off any image
            continue
        a, b = np.rint(line[:2]).astype(int), np.rint(line[2:]).astype(int)
        cv2.line(image, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), bgr, 1, cv2.LINE_8)


def camera_png(picture: CameraPicture, segments: bool = True) -> bytes:
    """PNG bytes of the view's left image, its segments and the model drawn when
    ``segments``."""
    view = picture.view
    image = cv2.cvtColor(view.left, cv2.COLOR_GRAY2BGR)
    if segments:
        lifted = np.asarray(view.lifted, bool)
        _draw(image, view.lines_px[~lifted], FLAT_BGR)
        _draw(image, view.lines_px[lifted], LIFTED_BGR)
        if picture.model_lines_px is not None:
            _draw(image, picture.model_lines_px, MODEL_BGR)
    ok, png = cv2.imencode(".png", image)
    if not ok:  # a (H, W, 3) uint8 image always encodes
        raise RuntimeError("cv2.imencode refused the camera image")
    return png.tobytes()
