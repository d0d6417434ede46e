"""The console's camera picture (issue #24 item 6): a robot's latest left image with the
front end's segments drawn over it, as PNG.

Lifted segments (stereo gave them a depth: they enter a model) are green, the others orange;
the image stays grey beneath. OpenCV draws and encodes (``cv2.line``, ``cv2.imencode``).
"""

from __future__ import annotations

import cv2
import numpy as np

from shared.bus.schemas import StereoView

LIFTED_BGR = (80, 200, 40)  #: segments stereo lifted
FLAT_BGR = (0, 150, 255)  #: segments with no depth (the scene only)


def camera_png(view: StereoView, segments: bool = True) -> bytes:
    """PNG bytes of the view's left image, its segments drawn when ``segments``."""
    image = cv2.cvtColor(view.left, cv2.COLOR_GRAY2BGR)
    if segments:
        for line, lifted in zip(np.asarray(view.lines_px, float), view.lifted, strict=True):
            a, b = np.rint(line[:2]).astype(int), np.rint(line[2:]).astype(int)
            cv2.line(image, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])),
                     LIFTED_BGR if lifted else FLAT_BGR, 1, cv2.LINE_8)
    ok, png = cv2.imencode(".png", image)
    if not ok:  # a (H, W, 3) uint8 image always encodes
        raise RuntimeError("cv2.imencode refused the camera image")
    return png.tobytes()
