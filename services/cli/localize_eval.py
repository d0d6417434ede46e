"""`stereonav localize-eval`: kidnapped-robot trials (issue 10, DESIGN §8) on one world.

The world's map is loaded or built (cached), its relocalisation index loaded or built (cached
beside the maps under the map's fingerprint), then `trials` trials
(``shared.experiments.kidnapped``: a random free pose within 1 m of a random node, a random
heading) run on `jobs` processes (fresh ones with one BLAS thread each, as the services run),
each loading the world, map and index once. The JSON holds
the rates, `median_s` (the relocalisation's compute per trial: shortlist and confirmation,
the renders of the simulated camera excluded), the load average before and after, and every
trial.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from services.common.settings import SERVICE_PROCESS_ENV
from shared.experiments.kidnapped import TrialResult, draw_starts, run_trial, summary
from shared.method.relocalisation import (
    InProcessConfirmer,
    RelocalisationParams,
    load_or_build_index,
)
from shared.method.topomap import map_fingerprint
from shared.sim.mapbuild import cache_dir, load_or_build
from shared.sim.profiles import sim_profile
from shared.sim.world import generate_world


@dataclass(frozen=True)
class LocalizeEvalConfig:
    world_seed: int = 0
    trials: int = 100
    profile: str = "paper"
    seed: int = 0  #: draws the start poses
    jobs: int = 2
    map_path: str | None = None
    #: the relocalisation's settings (default: RelocalisationParams())
    params: RelocalisationParams = RelocalisationParams()
    #: the stereo head's mode (``images``: the map taught and the trials seen from images)
    sensor: str = "lines"


_STATE: dict = {}


def _prepare(config: LocalizeEvalConfig):
    """(world, map, index) of the configuration; the index built once and cached."""
    sim = sim_profile(config.profile)
    tmap = load_or_build(config.world_seed, sim.map_profile, map_path=config.map_path,
                         sensor=config.sensor)
    index = load_or_build_index(tmap, lambda n, v: tmap.node(n).models[v].segments_cam_m,
                                map_fingerprint(tmap), cache_dir())
    return generate_world(config.world_seed), tmap, index


def _init(config: LocalizeEvalConfig) -> None:
    world, tmap, index = _prepare(config)
    _STATE.update(config=config, world=world, map=tmap, index=index,
                  confirmer=InProcessConfirmer(tmap, params=config.params))


def _trial(task: tuple[int, int, tuple[float, float, float]]) -> dict:
    from shared.method.geometry import Pose2D

    k, node, start = task
    c: LocalizeEvalConfig = _STATE["config"]
    result = run_trial(_STATE["world"], _STATE["map"], _STATE["index"], _STATE["confirmer"],
                       node, Pose2D(*start), sim_profile(c.profile).perturbation,
                       seed=c.world_seed * 1000 + c.seed * 100_000 + k, params=c.params,
                       sensor_mode=c.sensor)
    return result.to_dict()


def evaluate(config: LocalizeEvalConfig, progress=None) -> dict:
    """Run the trials; the JSON document of the command."""
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    world, tmap, _ = _prepare(config)  # builds and caches what the processes then load
    starts = draw_starts(world, tmap, config.trials, config.seed)
    tasks = [(k, node, (p.x_m, p.y_m, p.theta_rad)) for k, (node, p) in enumerate(starts)]
    results: list[dict] = []
    if config.jobs <= 1:
        _init(config)
        for t in tasks:
            results.append(_trial(t))
            if progress:
                progress(results[-1])
    else:
        # fresh processes with one BLAS thread each, as the system's services run (the
        # trials are the parallelism: two processes of two spinning OpenBLAS threads each on
        # 2 cores took 2.1x the compute of one thread each, measured side by side)
        ctx = mp.get_context("spawn")
        saved = {k: os.environ.get(k) for k in SERVICE_PROCESS_ENV}
        os.environ.update(SERVICE_PROCESS_ENV)
        try:
            with ctx.Pool(config.jobs, initializer=_init, initargs=(config,)) as pool:
                for r in pool.imap(_trial, tasks):
                    results.append(r)
                    if progress:
                        progress(r)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    trials = [TrialResult(**r) for r in results]
    return {**summary(trials), "world_seed": config.world_seed, "profile": config.profile,
            "sensor": config.sensor,
            "seed": config.seed, "jobs": config.jobs, "params": asdict(config.params), "wall_s": time.perf_counter() - t0,
            "load_avg_before": list(load_before), "load_avg_after": list(os.getloadavg()),
            "results": results}


def write_json(path: Path, doc: dict, command: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({**doc, "command": command}, indent=2))
    tmp.replace(path)
