"""`stereonav eval`: the paper's Table 1 on demand, over many worlds on parallel processes.

Each world's map is loaded or built first (cached, ~10 s a world to build), in this process;
then every (world, experiment) runs as one task on a pool of `jobs` processes, each loading
the world and map it needs once. Results come back with their `world_seed`, in order.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from shared.experiments.search_space import MethodSetting
from shared.experiments.table1 import (
    ExperimentResult,
    choose_experiments,
    paper_mode,
    run_experiment,
    summary,
)
from shared.method.local_navigation import LocalNavigator
from shared.method.topomap import TopologicalMap
from shared.sim.capture_truth import true_view_pose
from shared.sim.crowd import Crowd
from shared.sim.perturbation import DetectorNoise
from shared.sim.profiles import sim_profile
from shared.sim.world import generate_world


@dataclass(frozen=True)
class EvalConfig:
    world_seeds: tuple[int, ...]
    experiments: int  #: per world
    profile: str = "paper"
    seed: int = 0  #: chooses the start/target pairs (with each world's map)
    jobs: int = 2
    paper_mode: bool = False
    base_noise: str = "biased"
    #: record each experiment into an MCAP file here (see `recording_path`)
    mcap_dir: Path | None = None
    #: and each one's ROS 2 twin beside it (services.viz.ros2_recording)
    mcap_ros2: bool = False
    #: the method's parameters (a study's setting, `shared.experiments.search_space`);
    #: None: the defaults (or paper mode's)
    setting: MethodSetting | None = None
    #: the shortest A* path (nodes) of a start/target pair
    min_path_nodes: int = 10
    #: the stereo head's mode: perturbed lines, or rendered images through the front end
    #: (the maps then taught from images too)
    sensor: str = "lines"

    def __post_init__(self) -> None:
        if self.paper_mode and self.setting is not None:
            raise ValueError("paper mode is a setting of its own: give one or the other")


_STATE: dict = {}


def _init(config: EvalConfig, maps: dict[int, str | None], queue) -> None:
    # one BLAS thread per process: the experiments are the parallelism
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    _STATE.clear()
    _STATE.update(config=config, maps=maps, queue=queue, loaded={})


def _world_and_map(world_seed: int) -> tuple:
    loaded = _STATE["loaded"]
    if world_seed not in loaded:
        from shared.sim.mapbuild import load_or_build

        if len(loaded) >= 4:  # longest tasks first mixes the worlds: keep a few in memory
            loaded.pop(next(iter(loaded)))
        sim = sim_profile(_STATE["config"].profile)
        tmap = load_or_build(world_seed, sim.map_profile, map_path=_STATE["maps"][world_seed],
                             base_noise=_STATE["config"].base_noise,
                             sensor=_STATE["config"].sensor)
        loaded[world_seed] = (generate_world(world_seed), tmap)
    return loaded[world_seed]


def recording_path(mcap_dir: Path, k: int, start: int, target: int,
                   world_seed: int | None = None) -> Path:
    """The MCAP file of experiment `k` (0-based) of an evaluation (of world `world_seed` when
    it covers several)."""
    world = "" if world_seed is None else f"world-{world_seed}-"
    return mcap_dir / f"{world}experiment-{k + 1}-{start}-to-{target}.mcap"


def run_task(config: EvalConfig, world, tmap: TopologicalMap, k: int, start: int, target: int,
             world_seed: int, on_node_reached: Callable | None = None) -> dict:
    """Experiment `k` of world `world_seed`: its result as a dict with `world_seed` and
    `wall_s`."""
    sim = sim_profile(config.profile)
    setting = config.setting or MethodSetting()
    if config.paper_mode:
        navigation, navigator = paper_mode()
        setting = MethodSetting(navigation=navigation, navigator=navigator)
    exp_seed = world_seed * 1000 + config.seed  # each world's robots draw their own noise
    local = LocalNavigator(rng=np.random.default_rng([exp_seed, 6, k]),
                           line_noise=DetectorNoise(sim.perturbation), params=setting.navigator,
                           database_params=setting.database,
                           recognition_params=setting.recognition)
    crowd = Crowd(world, seed=exp_seed * 100 + k, n_people=sim.people) if sim.people else None
    recording = None
    if config.mcap_dir is not None:  # the SDK is imported in the worker, after the fork
        from services.cli.experiment_recording import ExperimentRecording

        several = len(config.world_seeds) > 1
        path = recording_path(config.mcap_dir, k, start, target,
                              world_seed if several else None)
        recording = ExperimentRecording(path, tmap, world, goal_id=f"experiment-{k + 1}",
                                        target_node=target, ros2=config.mcap_ros2)
    t0 = time.perf_counter()
    result = run_experiment(tmap, world, start, target, sim.perturbation, local, seed=exp_seed,
                            params=setting.navigation, on_node_reached=on_node_reached,
                            base_params=sim.base_params(config.base_noise), crowd=crowd,
                            observe=recording.observe if recording else None,
                            sensor_mode=config.sensor)
    if recording is not None:
        recording.close(result.reached, result.error)
    return {"world_seed": world_seed, "wall_s": time.perf_counter() - t0, **result.to_dict()}


def _run(indexed: tuple[int, tuple[int, int, int, int]]) -> tuple[int, dict]:
    i, (world_seed, k, start, target) = indexed
    world, tmap = _world_and_map(world_seed)
    queue = _STATE["queue"]
    return i, run_task(_STATE["config"], world, tmap, k, start, target, world_seed,
                       on_node_reached=lambda a: queue.put(1))


def load_maps(config: EvalConfig, map_path: str | None = None,
              progress: Callable[[int, int], None] | None = None) -> dict[int, TopologicalMap]:
    """Every world's map (built and cached where missing); `map_path` only for one world."""
    from shared.sim.mapbuild import load_or_build

    if map_path is not None and len(config.world_seeds) != 1:
        raise ValueError("--map names one world's map: give one world seed with it")
    sim = sim_profile(config.profile)
    return {ws: load_or_build(ws, sim.map_profile, map_path=map_path,
                              base_noise=config.base_noise, progress=progress,
                              sensor=config.sensor)
            for ws in config.world_seeds}


def experiment_tasks(config: EvalConfig, maps: dict[int, TopologicalMap]
                     ) -> list[tuple[int, int, int, int]]:
    """Every (world seed, k, start, target) of an evaluation, in task order."""
    return [(ws, k, s, t) for ws in config.world_seeds
            for k, (s, t) in enumerate(choose_experiments(maps[ws], config.experiments,
                                                          config.seed, config.min_path_nodes))]


def evaluate_worlds(config: EvalConfig, maps: dict[int, TopologicalMap],
                    map_path: str | None = None,
                    on_result: Callable[[list[dict], int], None] | None = None,
                    ) -> tuple[list[dict], float]:
    """Run `config.experiments` reproducible start/target pairs in every world; returns the
    results (dicts of ExperimentResult's fields plus `world_seed`, `wall_s`) and the wall
    seconds. `on_result(finished, planned)` is called after every experiment, with those
    finished so far in task order: a run stopped early keeps them."""
    tasks = experiment_tasks(config, maps)
    hops = [len(maps[ws].plan(s, t)) - 1 for ws, _, s, t in tasks]
    total = sum(hops)
    # longest first (an experiment's time goes with its path): the pool's last tasks are
    # then its shortest, and no process waits long on the other at the end. Each task draws
    # from its own seeds, so the order changes no result; `raw` comes back in task order.
    order = sorted(range(len(tasks)), key=lambda i: -hops[i])
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    queue = ctx.Queue()
    t0 = time.perf_counter()
    mode = " paper-mode" if config.paper_mode else ""
    bar = tqdm(total=total, desc=f"eval ({config.profile}{mode})", unit="node", file=sys.stderr)
    stop = threading.Event()

    def pump() -> None:
        while not stop.is_set():
            try:
                bar.update(queue.get(timeout=0.2))
            except Exception:  # queue.Empty, or closed at the end
                continue

    pumper = threading.Thread(target=pump, daemon=True)
    pumper.start()
    paths = {ws: map_path for ws in config.world_seeds}
    raw: list[dict | None] = [None] * len(tasks)
    try:
        with ctx.Pool(max(1, min(config.jobs, len(tasks))), initializer=_init,
                      initargs=(config, paths, queue)) as pool:
            for i, result in pool.imap_unordered(_run, [(i, tasks[i]) for i in order],
                                                 chunksize=1):
                raw[i] = result
                if on_result is not None:
                    on_result([r for r in raw if r is not None], len(tasks))
    finally:
        stop.set()
        pumper.join()
        bar.close()
    # every slot is filled: the pool ran every task (a failure raised above)
    return [r for r in raw if r is not None], time.perf_counter() - t0


def as_results(raw: list[dict]) -> list[ExperimentResult]:
    fields = set(ExperimentResult.__dataclass_fields__)
    return [ExperimentResult(**{k: v for k, v in r.items() if k in fields}) for r in raw]


def write_json(path: Path, results: list[ExperimentResult] | list[dict], meta: dict) -> None:
    """`meta`, `summary` (over every approached node) and `experiments` (each with its
    `world_seed` when it came from `evaluate_worlds`). Written to a temporary file and
    renamed, so a reader (or a run killed while writing) never sees half a file."""
    rows = [r if isinstance(r, dict) else r.to_dict() for r in results]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps({**meta, "summary": summary(as_results(rows)), "experiments": rows},
                              indent=1))
    os.replace(tmp, path)


def write_figures(out_dir: Path, tmap: TopologicalMap, world_seed: int, profile: str,
                  results: list[ExperimentResult], seed: int) -> list[Path]:
    """Figure 9 (trajectories over the map) and Figure 8 (a model over its scene)."""
    from services.cli.figures import draw_map, draw_overlay
    from shared.method.camera import StereoRig
    from shared.method.recognition import model_view
    from shared.sim.perturbation import true_rig
    from shared.sim.stereo_head import capture_scene

    out_dir.mkdir(parents=True, exist_ok=True)
    world = generate_world(world_seed)
    trajectories = [(np.array(r.trajectory)[:, :2], r.path) for r in results]
    fig9 = out_dir / "trajectories.png"
    draw_map(tmap, world, fig9, trajectories,
             title=f"navigation experiments ({profile} profile)")
    # Figure 8: at an approached node, the reference model reprojected over the scene
    node = tmap.node(results[0].path[1])
    view = results[0].approaches[0]["view"] if results[0].approaches else 0
    prof = sim_profile(profile).perturbation
    pose = true_view_pose(node, view)
    scene = capture_scene(world, true_rig(StereoRig(), prof), pose, prof,
                          np.random.default_rng(seed))
    fig8 = out_dir / "overlay.png"
    draw_overlay(model_view(node.models[view].segments_cam_m, 0.0, StereoRig()), scene, fig8,
                 title=f"node {node.id}, model {view}: model (red) over the sampled scene (blue)")
    return [fig9, fig8]
