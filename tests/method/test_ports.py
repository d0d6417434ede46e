"""The method's ports (`shared.method.ports`): the method runs against anything that answers
them, and the simulator is one such thing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.method.geometry import Pose2D
from shared.method.ports import BaseLimits
from shared.method.teaching import drive_to, map_edges, seen_clear
from shared.method.topomap import Node, StereoModel
from shared.sim.base import BaseParams, Twist, integrate_twist
from shared.sim.perturbation import profile
from shared.sim.robot import SimulatedRobot
from shared.sim.stereo_head import capture_model


class KinematicBase:
    """A `DrivenBase` that is no simulator's: it moves exactly as commanded."""

    def __init__(self, limits: BaseLimits) -> None:
        self.params, self.odometry, self.commands = limits, Pose2D(0.0, 0.0, 0.0), 0

    def command(self, vx_mps: float, vy_mps: float, omega_radps: float) -> None:
        p = self.params
        assert math.hypot(vx_mps, vy_mps) <= p.max_speed_mps + 1e-12
        assert abs(omega_radps) <= p.max_omega_radps + 1e-12
        self.odometry = integrate_twist(self.odometry, Twist(vx_mps, vy_mps, omega_radps),
                                        p.control_period_s)
        self.commands += 1


def test_teaching_drives_a_base_that_only_answers_the_port() -> None:
    base = KinematicBase(BaseLimits(max_speed_mps=0.2, max_omega_radps=0.3))
    drive_to(base, np.array([1.0, 0.5]), math.radians(90.0), arrive_tol_m=0.01)
    assert math.hypot(base.odometry.x_m - 1.0, base.odometry.y_m - 0.5) < 0.01
    assert base.odometry.theta_rad == pytest.approx(math.radians(90.0), abs=1e-3)
    # 1.12 m at 0.2 m/s in 0.1 s periods and a 90° turn at 0.3 rad/s: at least 56 + 52 commands
    assert base.commands >= 56 + 52


def test_the_simulated_base_is_the_limits_plus_its_noise() -> None:
    params = BaseParams()
    assert isinstance(params, BaseLimits)
    assert (params.max_speed_mps, params.max_omega_radps, params.control_period_s) == (
        BaseLimits().max_speed_mps, BaseLimits().max_omega_radps, BaseLimits().control_period_s)
    with pytest.raises(ValueError, match="max_speed_mps"):
        BaseLimits(max_speed_mps=0.0)
    with pytest.raises(ValueError, match="control_period_s"):
        BaseParams(control_period_s=-0.1)


def _node(k: int, x_m: float) -> Node:
    pose = Pose2D(x_m, 0.0, 0.0)
    return Node(k, pose, pose, ())


def test_map_edges_join_near_nodes_only_where_the_edge_check_clears_them() -> None:
    nodes = tuple(_node(k, x) for k, x in enumerate((0.0, 0.5, 1.0, 1.5, 5.0)))
    assert map_edges(nodes, 1.6, lambda a, b: False) == ((0, 1), (1, 2), (2, 3), (3, 4))
    assert map_edges(nodes, 1.6, lambda a, b: True) == (
        (0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3), (3, 4))
    seen: list[tuple[float, float]] = []
    map_edges(nodes, 1.6, lambda a, b: seen.append((a.pose.x_m, b.pose.x_m)) or True)
    assert (0.0, 1.5) in seen and all(abs(b - a) < 1.6 for a, b in seen)


def test_the_simulated_robot_is_a_stereo_head(world0) -> None:
    """Its `capture_model` is the simulator's model capture at the true pose, in the empty
    world, from the robot's own random stream."""
    paper = profile("paper")
    pose = Pose2D(3.0, 7.5, 0.3)
    robot = SimulatedRobot(world0, pose, paper, np.random.default_rng(5))
    model = robot.capture_model(0.5)
    rng = np.random.default_rng(5)
    SimulatedRobot(world0, pose, paper, rng)  # the same draws at construction (the base's)
    oracle = capture_model(world0, robot.rig, robot.nominal_rig, pose, 0.5, paper,
                           rng).segments_cam_m
    assert model.ndim == 3 and model.shape[1:] == (2, 3) and len(model) > 50
    np.testing.assert_array_equal(model, oracle)
    assert robot.truth() == pose  # capturing does not move the robot


def _seeing_node(k: int, x_m: float, forward_cam_m: list[tuple[float, float]]) -> Node:
    """A node facing +x whose 12 views each saw a vertical edge at each (x, z) of
    `forward_cam_m` in its own camera frame (x right, z forward, y down)."""
    segs = np.array([[[x, -0.5, z], [x, 0.5, z]] for x, z in forward_cam_m], np.float32)
    return Node(k, Pose2D(x_m, 0.0, 0.0), None,
                tuple(StereoModel(segs.reshape(-1, 2, 3), v * math.pi / 6) for v in range(12)))


def test_seen_clear_joins_nodes_only_where_no_edge_the_robot_saw_stands_between() -> None:
    far = [(0.0, 4.0)]  # a wall 4 m ahead of every view: beyond the other node
    a, b = _seeing_node(0, 0.0, far), _seeing_node(1, 1.2, far)
    assert seen_clear(a, b) and seen_clear(b, a)
    # a post 0.6 m ahead of a, on the line to b: not clear, whichever node asks
    post = _seeing_node(0, 0.0, [(0.05, 0.6), *far])
    assert not seen_clear(post, b) and not seen_clear(b, post)
    # the same post 0.5 m to the side of the line (more than the robot's half width): clear
    aside = _seeing_node(0, 0.0, [(0.5, 0.6), *far])
    assert seen_clear(aside, b)
    # a node that saw nothing that way has no evidence of a clear line
    blind = Node(0, Pose2D(0.0, 0.0, 0.0), None,
                 tuple(StereoModel(np.zeros((0, 2, 3), np.float32), v * math.pi / 6)
                       for v in range(12)))
    assert not seen_clear(blind, b)
