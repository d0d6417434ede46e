"""Tiny maps for the studies' tests: three nodes of a world (paper profile), 0.75 m apart,
written into a map cache under the names `load_or_build` looks for, so the commands under test
find them as they would find the real maps (a one-hop experiment takes a few seconds where a
real map's ten-node pair takes minutes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

TINY_WORLDS = (0, 1)


def tiny_map(world_seed: int):
    from shared.sim.exploration import ExplorationParams, exploration_path, explore
    from shared.sim.mapbuild import world_digest
    from shared.sim.perturbation import profile
    from shared.sim.world import generate_world

    world = generate_world(world_seed)
    path = exploration_path(world)
    start = path[0]
    end = next(p for p in path if np.linalg.norm(p - start) >= 1.5)
    end = start + (end - start) * 1.5 / np.linalg.norm(end - start)
    tmap = explore(world, np.array([start, end]), profile=profile("paper"), seed=world_seed,
                   params=ExplorationParams(n_nodes=3, views_per_node=12))
    tmap.meta["world_digest"] = world_digest(world_seed)
    return tmap


def write_tiny_cache(cache: Path, worlds: tuple[int, ...] = TINY_WORLDS) -> Path:
    """The tiny maps of `worlds` in the map cache `cache`."""
    from shared.sim.mapbuild import cached_map_path, save_built

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("STEREONAV_CACHE_DIR", str(cache))
        for ws in worlds:
            save_built(tiny_map(ws), cached_map_path(ws, "paper"))
    return cache
