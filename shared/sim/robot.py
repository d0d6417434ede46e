"""A simulated robot in process: the holonomic base and the stereo head in one world.

It implements the method's ports (`shared.method.ports`: `StereoHead`, `Base`, and the
`GroundTruth` of `truth`) directly on the library, for the evaluation and the tests; the
sensor and base services expose the same behaviour on the bus.
With a `Crowd` (profile `crowded`) the scene is rendered with the people where they are at
the base's simulated time, and the boxes of the robots `others()` returns. `sensor_mode` is the
head's mode: ``lines`` (perturbed lines, :mod:`shared.sim.stereo_head`) or ``images`` (rendered
pairs through the method's front end, :mod:`shared.sim.image_head`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from shared.method.camera import StereoRig
from shared.method.geometry import Pose2D
from shared.sim.base import BaseParams, HolonomicBase
from shared.sim.crowd import ROBOT, Crowd, Solid, place, with_obstacles
from shared.sim.image_head import capture_model_images, capture_scene_images, check_sensor
from shared.sim.perturbation import PerturbationProfile, true_rig
from shared.sim.stereo_head import capture_model, capture_scene
from shared.sim.world import World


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
        crowd: Crowd | None = None,
        others: Callable[[], Sequence[Pose2D]] | None = None,
        sensor_mode: str = "lines",
    ) -> None:
        """`base_params` default: DESIGN §3's biased noise, doubled under `double`."""
        self.world = world
        self.profile = profile
        self.nominal_rig = nominal_rig or StereoRig()
        self.rig = true_rig(self.nominal_rig, profile)
        self._rng = rng
        self.base = HolonomicBase(rng, base_params or BaseParams.for_profile(profile.name),
                                  start, world_seed=world.seed)
        self.crowd = crowd
        self._others = others
        self.sensor_mode = check_sensor(sensor_mode)
        self.trajectory: list[Pose2D] = [start]
        self.captures = 0

    def obstacles(self) -> Solid | None:
        """The people and other robots in the world now, if any."""
        if self.crowd is None and self._others is None:
            return None
        robots = list(self._others()) if self._others is not None else []
        if self.crowd is not None:
            return self.crowd.solid_at(self.base.time_s, robots)
        return place(ROBOT, robots)

    def scene_world(self) -> World:
        """The world as the camera finds it now: with the people and other robots, if any."""
        obstacles = self.obstacles()
        return self.world if obstacles is None else with_obstacles(self.world, obstacles)

    # -- StereoHead (shared.method.ports) --
    def capture(self) -> np.ndarray:
        self.captures += 1
        if self.sensor_mode == "images":
            return capture_scene_images(self.world, self.rig, self.base.true_pose, self._rng,
                                        obstacles=self.obstacles())
        return capture_scene(self.scene_world(), self.rig, self.base.true_pose, self.profile,
                             self._rng)

    def capture_model(self, pan_rad: float) -> np.ndarray:
        """The stereo edge model (N, 2, 3) m at the head's `pan_rad`, in the world without
        people or other robots (a map is taught when nobody is there, DESIGN §7)."""
        if self.sensor_mode == "images":
            return capture_model_images(self.world, self.rig, self.nominal_rig,
                                        self.base.true_pose, pan_rad, self._rng).segments_cam_m
        return capture_model(self.world, self.rig, self.nominal_rig, self.base.true_pose,
                             pan_rad, self.profile, self._rng).segments_cam_m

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
