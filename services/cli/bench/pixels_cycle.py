"""Benchmark of the control cycle from pixels: what a robot with a real stereo camera pays.

``python -m services.cli.bench.pixels_cycle [--steps N] [--json FILE]``

A closed-loop approach to node 10 of world 0 (``paper``) in each sensor mode, in one run, with
OpenCV held to one thread. Under ``images`` the left image is rendered first (the simulator's
cost, timed apart and left out of the cycle) and the cycle is the front end's scene (LSD on
the left image) and the navigator's step; under ``lines`` the scene comes as lines and the
cycle is the navigator's step alone (``capture_scene``, the simulator's line-level sensor,
timed apart). Each mode runs on its own map (built and cached on first use). Medians in ms;
the load average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import cv2
import numpy as np

from services.cli.bench import emit
from shared.method.camera import camera_pose
from shared.method.geometry import Pose2D
from shared.method.local_navigation import LocalNavigator
from shared.method.stereo import scene_lines
from shared.method.topomap import TopologicalMap
from shared.sim.capture_truth import true_view_pose
from shared.sim.image_head import FRONT_END
from shared.sim.mapbuild import load_or_build
from shared.sim.perturbation import DetectorNoise, profile
from shared.sim.robot import SimulatedRobot
from shared.sim.stereo_images import render_image
from shared.sim.world import generate_world


def approach(sensor: str, steps: int, tmap: TopologicalMap | None = None,
             node_id: int = 10) -> dict:
    """Median ms of the simulator's capture and of the robot's cycle over `steps` steps
    towards node `node_id` of `tmap` (default: world 0's map for the mode)."""
    tmap = tmap or load_or_build(0, "paper", sensor=sensor)
    prof, world = profile("paper"), generate_world(int(tmap.meta.get("world_seed", 0)))
    node = tmap.node(node_id)
    view = true_view_pose(node, 0)  # 0.3 m behind the node, along its first view
    h = view.theta_rad
    pose = Pose2D(view.x_m - 0.3 * np.cos(h), view.y_m - 0.3 * np.sin(h), h)
    robot = SimulatedRobot(world, pose, prof, np.random.default_rng(0))
    nav = LocalNavigator(rng=np.random.default_rng(1), line_noise=DetectorNoise(prof))
    nav.begin(node, 0)
    nav.precompute()
    simulate, cycle, scene_sizes = [], [], []
    for k in range(steps + 1):  # the first step is left out
        t0 = time.perf_counter()
        if sensor == "images":
            cam = camera_pose(robot.base.true_pose, robot.rig)
            left = render_image(world, robot.rig, cam, np.random.default_rng([0, k]))
        else:
            lines = robot.capture()
        t1 = time.perf_counter()
        scene = scene_lines(left, FRONT_END) if sensor == "images" else lines
        out = nav.step(scene)
        t2 = time.perf_counter()
        if k:
            simulate.append(t1 - t0)
            cycle.append(t2 - t1)
            scene_sizes.append(len(scene))
        if out.reached:
            nav.begin(node, 0)
        robot.command(out.vx_mps, out.vy_mps, out.omega_radps)
    return {"simulated_capture_ms": 1e3 * float(np.median(simulate)),
            "cycle_ms": 1e3 * float(np.median(cycle)),
            "cycle_p90_ms": 1e3 * float(np.percentile(cycle, 90)),
            "median_scene_lines": float(np.median(scene_sizes))}


def run(steps: int) -> dict:
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        out: dict = {"load_avg_before": list(os.getloadavg()), "steps": steps,
                     "opencv_threads": 1}
        for sensor in ("lines", "images"):
            out[sensor] = approach(sensor, steps)
        out["load_avg_after"] = list(os.getloadavg())
        return out
    finally:
        cv2.setNumThreads(threads)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    emit(run(args.steps), args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
