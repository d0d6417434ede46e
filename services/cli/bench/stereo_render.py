"""Benchmark of the simulated stereo head: its cost per 640 × 480 pair on one core.

``python -m services.cli.bench.stereo_render [--views N] [--world-seed S] [--json FILE]``

At `views` poses along world `S`'s exploration path (a head pan drawn for each), side by side
in one run with OpenCV held to one thread: the fast renderer of
:mod:`shared.sim.stereo_images` (painter's algorithm, anti-aliased by OpenCV), the first,
exact-depth one kept as its test oracle (:mod:`shared.sim.stereo_images_reference`), with the
crowd of profile ``crowded`` for the fast one, and the line-level sensor of DESIGN §3
(``capture_scene`` + ``capture_model``, profile ``paper``) that the images replace. Medians
and 90th percentiles in ms per pair; the load average is printed with them (absolute times
move with it, the ratios much less).
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from services.cli.bench import emit
from shared.method.camera import StereoRig, camera_pose
from shared.method.geometry import Pose2D
from shared.sim.crowd import Crowd
from shared.sim.exploration import exploration_path
from shared.sim.perturbation import profile as perturbation_profile
from shared.sim.perturbation import true_rig
from shared.sim.stereo_head import capture_model, capture_scene
from shared.sim.stereo_images import render_stereo_pair
from shared.sim.stereo_images_reference import render_image_reference
from shared.sim.world import generate_world


def _times_ms(fn: Callable[[Pose2D, float], object], poses: list[tuple[Pose2D, float]]
              ) -> dict:
    fn(*poses[0])  # warm-up
    times = []
    for pose, pan in poses:
        t = time.perf_counter()
        fn(pose, pan)
        times.append((time.perf_counter() - t) * 1e3)
    return {"median_ms": float(np.median(times)), "p90_ms": float(np.percentile(times, 90))}


def run(views: int, world_seed: int) -> dict:
    world = generate_world(world_seed)
    path = exploration_path(world)
    rng = np.random.default_rng(0)
    picks = np.linspace(0, len(path) - 1, views).astype(int)
    poses = [(Pose2D(float(path[i][0]), float(path[i][1]), 0.0), float(rng.uniform(-np.pi, np.pi)))
             for i in picks]
    nominal = StereoRig()
    profile = perturbation_profile("paper")
    rig = true_rig(nominal, profile)
    crowd = Crowd(world, seed=world_seed)

    def fast(pose: Pose2D, pan: float) -> object:
        return render_stereo_pair(world, rig, pose, pan, rng)

    def fast_crowded(pose: Pose2D, pan: float) -> object:
        return render_stereo_pair(world, rig, pose, pan, rng, obstacles=crowd.solid_at(0.0, []))

    def reference(pose: Pose2D, pan: float) -> object:
        cam = camera_pose(pose, rig, pan)
        return (render_image_reference(world, rig, cam, rng),
                render_image_reference(world, rig, cam.right(rig.baseline_m), rng))

    def lines(pose: Pose2D, pan: float) -> object:
        return (capture_scene(world, rig, pose, profile, rng, pan),
                capture_model(world, rig, nominal, pose, pan, profile, rng))

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        out: dict = {"load_avg_before": list(os.getloadavg()), "world_seed": world_seed,
                     "views": views, "image_px": [rig.width_px, rig.height_px],
                     "opencv_threads": 1}
        out["images_fast_pair"] = _times_ms(fast, poses)
        out["images_fast_crowded_pair"] = _times_ms(fast_crowded, poses)
        out["images_reference_pair"] = _times_ms(reference, poses[: max(3, views // 4)])
        out["lines_scene_plus_model"] = _times_ms(lines, poses)
        out["reference_over_fast"] = (out["images_reference_pair"]["median_ms"]
                                      / out["images_fast_pair"]["median_ms"])
        out["load_avg_after"] = list(os.getloadavg())
        return out
    finally:
        cv2.setNumThreads(threads)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=24)
    ap.add_argument("--world-seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if not 0 <= args.world_seed < 200:
        ap.error("--world-seed must be a tuning world (0-199)")
    emit(run(args.views, args.world_seed), args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
