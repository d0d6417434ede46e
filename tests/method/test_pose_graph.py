"""The pose graph (shared.method.pose_graph) on synthetic graphs whose truth is known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.method.geometry import Pose2D, compose, relative_pose
from shared.method.pose_graph import (
    HeadingPrior,
    OdometryNoise,
    PosePrior,
    RelativePose,
    jacobian_sparsity,
    odometry_legs,
    residual_function,
    solve,
)


def loop_truth(n: int = 24, radius_m: float = 3.0) -> list[Pose2D]:
    """Nodes around a circle, each facing along it: the last one back beside the first."""
    return [Pose2D(radius_m * math.cos(a), radius_m * math.sin(a), a + math.pi / 2)
            for a in np.linspace(0.0, 2 * math.pi, n, endpoint=False)]


def measured(truth: list[Pose2D], i: int, j: int, rng: np.random.Generator,
             sigma_xy_m: float, sigma_theta_rad: float, bias_theta_rad: float = 0.0,
             scale: float = 1.0) -> RelativePose:
    rel = relative_pose(truth[i], truth[j])
    return RelativePose(i, j, scale * rel.x_m + rng.normal(0.0, sigma_xy_m),
                        scale * rel.y_m + rng.normal(0.0, sigma_xy_m),
                        rel.theta_rad + bias_theta_rad + rng.normal(0.0, sigma_theta_rad),
                        max(sigma_xy_m, 1e-4), max(sigma_theta_rad, 1e-5))


def dead_reckon(start: Pose2D, legs: list[RelativePose]) -> list[Pose2D]:
    poses = [start]
    for m in legs:
        poses.append(compose(poses[-1], Pose2D(m.dx_m, m.dy_m, m.dtheta_rad)))
    return poses


def errors_m(a: list[Pose2D] | tuple[Pose2D, ...], b: list[Pose2D]) -> np.ndarray:
    return np.array([math.hypot(p.x_m - q.x_m, p.y_m - q.y_m) for p, q in zip(a, b, strict=True)])


def anchor(truth: list[Pose2D]) -> list[PosePrior]:
    return [PosePrior(0, truth[0], 1e-4, 1e-5)]


def test_exact_measurements_give_back_the_truth_from_a_poor_start():
    truth = loop_truth()
    rng = np.random.default_rng(0)
    legs = [measured(truth, k, k + 1, rng, 0.0, 0.0) for k in range(len(truth) - 1)]
    closure = measured(truth, len(truth) - 1, 0, rng, 0.0, 0.0)
    start = [Pose2D(p.x_m + rng.normal(0, 0.3), p.y_m + rng.normal(0, 0.3),
                    p.theta_rad + rng.normal(0, 0.1)) for p in truth]
    sol = solve(start, [*legs, closure], anchors=anchor(truth))
    assert sol.converged
    assert errors_m(sol.poses, truth).max() < 1e-6
    assert max(abs(math.remainder(p.theta_rad - q.theta_rad, math.tau))
               for p, q in zip(sol.poses, truth, strict=True)) < 1e-6


def test_a_loop_closure_pulls_a_drifting_chain_back():
    """Odometry legs with a heading bias (the base's drift) bend the chain; one precise
    relative pose between the last node and the first (a visual constraint) and the compass
    at every node bring every node back near its truth."""
    truth = loop_truth()
    rng = np.random.default_rng(1)
    legs = [measured(truth, k, k + 1, rng, 0.01, math.radians(0.3),
                     bias_theta_rad=math.radians(1.5)) for k in range(len(truth) - 1)]
    legs = [RelativePose(m.i, m.j, m.dx_m, m.dy_m, m.dtheta_rad, 0.02, math.radians(2.0))
            for m in legs]  # the drift is not known to the graph: a wide heading sigma
    reckoned = dead_reckon(truth[0], legs)
    closure = measured(truth, len(truth) - 1, 0, rng, 0.01, math.radians(0.3))
    compass = [HeadingPrior(k, p.theta_rad + rng.normal(0.0, math.radians(0.5)),
                            math.radians(0.5)) for k, p in enumerate(truth)]
    sol = solve(reckoned, [*legs, closure], compass, anchor(truth))
    before, after = errors_m(reckoned, truth), errors_m(sol.poses, truth)
    assert before.max() > 1.0  # 1.5 deg a leg: the chain ends metres off
    assert after.max() < 0.1 and after.max() < 0.1 * before.max(), (before.max(), after.max())


def test_compass_priors_alone_bound_the_heading_of_a_drifting_chain():
    truth = loop_truth()
    rng = np.random.default_rng(2)
    legs = [RelativePose(m.i, m.j, m.dx_m, m.dy_m, m.dtheta_rad, 0.02, math.radians(2.0))
            for m in (measured(truth, k, k + 1, rng, 0.005, 0.0,
                               bias_theta_rad=math.radians(1.0))
                      for k in range(len(truth) - 1))]
    compass = [HeadingPrior(k, p.theta_rad + rng.normal(0.0, math.radians(0.5)),
                            math.radians(0.5)) for k, p in enumerate(truth)]
    sol = solve(dead_reckon(truth[0], legs), legs, compass, anchor(truth))
    heading_err = [abs(math.remainder(p.theta_rad - q.theta_rad, math.tau))
                   for p, q in zip(sol.poses, truth, strict=True)]
    # without the compass the last node's heading is 23 deg off
    assert max(heading_err) < math.radians(1.5)


def test_odometry_legs_are_the_beliefs_relative_poses_weighted_by_distance():
    believed = [Pose2D(0.0, 0.0, 0.0), Pose2D(1.0, 0.0, 0.5), Pose2D(1.0, 2.0, 0.5)]
    legs = odometry_legs(believed, OdometryNoise(xy_per_m=0.02, xy_floor_m=0.005))
    assert [(m.i, m.j) for m in legs] == [(0, 1), (1, 2)]
    assert (legs[0].dx_m, legs[0].dy_m, legs[0].dtheta_rad) == pytest.approx((1.0, 0.0, 0.5))
    assert legs[0].sigma_xy_m == pytest.approx(0.025)
    assert legs[1].sigma_xy_m == pytest.approx(0.045)
    # the beliefs agree with their own legs: the solve leaves them where they are
    sol = solve(believed, legs, anchors=anchor(believed))
    assert errors_m(sol.poses, believed).max() < 1e-9 and sol.cost < 1e-12


def test_the_sparsity_holds_every_nonzero_of_the_jacobian():
    from scipy.optimize._numdiff import approx_derivative

    truth = loop_truth(6)
    rng = np.random.default_rng(3)
    rel = [measured(truth, 0, 1, rng, 0.01, 0.01), measured(truth, 4, 2, rng, 0.01, 0.01)]
    heads = [HeadingPrior(3, 0.2, 0.01)]
    anchors = anchor(truth)
    sparsity = jacobian_sparsity(6, rel, heads, anchors).toarray().astype(bool)
    # the residuals solve minimises, differentiated densely at a random point: the pattern
    # holds every nonzero and nothing else
    x = rng.normal(size=18)
    dense = np.abs(approx_derivative(residual_function(6, rel, heads, anchors), x)) > 1e-9
    np.testing.assert_array_equal(dense, sparsity)


def test_bad_measurements_are_refused():
    truth = loop_truth(4)
    good = RelativePose(0, 1, 1.0, 0.0, 0.0, 0.01, 0.01)
    with pytest.raises(ValueError, match=r"nodes \[7\]"):
        solve(truth, [good, RelativePose(0, 7, 1.0, 0.0, 0.0, 0.01, 0.01)],
              anchors=anchor(truth))
    with pytest.raises(ValueError, match="> 0"):
        solve(truth, [RelativePose(0, 1, 1.0, 0.0, 0.0, 0.0, 0.01)], anchors=anchor(truth))
    with pytest.raises(ValueError, match="pose prior"):
        solve(truth, [good])
