"""Building, caching and loading the default map: the one place that knows how.

The planner service, the CLI and the evaluation all get their map through here, so the
cache key (world seed, a fingerprint of the world this code generates for it, perturbation
profile, the base model it was taught under, the teach settings, the sensor mode, map-format
version) is defined once.
"""

from __future__ import annotations

import functools
import hashlib
import json
import multiprocessing as mp
import os
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import numpy as np

from shared.method.topomap import FORMAT_VERSION, MapFormatError, TopologicalMap, load_map, save_map
from shared.sim.capture_truth import attach_truth, load_truth, save_truth
from shared.sim.exploration import ExplorationParams, exploration_path, explore
from shared.sim.image_head import check_sensor
from shared.sim.perturbation import profile as perturbation_profile
from shared.sim.profiles import sim_profile
from shared.sim.world import generate_world


def cache_dir() -> Path:
    base = os.environ.get("STEREONAV_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "stereonav"
    )
    return Path(base)


@functools.lru_cache(maxsize=256)
def world_digest(world_seed: int) -> str:
    """A fingerprint of the world a seed generates *with this code*: a map cached for an
    older world generator must never be served for the current one. Memoised: generating a
    world takes ~0.4 s, and an evaluation's processes (forked after its maps are loaded) ask
    for every world's digest again."""
    world = generate_world(world_seed)
    h = hashlib.sha256()
    for a in (world.segments, world.faces):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:12]


def teach_key(profile: str, base_noise: str = "biased",
              params: ExplorationParams | None = None) -> str:
    """Names how a map is taught: the base model and the heading reference in words, every
    other setting (the base's magnitudes for the profile, the exploration's) by a digest."""
    params = params or ExplorationParams()
    base = sim_profile(profile).base_params(base_noise)
    settings = json.dumps({"base": asdict(base), "explore": asdict(params)}, sort_keys=True)
    digest = hashlib.sha256(settings.encode()).hexdigest()[:8]
    return f"{base_noise}-{params.heading_reference}-{digest}"


def cached_map_path(world_seed: int, profile: str, base_noise: str = "biased",
                    params: ExplorationParams | None = None, sensor: str = "lines") -> Path:
    """Keyed by world seed, world fingerprint, perturbation profile, how the map was taught
    (:func:`teach_key`) and map-format version.

    A simulation profile names its map's profile (`crowded`: `paper`'s map, taught with
    nobody there). A map taught from images names its sensor mode (``-images``); one taught
    from lines keeps the name every cached map had before images existed, so those caches
    stay valid."""
    profile = sim_profile(profile).map_profile
    mode = "" if check_sensor(sensor) == "lines" else f"-{sensor}"
    return cache_dir() / (f"map-world{world_seed}-{world_digest(world_seed)}-{profile}"
                          f"-{teach_key(profile, base_noise, params)}{mode}"
                          f"-v{FORMAT_VERSION}.snmap")


def build_map(
    world_seed: int = 0,
    profile: str = "paper",
    *,
    base_noise: str = "biased",
    params: ExplorationParams | None = None,
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    sensor: str = "lines",
) -> TopologicalMap:
    """Explore the seeded world under the robot's own base (`base_noise`, the profile's
    magnitudes), its models from the head in mode `sensor`; the per-node model capture runs
    on `jobs` processes."""
    tmap = _explore(world_seed, profile, base_noise, params, jobs, progress, sensor)
    tmap.meta["world_digest"] = world_digest(world_seed)
    return tmap


def _explore(world_seed: int, profile: str, base_noise: str, params: ExplorationParams | None,
             jobs: int | None, progress: Callable[[int, int], None] | None,
             sensor: str = "lines") -> TopologicalMap:
    world = generate_world(world_seed)
    prof = perturbation_profile(profile)
    base = sim_profile(profile).base_params(base_noise)
    jobs = jobs or min(2, os.cpu_count() or 1)
    path = exploration_path(world)
    if jobs <= 1:
        return explore(world, path, profile=prof, params=params, base_params=base,
                       seed=world_seed, progress=progress, sensor=sensor)
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    with ctx.Pool(jobs) as pool:
        def run(fn, args_list):
            return pool.imap(_star, [(fn, a) for a in args_list])

        return explore(world, path, profile=prof, params=params, base_params=base,
                       seed=world_seed, progress=progress, map_nodes=run, sensor=sensor)


def _star(fn_args):
    fn, args = fn_args
    return fn(*args)


class WorldMismatchError(MapFormatError):
    """A map file made for another world than the one the services simulate."""


def check_world(tmap: TopologicalMap, world_seed: int) -> None:
    """Refuse a map whose recorded world differs from the world of `world_seed` (its models
    would be compared with scenes of another world: every recognition would be wrong)."""
    seed = tmap.meta.get("world_seed")
    digest = tmap.meta.get("world_digest")
    if seed is not None and int(seed) != world_seed:
        raise WorldMismatchError(f"the map was built for world seed {seed}, not {world_seed}")
    if digest is not None and digest != world_digest(world_seed):
        raise WorldMismatchError(
            f"the map was built for another version of world {world_seed} "
            f"(fingerprint {digest}, now {world_digest(world_seed)}): rebuild it with "
            f"`stereonav map build --world-seed {world_seed}`")


def load_or_build(world_seed: int = 0, profile: str = "paper", *, map_path: str | None = None,
                  base_noise: str = "biased", params: ExplorationParams | None = None,
                  progress: Callable[[int, int], None] | None = None,
                  sensor: str = "lines") -> TopologicalMap:
    """The map at `map_path`, or the cached default map taught under `base_noise` with
    `params` from the head in mode `sensor` (built and cached on first use), with the true
    capture poses of its truth sidecar on its nodes where it has one (the simulator's;
    `shared.sim.capture_truth`)."""
    profile = sim_profile(profile).map_profile
    if map_path:
        tmap = load_map(map_path)
        check_world(tmap, world_seed)
        return attach_truth(tmap, load_truth(map_path))
    path = cached_map_path(world_seed, profile, base_noise, params, sensor)
    if path.exists():
        try:
            return attach_truth(load_map(path), load_truth(path))
        except Exception:  # a corrupt cache entry is rebuilt, never trusted
            path.unlink(missing_ok=True)
    tmap = build_map(world_seed, profile, base_noise=base_noise, params=params,
                     progress=progress, sensor=sensor)
    save_built(tmap, path)
    return tmap


def save_built(tmap: TopologicalMap, path: str | Path) -> None:
    """A map the simulator built: the map file (what the robot knows) and its truth sidecar
    (where the nodes truly were), the sidecar first so that a map file is never seen
    without it."""
    save_truth(tmap, path)
    save_map(tmap, path)
