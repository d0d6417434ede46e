"""The simulated holonomic base: saturation, exact integration, noise figures, drift."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.method.geometry import Pose2D, wrap_angle
from shared.sim.base import BaseParams, HolonomicBase, Twist, integrate_twist


def noise_free_base(pose: Pose2D | None = None) -> HolonomicBase:
    return HolonomicBase(np.random.default_rng(0), BaseParams.noise_free(), pose)


WHITE = BaseParams(noise_model="white")  # the first model, whose per-command figures these are


def test_defaults_are_the_design_numbers():
    p = BaseParams()
    assert (p.max_speed_mps, p.max_omega_radps, p.control_period_s) == (0.4, 0.5, 0.1)
    assert (p.speed_noise_frac, p.heading_drift_radps) == (0.02, 0.002)
    assert math.degrees(p.compass_sigma_rad) == pytest.approx(0.5)


def test_saturation_keeps_direction_and_clips_turn_rate():
    base = noise_free_base()
    cmd = base.command(3.0, 4.0, -2.0)
    assert math.hypot(cmd.vx_mps, cmd.vy_mps) == pytest.approx(0.4)
    assert cmd.vx_mps / cmd.vy_mps == pytest.approx(0.75)
    assert cmd.omega_radps == -0.5
    assert base.command(0.1, -0.2, 0.3) == Twist(0.1, -0.2, 0.3)  # under the limits: as is
    assert base.odometry == base.true_pose


def test_straight_line_integrates_exactly():
    base = noise_free_base(Pose2D(1.0, 2.0, math.radians(30)))
    for _ in range(100):
        base.command(0.3, 0.1, 0.0)
    t = 10.0
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    assert base.true_pose.x_m == pytest.approx(1.0 + t * (0.3 * c - 0.1 * s), abs=1e-12)
    assert base.true_pose.y_m == pytest.approx(2.0 + t * (0.3 * s + 0.1 * c), abs=1e-12)
    assert base.true_pose.theta_rad == pytest.approx(math.radians(30), abs=1e-15)
    assert base.time_s == pytest.approx(t)


def test_constant_command_traces_a_circle():
    v, w = 0.4, 0.5
    radius = v / w
    base = noise_free_base()
    steps = round(2 * math.pi / w / 0.1)  # about one revolution
    for _ in range(steps):
        base.command(v, 0.0, w)
        p = base.true_pose
        # centre of the circle at (0, r): every pose lies on it, tangent to it
        assert math.hypot(p.x_m, p.y_m - radius) == pytest.approx(radius, abs=1e-12)
    angle = w * steps * 0.1
    assert p.x_m == pytest.approx(radius * math.sin(angle), abs=1e-12)
    assert p.theta_rad == pytest.approx(float(wrap_angle(angle)), abs=1e-12)
    assert base.odometry == base.true_pose


def test_sideways_command_while_turning_is_exact():
    # compare one long step against many short ones: exact integration does not depend on dt
    one = integrate_twist(Pose2D(0.0, 0.0, 0.0), Twist(0.1, 0.3, -0.4), 2.0)
    many = Pose2D(0.0, 0.0, 0.0)
    for _ in range(200):
        many = integrate_twist(many, Twist(0.1, 0.3, -0.4), 0.01)
    assert np.allclose(one.as_array(), many.as_array(), atol=1e-12)


def test_actuation_noise_is_two_percent_of_speed():
    base = HolonomicBase(np.random.default_rng(1), WHITE)
    start = Pose2D(0.0, 0.0, 0.0)
    moves = []
    for _ in range(4000):
        base.reset(start)
        base.command(0.4, 0.0, 0.0)
        moves.append(base.true_pose.as_array())
    moves = np.array(moves)
    dist = 0.4 * 0.1
    along = moves[:, 0] / dist - 1.0
    across = moves[:, 1] / dist
    assert abs(along.mean()) < 0.002
    assert along.std() == pytest.approx(0.02, rel=0.1)
    assert across.std() == pytest.approx(0.02, rel=0.1)
    # with no turn commanded, the heading changes by the drift alone
    assert (moves[:, 2] / 0.1).std() == pytest.approx(0.002, rel=0.1)


def test_turn_rate_noise():
    base = HolonomicBase(np.random.default_rng(2), WHITE)
    rates = []
    for _ in range(4000):
        base.reset(Pose2D(0.0, 0.0, 0.0))
        base.command(0.0, 0.0, 0.5)
        rates.append(base.true_pose.theta_rad / 0.1)
    expected = math.hypot(0.02 * 0.5, 0.002)
    assert np.std(rates) == pytest.approx(expected, rel=0.1)
    assert np.mean(rates) == pytest.approx(0.5, abs=0.001)


def test_a_base_at_rest_stays_put():
    base = HolonomicBase(np.random.default_rng(3), pose=Pose2D(1.0, 1.0, 1.0))
    for _ in range(50):
        base.command(0.0, 0.0, 0.0)
    assert base.true_pose == Pose2D(1.0, 1.0, 1.0) == base.odometry


def test_compass_sigma():
    base = HolonomicBase(np.random.default_rng(4), WHITE, pose=Pose2D(0.0, 0.0, 3.1))
    readings = np.array([base.compass_rad() for _ in range(4000)])
    err = np.asarray(wrap_angle(readings - 3.1))
    assert np.all((readings >= -math.pi) & (readings < math.pi))  # wrapped
    assert abs(np.degrees(err.mean())) < 0.03
    assert np.degrees(err.std()) == pytest.approx(0.5, rel=0.1)
    assert noise_free_base(Pose2D(0.0, 0.0, 0.7)).compass_rad() == pytest.approx(0.7, abs=1e-15)


def test_odometry_drifts_from_truth_with_noise():
    base = HolonomicBase(np.random.default_rng(5))
    for _ in range(600):  # a minute along a curved path
        base.command(0.3, 0.1, 0.2)
    odo, true = base.odometry, base.true_pose
    gap = math.hypot(odo.x_m - true.x_m, odo.y_m - true.y_m)
    assert gap > 0.005
    assert gap < 0.5  # drift, not divergence
    reference = noise_free_base()
    for _ in range(600):
        reference.command(0.3, 0.1, 0.2)
    assert np.allclose(odo.as_array(), reference.true_pose.as_array(), atol=1e-9)


def test_same_seed_same_trajectory():
    poses = []
    for seed in (9, 9, 10):
        base = HolonomicBase(np.random.default_rng(seed))
        for _ in range(100):
            base.command(0.4, 0.2, 0.3)
        poses.append(base.true_pose)
    assert poses[0] == poses[1] != poses[2]


def test_explicit_dt_and_bad_input():
    base = noise_free_base()
    base.command(0.2, 0.0, 0.0, dt_s=0.5)
    assert base.true_pose.x_m == pytest.approx(0.1) and base.time_s == pytest.approx(0.5)
    with pytest.raises(ValueError):
        base.command(float("nan"), 0.0, 0.0)
    with pytest.raises(ValueError):
        base.command(0.1, 0.0, 0.0, dt_s=-0.1)
    with pytest.raises(ValueError):
        BaseParams(max_speed_mps=0.0)
    base.reset(Pose2D(5.0, 5.0, 0.0))
    assert base.true_pose == base.odometry == Pose2D(5.0, 5.0, 0.0) and base.time_s == 0.0
