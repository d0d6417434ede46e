"""Compass-referenced dead reckoning (shared.method.compass_dead_reckoning) on a fake base
whose heading drifts by a bias, as DESIGN §3's does, and whose compass is noisy but bounded."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from shared.method.compass_dead_reckoning import CompassDeadReckoning
from shared.method.geometry import Pose2D


@dataclass
class Limits:
    control_period_s: float = 0.1


class DriftingBase:
    """Truth integrates the commands plus a heading-drift bias; the compass reads the true
    heading plus white noise and a constant offset (a magnetic distortion)."""

    def __init__(self, drift_radps: float, compass_sigma_rad: float, compass_offset_rad: float,
                 seed: int = 0) -> None:
        self.params = Limits()
        self.drift, self.sigma, self.offset = drift_radps, compass_sigma_rad, compass_offset_rad
        self.rng = np.random.default_rng(seed)
        self.x = self.y = self.theta = 0.0

    def command(self, vx: float, vy: float, omega: float) -> None:
        dt = self.params.control_period_s
        if vx or vy or omega:
            omega += self.drift
        c, s = math.cos(self.theta), math.sin(self.theta)
        self.x += (c * vx - s * vy) * dt
        self.y += (s * vx + c * vy) * dt
        self.theta += omega * dt

    def compass_rad(self) -> float:
        return self.theta + self.offset + float(self.rng.normal(0.0, self.sigma))


def drive_straight(driver, steps: int, speed_mps: float = 0.4) -> None:
    for _ in range(steps):
        driver.command(speed_mps, 0.0, 0.0)


def test_the_heading_stays_with_the_compass_while_the_drift_is_integrated_away():
    base = DriftingBase(drift_radps=0.004, compass_sigma_rad=math.radians(0.5),
                        compass_offset_rad=0.0)
    belief = CompassDeadReckoning(base, Pose2D(0.0, 0.0, 0.0))
    drive_straight(belief, 500)  # 20 m, 50 s: the drift turned the robot 0.2 rad
    assert base.theta == pytest.approx(0.2)
    assert abs(belief.odometry.theta_rad - base.theta) < math.radians(0.5)
    # odometry alone would believe the robot on the x axis, 2 m from where it is
    assert abs(base.y) > 1.5
    assert math.hypot(belief.odometry.x_m - base.x, belief.odometry.y_m - base.y) < 0.15


def test_a_compass_offset_stays_a_bounded_heading_error():
    offset = math.radians(1.0)
    base = DriftingBase(drift_radps=0.002, compass_sigma_rad=math.radians(0.5),
                        compass_offset_rad=offset)
    belief = CompassDeadReckoning(base, Pose2D(0.0, 0.0, 0.0))
    drive_straight(belief, 300)
    assert belief.odometry.theta_rad - base.theta == pytest.approx(offset, abs=math.radians(0.3))


def test_settle_averages_the_compass_at_rest():
    sigma = math.radians(0.5)
    errors = []
    for seed in range(40):
        base = DriftingBase(0.0, sigma, 0.0, seed=seed)
        belief = CompassDeadReckoning(base, Pose2D(1.0, 2.0, 0.3))
        pose = belief.settle()
        assert (pose.x_m, pose.y_m) == (1.0, 2.0)  # at rest: the position stays
        errors.append(pose.theta_rad)
    # 16 readings: the white noise averaged down four-fold
    assert np.std(errors) < 0.5 * sigma
    assert abs(np.mean(errors)) < 0.2 * sigma
