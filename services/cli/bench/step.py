"""`python services/cli/bench/step.py [STEPS]`: the in-process navigator step on a closed-loop
approach to node 10 of world 0 (`paper`), wall and CPU time, median.

Written against names every version of the project has had (``LocalNavigator``,
``SimulatedRobot``, the cached map), so the same file measures an older checkout too: put
that checkout first on ``PYTHONPATH`` and run two of them at once, on the same load (see
BENCHMARKS.md). The same seeds give the same scenes: the final true pose printed says
whether the two drove the same approach.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from shared.method.geometry import Pose2D
from shared.method.local_navigation import LocalNavigator
from shared.sim.capture_truth import true_view_pose
from shared.sim.mapbuild import load_or_build
from shared.sim.perturbation import DetectorNoise, profile
from shared.sim.robot import SimulatedRobot
from shared.sim.world import generate_world


def main(steps: int) -> dict:
    tmap, prof, world = load_or_build(0, "paper"), profile("paper"), generate_world(0)
    node = tmap.node(10)
    ref = true_view_pose(node, 0)
    h = ref.theta_rad
    pose = Pose2D(ref.x_m - 0.3 * np.cos(h), ref.y_m - 0.3 * np.sin(h), h)
    robot = SimulatedRobot(world, pose, prof, np.random.default_rng(0))
    nav = LocalNavigator(rng=np.random.default_rng(1), line_noise=DetectorNoise(prof))
    nav.begin(node, 0)
    nav.precompute()
    wall, cpu = [], []
    for k in range(steps + 1):  # the first step is left out
        scene = robot.capture()
        t, c = time.perf_counter(), time.process_time()
        out = nav.step(scene)
        if k:
            wall.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
        if out.reached:
            nav.begin(node, 0)
        robot.command(out.vx_mps, out.vy_mps, out.omega_radps)
    truth = robot.truth()
    return {"code": str(sys.modules["shared"].__path__[0]),
            "navigator_step_ms": 1e3 * float(np.median(wall)),
            "navigator_step_cpu_ms": 1e3 * float(np.median(cpu)),
            "final_true_pose": [truth.x_m, truth.y_m, truth.theta_rad]}


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]) if len(sys.argv) > 1 else 30)))
