"""`python -m services.cli.bench.bus`: recognition throughput through the worker pool, 1 vs 2
workers, side by side in one run (the services as processes on an embedded router).

Each round is one control step as the controller sends it (`WorkerPool.map`): the three
view angles in one job per worker, each job carrying the scene once, the angle predicted to
score best located on one worker and the others only scored (`plan_step`), the scale
entries of a coherent step. With 2 workers the same system also runs the prediction always
missing, and the split before (each job locating its own best angle), side by side. Throughput is control
steps per second over `--rounds` rounds after the model databases are warm on every worker,
one step at a time (one robot: latency-bound) and two at a time (two robots).
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from services.cli.bench import emit
from services.cli.launcher import LocalSystem, SystemConfig
from services.controller.adapters import plan_step, split_angles
from shared.bus.pool import WorkerPool
from shared.bus.schemas import RecognitionJob
from shared.bus.session import free_tcp_port, open_session
from shared.method.camera import StereoRig
from shared.method.geometry import Pose2D
from shared.method.recognition import RecognitionResult, best_scoring, build_model_database, run_job
from shared.method.teaching import ExplorationParams
from shared.sim.capture_truth import true_view_pose
from shared.sim.exploration import explore
from shared.sim.mapbuild import save_built
from shared.sim.perturbation import profile, true_rig
from shared.sim.stereo_head import capture_scene
from shared.sim.world import generate_world


def corridor_map(path: Path) -> tuple[Path, np.ndarray, tuple[float, float]]:
    """A 4-node stretch of world 0's corridor, a scene 0.3 m behind node 1 and the scale range
    a coherent step searches there."""
    world = generate_world(0)
    c = world.rooms[0]
    start = np.array([c.x_min_m + 4.0, c.centre_m[1]])
    tmap = explore(world, np.array([start, start + np.array([2.4, 0.0])]),
                   params=ExplorationParams(n_nodes=4))
    save_built(tmap, path)
    node = tmap.node(1)
    ref = true_view_pose(node, 0)
    h = ref.theta_rad
    pose = Pose2D(ref.x_m - 0.3 * math.cos(h), ref.y_m - 0.3 * math.sin(h), h)
    prof = profile("paper")
    scene = capture_scene(world, true_rig(StereoRig(), prof), pose, prof, np.random.default_rng(0))
    # the temporal coherence's range once the approach is trusted: round the scene's scale
    scale = run_job(scene, build_model_database(node.models[0].segments_cam_m, 0.0)).scale
    return path, scene.astype(np.float32), (scale / 1.25, scale * 1.25)


def throughput(map_path: Path, scene: np.ndarray, workers: int, rounds: int,
               scale_range: tuple[float, float]) -> dict:
    """Control steps per second through the pool, one step at a time (one robot) and two at
    a time (two robots), each step's angles planned over the workers as the controller does
    (`plan_step`: the predicted best angle located, the others scored only; the prediction is
    the previous step's best, as the navigator's smoothed scores give it on a fixed scene).
    With 2 or more workers, also in the same system: the prediction always missing (one more
    job per step), and the split before issue 11's fix (every job locating its own best)."""
    scratch = Path(tempfile.mkdtemp(prefix="stereonav-bench-"))
    config = SystemConfig(workers=workers, port=free_tcp_port(),
                          zenoh_listen=f"tcp/127.0.0.1:{free_tcp_port()}", map_path=str(map_path),
                          log_dir=scratch, state_dir=scratch / "state")
    with LocalSystem(config, 4) as system, open_session(system.bus_settings()) as s:
        pool = WorkerPool(s)
        pool.wait_for_workers(workers, timeout_s=30)
        angles = (-1.0, 0.0, 1.0)

        def job(tag: str, group: list[float], **kw) -> RecognitionJob:
            return RecognitionJob(job_id=tag, scene_lines_px=scene, node_id=1, view=0,
                                  angle_rad=math.radians(group[0]),
                                  more_angles_rad=tuple(math.radians(a) for a in group[1:]),
                                  scale_range=scale_range, locate_best_only=True, **kw)

        def results(jobs: list[RecognitionJob], groups: list[tuple[int, ...]]) -> list:
            out = {}
            for r, g in zip(pool.map(jobs, timeout_s=60), groups, strict=True):
                for k, d in zip(g, (r.result, *r.more_results), strict=True):
                    out[k] = RecognitionResult.from_dict(d)
            return [out[k] for k in sorted(out)]

        def planned(tag: str, predicted: int) -> int:
            """One step as PoolLocalNavigator.step runs it; returns its best angle."""
            plans = plan_step(len(angles), workers, predicted)
            got = results([job(f"{tag}-{k}", [angles[i] for i in p.angles],
                               scores_only=not p.locate) for k, p in enumerate(plans)],
                          [p.angles for p in plans])
            best = best_scoring(got)
            if not got[best].located:
                results([job(f"{tag}-again", [angles[best]])], [(0,)])
            return best

        def halves(tag: str, predicted: int) -> int:
            groups = [list(g) for g in split_angles(range(len(angles)), workers)]
            got = results([job(f"{tag}-{k}", [angles[i] for i in g]) for k, g in enumerate(groups)],
                          [tuple(g) for g in groups])
            return best_scoring(got)

        for w in range(3 * workers):  # every worker builds its databases before timing
            pool.map([job(f"warm{w}-{k}", [a]) for k, a in enumerate(angles)], timeout_s=120)
        best = planned("probe", 1)
        arms = {"predicted": (planned, lambda: best)}
        if workers > 1:
            arms["predicted_missing"] = (planned, lambda: (best + 1) % len(angles))
            arms["before"] = (halves, lambda: best)
        out: dict = {"workers": workers, "steps": rounds}
        for name, (run_step, predict) in arms.items():
            t0 = time.perf_counter()
            for r in range(rounds):
                run_step(f"{name}-r{r}", predict())
            one_robot = time.perf_counter() - t0

            def robot(tag: str, run_step=run_step, predict=predict) -> None:
                for r in range(rounds // 2):
                    run_step(f"{tag}{r}", predict())

            threads = [threading.Thread(target=robot, args=(f"{name}-{t}",)) for t in "ab"]
            t0 = time.perf_counter()
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            two_robots = time.perf_counter() - t0
            out[name] = {"steps_per_s": rounds / one_robot, "step_ms": 1e3 * one_robot / rounds,
                         "steps_per_s_two_robots": 2 * (rounds // 2) / two_robots}
        pool.close()
    out.update(out["predicted"])  # the controller's plan: the headline figures
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rounds", type=int, default=40)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path, scene, scale_range = corridor_map(Path(tmp) / "corridor.snmap")
        one = throughput(path, scene, 1, args.rounds, scale_range)
        two = throughput(path, scene, 2, args.rounds, scale_range)
    out = {"scene_lines": int(len(scene)), "scene_bytes": int(scene.nbytes),
           "scale_range": list(scale_range), "one_worker": one, "two_workers": two,
           "load_avg": list(os.getloadavg())}
    for arm in ("predicted", "predicted_missing", "before"):
        suffix = "" if arm == "predicted" else f"_{arm}"
        out[f"throughput_ratio_2_vs_1{suffix}"] = (two[arm]["steps_per_s"]
                                                  / one["predicted"]["steps_per_s"])
        out[f"throughput_ratio_2_vs_1_two_robots{suffix}"] = (
            two[arm]["steps_per_s_two_robots"] / one["predicted"]["steps_per_s_two_robots"])
    emit(out, args.json)


if __name__ == "__main__":
    main()
