"""The stereo front end as a service (issue #24): one per robot in sensor mode ``images``.

Serves the robot's ``robot_capture`` from stereo frames (rendered by the simulated sensor, or
a camera's on ``robot_stereo_frames``) with ``shared.method.stereo``; see
:mod:`services.frontend.service`. Run with ``python -m services.frontend``.
"""

from services.frontend.service import FrontEnd, FrontEndSettings, frame_capture, run

__all__ = ["FrontEnd", "FrontEndSettings", "frame_capture", "run"]
