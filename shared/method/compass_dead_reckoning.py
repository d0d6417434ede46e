"""Compass-referenced dead reckoning for the teach run (DESIGN §9).

Odometry alone integrates the base's heading drift (a bias, DESIGN §3): over a 72-node teach
run its heading wanders degrees and its positions metres. The compass's heading error is
bounded (white noise plus the magnetic distortion of where the robot stands), so the teach
run's belief takes its heading from the compass: the commanded turn rate carries the heading
from one period to the next, and every reading pulls it towards the compass by
`compass_gain` (a complementary filter: the compass's white noise is averaged down, its
bounded error kept, the drift never integrated). Positions integrate the commanded
translation in that heading. At a stop, `settle` averages a few compass readings at rest:
the heading a node is stored with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

from shared.method.geometry import Pose2D, wrap_angle

#: the teach run's heading references: the compass (this module) or odometry alone (the first
#: teach, which integrated the drift; kept for comparison only)
HEADING_REFERENCES: tuple[str, ...] = ("compass", "odometry")


class CompassBase(Protocol):
    """What the teach run uses of a base: its limits (``params``: ``control_period_s``, the
    speed limits of whoever drives it), velocity commands and the compass."""

    @property
    def params(self) -> Any: ...

    def command(self, vx_mps: float, vy_mps: float, omega_radps: float) -> object: ...

    def compass_rad(self) -> float: ...


@dataclass(frozen=True)
class CompassDeadReckoningParams:
    #: weight of each compass reading in the heading (per command)
    compass_gain: float = 0.1
    #: compass readings averaged at rest by `settle`
    readings_at_rest: int = 16


class CompassDeadReckoning:
    """The robot's belief: commanded translation integrated along a compass-held heading.

    Behaves as the base it wraps for `shared.method.teaching.drive_to` (``params``, ``command``
    and ``odometry``)."""

    def __init__(self, base: CompassBase, start: Pose2D,
                 params: CompassDeadReckoningParams | None = None) -> None:
        self.base = base
        self.params = base.params
        self.p = params or CompassDeadReckoningParams()
        self._x, self._y = start.x_m, start.y_m
        self._theta = start.theta_rad

    @property
    def odometry(self) -> Pose2D:
        return Pose2D(self._x, self._y, float(wrap_angle(self._theta)))

    def command(self, vx_mps: float, vy_mps: float, omega_radps: float) -> None:
        dt = self.params.control_period_s
        # the translation at the heading half-way through the turn (exact for short steps)
        mid = self._theta + 0.5 * omega_radps * dt
        c, s = math.cos(mid), math.sin(mid)
        self.base.command(vx_mps, vy_mps, omega_radps)
        self._x += (c * vx_mps - s * vy_mps) * dt
        self._y += (s * vx_mps + c * vy_mps) * dt
        self._theta += omega_radps * dt
        err = math.remainder(self.base.compass_rad() - self._theta, math.tau)
        self._theta += self.p.compass_gain * err

    def settle(self) -> Pose2D:
        """At rest: the heading becomes the circular mean of `readings_at_rest` compass
        readings (the position stays); returns the belief."""
        n = max(1, self.p.readings_at_rest)
        readings = []
        for _ in range(n):  # a zero command per reading: a bus base answers one per command
            self.base.command(0.0, 0.0, 0.0)
            readings.append(self.base.compass_rad())
        s = sum(math.sin(r) for r in readings) / n
        c = sum(math.cos(r) for r in readings) / n
        self._theta = math.atan2(s, c)
        return self.odometry
