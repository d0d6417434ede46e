"""`stereonav bench`: every speed figure, measured side by side in one run on this machine.

Ratios (speedups, share of the GEMM rate) are the point: absolute times move with the load
of the machine, ratios measured in the same run much less.
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np

from services.cli.bench.pgh import run_all as pgh_figures
from services.cli.bench.render import benchmark_view_ms
from shared.method.coherence import CoherenceParams
from shared.method.geometry import Pose2D
from shared.method.local_navigation import LocalNavigator, NavigatorParams
from shared.method.recognition import prepare_scene, run_job
from shared.sim.capture_truth import true_view_pose
from shared.sim.perturbation import DetectorNoise
from shared.sim.perturbation import profile as perturbation_profile
from shared.sim.robot import SimulatedRobot
from shared.sim.world import generate_world


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm-up (caches, allocator)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1e3)


def navigation_figures(world_seed: int, steps: int) -> dict[str, float]:
    """The control step in process, on a closed-loop approach to map node 10 from 0.3 m
    behind it (paper noise, simulated base): each step's capture, the navigator's step with
    the temporal coherence (what the controller does per frame) and, on the same scene, a
    navigator without it (the full search), side by side; `recognition_job_ms`: one scene
    against the three view angles' databases, each located, at the full search."""
    from shared.sim.mapbuild import load_or_build

    tmap = load_or_build(world_seed, "paper")
    prof = perturbation_profile("paper")
    world = generate_world(world_seed)
    node = tmap.node(10)
    view = 0
    ref = true_view_pose(node, view)
    heading = ref.theta_rad
    pose = Pose2D(ref.x_m - 0.3 * np.cos(heading), ref.y_m - 0.3 * np.sin(heading), heading)
    robot = SimulatedRobot(world, pose, prof, np.random.default_rng(0))
    navs = []
    for enabled in (True, False):
        nav = LocalNavigator(NavigatorParams(coherence=CoherenceParams(enabled=enabled)),
                             rng=np.random.default_rng(1), line_noise=DetectorNoise(prof))
        nav.begin(node, view)
        nav.precompute()
        navs.append(nav)
    coherent, full = navs
    scene = robot.capture()
    dbs = [coherent.database(a) for a in coherent.job_angles()]

    def job() -> None:
        prepared = prepare_scene(scene, dbs[0].pgh, coherent.recognition_params.max_scene_lines)
        for db in dbs:
            run_job(prepared, db, coherent.recognition_params)

    # wall and CPU time of each part: on a shared machine the wall time is mostly waiting for
    # a core, the process's CPU time much less so (BLAS threads included)
    times: dict[str, list[float]] = {k: [] for k in ("capture", "step", "full")}
    cpu: dict[str, list[float]] = {k: [] for k in ("capture", "step", "full")}
    for k in range(steps + 1):  # the first step (full search for both, databases warm) is left out
        t0, c0 = time.perf_counter(), time.process_time()
        scene = robot.capture()
        t1, c1 = time.perf_counter(), time.process_time()
        out = coherent.step(scene)
        t2, c2 = time.perf_counter(), time.process_time()
        full.step(scene)
        t3, c3 = time.perf_counter(), time.process_time()
        if k:
            for part, dt, dc in (("capture", t1 - t0, c1 - c0), ("step", t2 - t1, c2 - c1),
                                 ("full", t3 - t2, c3 - c2)):
                times[part].append(dt)
                cpu[part].append(dc)
        if out.reached:  # stay on the approach: drive on from where the robot stands
            coherent.begin(node, view)
            full.begin(node, view)
        robot.command(out.vx_mps, out.vy_mps, out.omega_radps)
    cycle = np.add(times["capture"], times["step"])
    cycle_cpu = np.add(cpu["capture"], cpu["step"])
    return {
        "capture_cpu_ms": float(np.median(cpu["capture"]) * 1e3),
        "navigator_step_cpu_ms": float(np.median(cpu["step"]) * 1e3),
        "navigator_step_full_search_cpu_ms": float(np.median(cpu["full"]) * 1e3),
        "control_cycle_cpu_ms": float(np.median(cycle_cpu) * 1e3),
        "capture_ms": float(np.median(times["capture"]) * 1e3),
        "navigator_step_ms": float(np.median(times["step"]) * 1e3),
        "navigator_step_p90_ms": float(np.percentile(times["step"], 90) * 1e3),
        "navigator_step_full_search_ms": float(np.median(times["full"]) * 1e3),
        "coherence_speedup": float(np.median(np.divide(times["full"], times["step"]))),
        "control_cycle_ms": float(np.median(cycle) * 1e3),
        "recognition_job_ms": _median_ms(job, max(3, steps // 4)),
        "scene_lines": int(len(scene)),
        "model_database_entries": int(dbs[0].n_entries),
    }


def map_build_figures(world_seed: int) -> dict[str, float]:
    from shared.sim.mapbuild import build_map

    t = time.perf_counter()
    tmap = build_map(world_seed, "paper")
    return {"map_build_s": time.perf_counter() - t, "map_nodes": len(tmap.nodes)}


def run_benchmarks(world_seed: int = 0, quick: bool = False) -> dict:
    world = generate_world(world_seed)
    figures: dict = {
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "numpy": np.__version__, "processor": platform.processor() or platform.machine()},
        "profile": "paper",
        "world_seed": world_seed,
    }
    figures.update(pgh_figures(0))
    view = benchmark_view_ms(world, n=10 if quick else 50)
    figures["view_ms"] = view["median_ms"]
    figures["view_p90_ms"] = view["p90_ms"]
    figures["view_lines_median"] = view["median_lines"]
    figures.update(navigation_figures(world_seed, 5 if quick else 40))
    if not quick:
        figures.update(map_build_figures(world_seed))
    return figures
