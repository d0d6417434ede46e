"""Sensor mode ``images`` offline (issue #24: pixels in): a tiny map taught from rendered pairs
through the front end, a hop driven from pixels, and the commands taking ``--sensor``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from shared.experiments.table1 import run_experiment
from shared.method.local_navigation import LocalNavigator
from shared.sim.crowd import Crowd
from shared.sim.exploration import ExplorationParams, exploration_path, explore
from shared.sim.mapbuild import cached_map_path, save_built, world_digest
from shared.sim.perturbation import DetectorNoise
from shared.sim.perturbation import profile as perturbation_profile
from shared.sim.robot import SimulatedRobot
from tests.support.nearest_segment import distance_to_nearest_segment

PAPER = perturbation_profile("paper")


@pytest.fixture(scope="module")
def images_map(world0):
    """Three nodes 0.75 m apart at the corridor's start, taught from images."""
    path = exploration_path(world0)
    start = path[0]
    end = next(p for p in path if np.linalg.norm(p - start) >= 1.5)
    end = start + (end - start) * 1.5 / np.linalg.norm(end - start)
    tmap = explore(world0, np.array([start, end]), profile=PAPER, seed=0,
                   params=ExplorationParams(n_nodes=3, views_per_node=12), sensor="images")
    tmap.meta["world_digest"] = world_digest(0)
    return tmap


def test_a_map_taught_from_images_holds_models_on_the_worlds_segments(world0, images_map):
    """Every view has a model (those looking back at the corridor's blank end empty, as under
    lines), and the forward model's endpoints, taken to the world by the node's true pose
    and the view's pan, lie on the world's segments (median within 10 cm)."""
    from shared.method.camera import StereoRig, camera_pose

    assert images_map.meta["sensor"] == "images"
    node = images_map.node(1)
    sizes = [len(m.segments_cam_m) for m in node.models]
    assert len(sizes) == 12 and sizes[0] >= 100 and sum(sizes) >= 300, sizes
    forward = node.models[0]
    cam = camera_pose(node.true_pose, StereoRig(), forward.pan_rad)
    points = cam.to_world(forward.segments_cam_m.reshape(-1, 3).astype(np.float64))
    assert np.median(distance_to_nearest_segment(points, world0.segments)) < 0.10


def test_one_hop_driven_from_pixels(world0, images_map):
    nav = LocalNavigator(rng=np.random.default_rng([0, 6, 0]), line_noise=DetectorNoise(PAPER))
    result = run_experiment(images_map, world0, 0, 1, PAPER, nav, seed=0, sensor_mode="images")
    assert result.reached, result.error
    last = result.approaches[-1]
    assert np.hypot(last["dx_cm"], last["dy_cm"]) < 10.0, last


def test_models_from_images_never_see_the_crowd(world0):
    """Scenes show the people; a model is captured in the empty world (DESIGN §7)."""
    start = images_pose(world0)
    crowd = Crowd(world0, seed=3)
    alone = SimulatedRobot(world0, start, PAPER, np.random.default_rng(1), sensor_mode="images")
    crowded = SimulatedRobot(world0, start, PAPER, np.random.default_rng(1), crowd=crowd,
                             sensor_mode="images")
    assert np.array_equal(alone.capture_model(0.0), crowded.capture_model(0.0))


def images_pose(world):
    from shared.method.geometry import Pose2D

    x, y = exploration_path(world)[0]
    return Pose2D(float(x), float(y), 0.0)


def test_an_unknown_sensor_mode_is_refused(world0):
    with pytest.raises(ValueError, match="unknown sensor mode 'pixels'"):
        SimulatedRobot(world0, images_pose(world0), PAPER, np.random.default_rng(0),
                       sensor_mode="pixels")


def test_the_map_cache_names_the_sensor_mode(tmp_path, monkeypatch):
    monkeypatch.setenv("STEREONAV_CACHE_DIR", str(tmp_path))
    lines, images = cached_map_path(0, "paper"), cached_map_path(0, "paper", sensor="images")
    assert lines != images and "-images-" in images.name and "images" not in lines.name
    assert cached_map_path(0, "crowded", sensor="images") == images  # crowded: paper's map


def test_eval_runs_from_images_on_the_cached_images_map(images_map, tmp_path, monkeypatch):
    """`stereonav eval --sensor images` finds the map under its images key (the lines key
    holds none here) and drives its hop from pixels."""
    from services.cli.main import main

    monkeypatch.setenv("STEREONAV_CACHE_DIR", str(tmp_path))
    save_built(images_map, cached_map_path(0, "paper", sensor="images"))
    out = tmp_path / "eval.json"
    rc = main(["eval", "--world-seed", "0", "--experiments", "1", "--min-path-nodes", "2",
               "--jobs", "1", "--sensor", "images", "--json", str(out)])
    assert rc == 0
    doc = json.loads(out.read_text())
    assert doc["sensor"] == "images" and doc["maps_built"] == []
    assert len(doc["experiments"]) == 1 and doc["experiments"][0]["reached"]


@pytest.mark.slow  # the navigator's database for the node: ~50 s on a loaded 2-core machine
def test_pixels_cycle_benchmark_reports_both_modes(images_map):
    """No timing is asserted (speed is for BENCHMARKS.md): both modes' figures are there."""
    from services.cli.bench.pixels_cycle import approach

    for sensor in ("lines", "images"):
        figures = approach(sensor, steps=3, tmap=images_map, node_id=1)
        assert 0 < figures["cycle_ms"] <= figures["cycle_p90_ms"]
        assert figures["simulated_capture_ms"] > 0 and figures["median_scene_lines"] > 20
