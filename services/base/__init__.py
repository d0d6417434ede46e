"""The simulated holonomic base of one robot (DESIGN §3, §5).

Queryables: ``robot_cmd(robot)`` VelocityCommand -> Odometry (with a compass reading and the
``cmd_seq`` applied); ``sim_truth(robot)`` -> TruthPose (the pose now: the sensor renders
from it). Publications: Odometry on ``robot_odom``, Compass on ``robot_compass``, TruthPose on
``sim_truth`` (simulation only). Run with ``python -m services.base``.
"""

from services.base.service import SimulatedBase, run

__all__ = ["SimulatedBase", "run"]
