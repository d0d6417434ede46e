"""The biased base-noise model (DESIGN §3): per-robot drift bias and speed scale, the drift's
random walk, and the compass's magnetic distortion, each measured from what the base does."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.method.geometry import Pose2D, wrap_angle
from shared.sim.base import BaseParams, HolonomicBase
from shared.sim.magnetic_field import MagneticDistortion


def heading_rate(base: HolonomicBase, seconds: float, vx: float = 0.4) -> float:
    """Drive straight (no turn commanded) for `seconds`; the true heading's mean rate."""
    before = base.true_pose.theta_rad
    for _ in range(round(seconds / 0.1)):
        base.command(vx, 0.0, 0.0)
    return float(wrap_angle(base.true_pose.theta_rad - before)) / seconds


def test_the_drift_bias_is_constant_within_a_run_and_varies_across_robots():
    params = BaseParams(heading_walk_radps_per_sqrt_s=0.0)  # the bias alone
    biases = []
    for robot in range(300):
        base = HolonomicBase(np.random.default_rng([robot, 1]), params)
        rates = [heading_rate(base, 1.0) for _ in range(5)]
        base.reset(Pose2D(3.0, 1.0, 0.5))  # the same robot elsewhere keeps its bias
        rates.append(heading_rate(base, 1.0))
        assert np.ptp(rates) < 1e-9  # the same drift every second of the run
        assert rates[0] == pytest.approx(base.drift_bias_radps, abs=1e-9)
        biases.append(rates[0])
    assert abs(np.mean(biases)) < 0.0004
    assert np.std(biases) == pytest.approx(0.002, rel=0.15)


def test_the_drift_wanders_as_a_random_walk():
    # drift change between the first second and a second 100 s later: sigma 0.0005 * sqrt(100)
    changes = []
    for robot in range(300):
        base = HolonomicBase(np.random.default_rng([robot, 2]))
        first = heading_rate(base, 1.0)
        for _ in range(990):
            base.command(0.0, 0.0, 0.0)  # at rest: the walk still ages
        assert base.time_s == pytest.approx(100.0)
        changes.append(heading_rate(base, 1.0) - first)
    assert np.std(changes) == pytest.approx(0.0005 * math.sqrt(100.0), rel=0.15)


def test_the_white_model_redraws_its_drift_every_command():
    base = HolonomicBase(np.random.default_rng(3), BaseParams(noise_model="white"))
    per_command = [heading_rate(base, 0.1) for _ in range(3000)]
    lag1 = np.corrcoef(per_command[:-1], per_command[1:])[0, 1]
    assert abs(lag1) < 0.06  # independent draws
    assert np.std(per_command) == pytest.approx(0.002, rel=0.1)
    # the biased model's are one bias: almost perfectly correlated command to command
    biased = HolonomicBase(np.random.default_rng(3))
    rates = [heading_rate(biased, 0.1) for _ in range(300)]
    assert np.corrcoef(rates[:-1], rates[1:])[0, 1] > 0.9


def test_the_speed_scale_error_is_per_robot():
    errors, repeat = [], []
    for robot in range(300):
        base = HolonomicBase(np.random.default_rng([robot, 4]))
        runs = []
        for _ in range(2):
            base.reset(Pose2D(0.0, 0.0, 0.0))
            for _ in range(100):  # 10 s straight at 0.4 m/s
                base.command(0.4, 0.0, 0.0)
            runs.append(math.hypot(base.true_pose.x_m, base.true_pose.y_m) / 4.0 - 1.0)
        errors.append(runs[0])
        repeat.append(runs[1] - runs[0])
    # 1 % per robot, besides 2 % per command (which averages to 0.2 % over 100 commands)
    assert np.std(errors) == pytest.approx(math.hypot(0.01, 0.002), rel=0.15)
    assert np.std(repeat) < 0.004  # the same robot repeats its error


def test_the_magnetic_field_has_the_stated_amplitude_and_is_smooth():
    field = MagneticDistortion(7)
    gx, gy = np.meshgrid(np.arange(0.0, 20.0, 0.1), np.arange(0.0, 15.0, 0.1))
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    values = field.at(pts)
    assert math.degrees(float(np.sqrt(np.mean(values**2)))) == pytest.approx(1.0, rel=0.02)
    assert math.degrees(float(np.abs(values).max())) < 4.0
    # smooth: 5 cm apart the field barely changes; the correlation falls to exp(-1/2) at 3 m
    step = np.degrees(np.abs(field.at(pts + [0.05, 0.0]) - values))
    assert step.max() < 0.1
    rng = np.random.default_rng(0)
    corr = {}
    for lag in (0.3, 3.0, 9.0):
        # many fields, so the correlation is the model's, not one draw's
        a, b = [], []
        for seed in range(40):
            f = MagneticDistortion(seed)
            p = rng.uniform([0, 0], [20, 15], size=(200, 2))
            ang = rng.uniform(0, 2 * math.pi, size=200)
            a.append(f.at(p))
            b.append(f.at(p + lag * np.stack([np.cos(ang), np.sin(ang)], axis=1)))
        corr[lag] = np.corrcoef(np.concatenate(a), np.concatenate(b))[0, 1]
    assert corr[0.3] > 0.97
    assert corr[3.0] == pytest.approx(math.exp(-0.5), abs=0.1)
    assert abs(corr[9.0]) < 0.15


def test_the_field_belongs_to_the_world():
    pts = np.random.default_rng(1).uniform([0, 0], [20, 15], size=(50, 2))
    assert np.array_equal(MagneticDistortion(3).at(pts), MagneticDistortion(3).at(pts))
    assert not np.allclose(MagneticDistortion(3).at(pts), MagneticDistortion(4).at(pts))


def test_the_compass_reads_the_field_where_the_robot_stands():
    params = BaseParams(compass_sigma_rad=0.0)
    a = HolonomicBase(np.random.default_rng(1), params, Pose2D(2.0, 3.0, 0.4), world_seed=5)
    b = HolonomicBase(np.random.default_rng(2), params, Pose2D(2.0, 3.0, 0.4), world_seed=5)
    field = MagneticDistortion(5)
    assert a.compass_rad() == pytest.approx(0.4 + field.heading_error_rad(2.0, 3.0), abs=1e-12)
    assert a.compass_rad() == b.compass_rad()  # two robots, one world, one field
    errors = []
    for _ in range(60):  # drive 6 m east: the error changes as the robot moves
        a.command(0.4, 0.0, 0.0)
        a.command(0.4, 0.0, 0.0)
        a.command(0.4, 0.0, 0.0)
        errors.append(wrap_angle(a.compass_rad() - a.true_pose.theta_rad))
    assert np.ptp(np.degrees(errors)) > 0.2
    # with its white noise on, the mean reading at one spot is still the field there
    c = HolonomicBase(np.random.default_rng(3), pose=Pose2D(8.0, 9.0, -1.0), world_seed=5)
    mean_err = np.mean([wrap_angle(c.compass_rad() + 1.0) for _ in range(4000)])
    assert mean_err == pytest.approx(field.heading_error_rad(8.0, 9.0), abs=math.radians(0.03))
    # the white model has no distortion
    w = HolonomicBase(np.random.default_rng(1), BaseParams(noise_model="white",
                                                             compass_sigma_rad=0.0),
                      Pose2D(2.0, 3.0, 0.4), world_seed=5)
    assert w.compass_rad() == pytest.approx(0.4, abs=1e-15)


def test_double_doubles_every_base_noise_term():
    paper, double = BaseParams.for_profile("paper"), BaseParams.for_profile("double")
    for name in ("speed_noise_frac", "speed_scale_sigma_frac", "heading_drift_radps",
                 "heading_walk_radps_per_sqrt_s", "compass_sigma_rad", "compass_distortion_rad"):
        assert getattr(paper, name) > 0.0
        assert getattr(double, name) == pytest.approx(2.0 * getattr(paper, name))
    assert double.compass_correlation_m == paper.compass_correlation_m
    assert BaseParams.for_profile("paper", "white").noise_model == "white"
    with pytest.raises(ValueError):
        BaseParams(noise_model="pink")
