"""Benchmark of the view renderer: wall-clock time per view at random free poses."""

from __future__ import annotations

import math
import time

import numpy as np

from shared.method.camera import StereoRig, camera_pose
from shared.method.geometry import Pose2D
from shared.sim.render import DEFAULT_PARAMS, RenderParams, render_view
from shared.sim.world import World


def random_free_poses(world: World, n: int, rng: np.random.Generator,
                      clearance_m: float = 0.3) -> list[Pose2D]:
    """n robot poses drawn uniformly over the free space (with clearance), random heading."""
    poses: list[Pose2D] = []
    lo, hi = world.grid_origin_m[:2], world.grid_origin_m[:2] + world.bounds_m[:2]
    while len(poses) < n:
        xy = rng.uniform(lo, hi)
        if world.is_free(xy, clearance_m):
            poses.append(Pose2D(float(xy[0]), float(xy[1]), float(rng.uniform(-math.pi, math.pi))))
    return poses


def benchmark_view_ms(world: World, n: int = 50, seed: int = 0, rig: StereoRig | None = None,
                      params: RenderParams = DEFAULT_PARAMS) -> dict:
    """Render `n` views at random free poses; time per view (ms) and visible lines per view."""
    rig = rig or StereoRig()
    poses = random_free_poses(world, n, np.random.default_rng(seed))
    render_view(world, rig, camera_pose(poses[0], rig), params)  # warm-up
    times, counts = [], []
    for pose in poses:
        cam = camera_pose(pose, rig)
        t = time.perf_counter()
        view = render_view(world, rig, cam, params)
        times.append((time.perf_counter() - t) * 1e3)
        counts.append(len(view))
    t_ms, c = np.array(times), np.array(counts)
    return {
        "views": int(n),
        "world_segments": int(len(world.segments)),
        "world_faces": int(len(world.faces)),
        "median_ms": float(np.median(t_ms)),
        "p90_ms": float(np.percentile(t_ms, 90)),
        "max_ms": float(t_ms.max()),
        "median_lines": float(np.median(c)),
        "mean_lines": float(c.mean()),
        "max_lines": int(c.max()),
        "min_lines": int(c.min()),
    }
