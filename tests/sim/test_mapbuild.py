"""The map cache and the guard against a map of another world."""

from __future__ import annotations

import pytest

from shared.method.topomap import MapFormatError, save_map
from shared.sim.mapbuild import (
    WorldMismatchError,
    cached_map_path,
    check_world,
    load_or_build,
    teach_key,
    world_digest,
)
from tests.method.test_topomap import small_map


def test_cache_key_names_seed_world_fingerprint_profile_and_format(tmp_path, monkeypatch):
    monkeypatch.setenv("STEREONAV_CACHE_DIR", str(tmp_path))
    p = cached_map_path(0, "paper")
    assert p.parent == tmp_path and world_digest(0) in p.name and "paper" in p.name
    assert world_digest(0) == world_digest(0) != world_digest(1)


def test_cache_key_names_the_base_model_and_every_teach_setting(tmp_path, monkeypatch):
    from shared.method.teaching import ExplorationParams

    monkeypatch.setenv("STEREONAV_CACHE_DIR", str(tmp_path))
    biased, white = cached_map_path(0, "paper"), cached_map_path(0, "paper", "white")
    assert "-biased-compass-" in biased.name and "-white-compass-" in white.name
    odometry = cached_map_path(0, "paper", params=ExplorationParams(heading_reference="odometry"))
    assert "-biased-odometry-" in odometry.name
    fewer = cached_map_path(0, "paper", params=ExplorationParams(n_nodes=40))
    assert len({biased, white, odometry, fewer}) == 4
    # `crowded` is taught as `paper` (nobody there); `double` doubles the base's noise too
    assert cached_map_path(0, "crowded") == biased
    assert teach_key("double") != teach_key("paper") == teach_key("crowded")


def test_a_map_of_another_world_is_refused_with_advice(tmp_path):
    tmap = small_map()
    tmap.meta.update(world_seed=0, world_digest="0123456789ab")  # an older world generator
    save_map(tmap, tmp_path / "old.snmap")
    with pytest.raises(WorldMismatchError, match="another version of world 0.*rebuild"):
        load_or_build(0, "paper", map_path=str(tmp_path / "old.snmap"))
    with pytest.raises(MapFormatError, match="world seed 0, not 3"):
        check_world(tmap, 3)
    tmap.meta["world_digest"] = world_digest(0)
    check_world(tmap, 0)  # the right world passes
