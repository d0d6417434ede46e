"""The ports of the method: what it needs of a robot, and nothing of how the robot is made.

The method (recognition, local and global navigation, relocalisation, recovery, teaching)
reaches a robot only through these protocols, as nav2_core's algorithms reach theirs through
interfaces: the simulator (`shared.sim`) is one implementation, the controller's bus adapters
(`services.controller.adapters`) another, a real stereo head and base would be a third. This
module imports nothing above `shared.method`, and the import contract (`make lint`) keeps the
method from importing the simulator, the experiments or the services.

- :class:`Sensor`: the sampled scene at the robot's current pose, head facing forward.
- :class:`StereoHead`: a sensor that also captures a 3D stereo edge model at a pan angle
  (what teaching stores at a node, paper §3.1).
- :class:`Base`: one velocity command per control period, and the compass.
- :class:`DrivenBase`: what teaching drives by odometry: commands, odometry, the limits.
- :class:`BaseLimits`: a base's saturation and control period (a simulated base adds noise).
- :class:`EdgeCheck`: whether two taught nodes may be joined (a clear line between them).
- :class:`LineNoise`: the 2D detector noise a noise-matched database averages over.
- :class:`Residuals`: Table 1's residual at an approached node, for evaluation only: the
  simulator knows the truth, the method never steers by it (nor holds it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from shared.method.geometry import Pose2D
from shared.method.topomap import Node


class Sensor(Protocol):
    def capture(self) -> np.ndarray:
        """The sampled scene (K, 4) px at the robot's current pose, head facing forward."""
        ...


class StereoHead(Sensor, Protocol):
    def capture_model(self, pan_rad: float) -> np.ndarray:
        """The 3D stereo edge model (N, 2, 3) m, capture camera frame, of the view with the
        head panned by `pan_rad` from the robot's heading."""
        ...


class Base(Protocol):
    def command(self, vx_mps: float, vy_mps: float, omega_radps: float) -> None:
        """Apply one velocity command for one control period."""
        ...

    def compass_rad(self) -> float: ...


@dataclass(frozen=True)
class BaseLimits:
    """A base's limits (DESIGN §3): what the method may command of it and how often."""

    max_speed_mps: float = 0.4  #: planar speed limit [m/s]
    max_omega_radps: float = 0.5  #: turn rate limit [rad/s]
    control_period_s: float = 0.1  #: default duration of one command [s]

    def __post_init__(self) -> None:
        for name in ("max_speed_mps", "max_omega_radps", "control_period_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


class DrivenBase(Protocol):
    """What teaching drives by odometry (`shared.method.teaching.drive_to`)."""

    @property
    def params(self) -> BaseLimits: ...

    @property
    def odometry(self) -> Pose2D: ...

    def command(self, vx_mps: float, vy_mps: float, omega_radps: float) -> object: ...


class EdgeCheck(Protocol):
    def __call__(self, a: Node, b: Node) -> bool:
        """Whether an edge may join taught nodes `a` and `b`: a clear line between them."""
        ...


class NoisyLines(Protocol):
    """A view's segments as the detector reported them: `lines_px` (M, 4) px, and for each
    piece the input line it came from, `source_index` (M,) ascending."""

    @property
    def lines_px(self) -> np.ndarray: ...

    @property
    def source_index(self) -> np.ndarray: ...


class LineNoise(Protocol):
    def __call__(self, lines_px: np.ndarray, rng: np.random.Generator) -> NoisyLines:
        """The (N, 4) px segments of one 2D view as the detector would report them."""
        ...


class Residuals(Protocol):
    def __call__(self, node_id: int, view: int) -> tuple[float, float, float]:
        """The robot's true pose now against node `node_id`'s true capture pose, heading
        along model `view`'s true view direction: (dx_m, dy_m, dtheta_rad)."""
        ...

