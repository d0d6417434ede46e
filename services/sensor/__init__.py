"""The simulated stereo camera of one robot (DESIGN §3, §5).

Owns the world (``generate_world(world_seed)``) and the true rig of the perturbation profile.
Queryable ``robot_capture(robot)``: CaptureRequest -> CaptureReply — the perturbed scene (and
the stereo 3D model when asked) at the robot's true pose, fetched from the base's
``sim_truth`` queryable at capture time. Run with ``python -m services.sensor``.
"""

from services.sensor.service import Sensor, run

__all__ = ["Sensor", "run"]
