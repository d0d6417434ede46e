"""A map as a robot carries it, without the simulator's truth, loads and drives (issue #23)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.method.local_navigation import LocalNavigator
from shared.method.navigation import run_mission
from shared.method.topomap import load_map, save_map
from shared.sim.capture_truth import residual, truth_path
from shared.sim.perturbation import DetectorNoise
from shared.sim.perturbation import profile as perturbation_profile
from shared.sim.robot import SimulatedRobot


@pytest.mark.timeout(600)
def test_a_hop_drives_on_a_map_file_without_truth(map0, world0, tmp_path):
    save_map(map0, tmp_path / "robot.snmap")  # the map file alone: no sidecar
    assert not truth_path(tmp_path / "robot.snmap").exists()
    tmap = load_map(tmp_path / "robot.snmap")
    assert all(n.true_pose is None for n in tmap.nodes)
    paper = perturbation_profile("paper")
    # the simulator puts the robot on node 0 (it knows where that is; the robot does not)
    robot = SimulatedRobot(world0, map0.node(0).true_pose, paper, np.random.default_rng(7))
    nav = LocalNavigator(rng=np.random.default_rng(8), line_noise=DetectorNoise(paper))
    target = map0.adjacency()[0][0]
    approaches = run_mission(tmap, 0, target, robot, robot, nav)  # no truth: no residuals
    assert [a.node for a in approaches] == [target]
    assert approaches[0].dx_m is None
    # judged by the simulator's truth afterwards: on the node's capture pose
    dx, dy, dth = residual(map0, robot.truth(), target, approaches[0].view)
    assert math.hypot(dx, dy) < 0.05 and abs(dth) < math.radians(1.0), (dx, dy, dth)
