"""A simulated robot in process: the holonomic base and the stereo head in one world.

It implements the navigation ports (`Sensor`, `Base`) directly on the library, for the
evaluation and the tests; the sensor and base services expose the same behaviour on the bus.
"""

from __future__ import annotations

import numpy as np

from shared.camera import StereoRig
from shared.geometry import Pose2D
from shared.holonomic_base import BaseParams, HolonomicBase
from shared.perturbation import PerturbationProfile, true_rig
from shared.sensing import capture_scene
from shared.world import World


class SimulatedRobot:
    """Ground truth lives here; the navigation only sees scenes, the compass and odometry."""

    def __init__(
        self,
        world: World,
        start: Pose2D,
        profile: PerturbationProfile,
        rng: np.random.Generator,
        *,
        nominal_rig: StereoRig | None = None,
        base_params: BaseParams | None = None,
    ) -> None:
        self.world = world
        self.profile = profile
        self.rig = true_rig(nominal_rig or StereoRig(), profile)
        self._rng = rng
        self.base = HolonomicBase(rng, base_params or BaseParams(), start)
        self.trajectory: list[Pose2D] = [start]
        self.captures = 0

    # -- Sensor --
    def capture(self) -> np.ndarray:
        self.captures += 1
        return capture_scene(self.world, self.rig, self.base.true_pose, self.profile, self._rng)

    # -- Base --
    def command(self, vx_mps: float, vy_mps: float, omega_radps: float) -> None:
        self.base.command(vx_mps, vy_mps, omega_radps)
        self.trajectory.append(self.base.true_pose)

    def compass_rad(self) -> float:
        return self.base.compass_rad()

    def truth(self) -> Pose2D:
        return self.base.true_pose

    def trajectory_xy(self) -> np.ndarray:
        return np.array([[p.x_m, p.y_m] for p in self.trajectory])
