"""`stereonav map check` as a user runs it, on a small hand-made map."""

from __future__ import annotations

import json

import numpy as np
import pytest

from services.cli.main import main
from shared.method.geometry import Pose2D
from shared.method.topomap import Node, StereoModel, TopologicalMap, save_map
from shared.sim.mapbuild import save_built


def small_map(offset_m: float) -> TopologicalMap:
    """Three nodes on a line 1 m apart; node 2 believed `offset_m` further than it is."""
    model = (StereoModel(np.zeros((0, 2, 3), np.float32), 0.0),)
    truth = [Pose2D(float(k), 0.0, 0.0) for k in range(3)]
    believed = [*truth[:2], Pose2D(2.0 + offset_m, 0.0, 0.0)]
    nodes = tuple(Node(k, believed[k], truth[k], model) for k in range(3))
    return TopologicalMap(nodes, ((0, 1), (1, 2)), {"profile": "paper"})


def test_map_check_writes_the_two_figures(tmp_path, capsys):
    path, out = tmp_path / "m.snmap", tmp_path / "check.json"
    save_built(small_map(0.08), path)  # the map and the simulator's truth beside it
    assert main(["map", "check", "--map", str(path), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    # four directed edges, two of them (1 -> 2, 2 -> 1) 8 cm off
    assert doc["hop_error_cm"]["max"] == pytest.approx(8.0)
    assert doc["hop_error_cm"]["median"] == pytest.approx(4.0)
    assert doc["node_error_m"]["max"] == pytest.approx(0.08)
    assert doc["node_error_m"]["median"] == pytest.approx(0.0)
    assert doc["command"].startswith("stereonav map check")
    assert "hop error" in capsys.readouterr().out


def test_map_check_of_a_map_without_its_truth_says_so(tmp_path, capsys):
    path = tmp_path / "robot.snmap"
    save_map(small_map(0.08), path)  # a map as a robot carries it: no truth beside it
    assert main(["map", "check", "--map", str(path)]) == 2
    assert "no truth sidecar" in capsys.readouterr().err


def test_map_check_of_a_corrupt_file_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.snmap"
    bad.write_bytes(b"not a map")
    assert main(["map", "check", "--map", str(bad)]) == 2
    assert "not a stereonav map file" in capsys.readouterr().err


def test_map_check_names_the_default_map_by_how_it_was_taught(tmp_path, monkeypatch):
    """Without --map: the cached default map of the base model and heading asked for."""
    import shared.sim.mapbuild

    asked = {}

    def load_or_build(world_seed, profile, **kw):
        asked.update(kw, world_seed=world_seed, profile=profile)
        return small_map(0.0)

    monkeypatch.setattr(shared.sim.mapbuild, "load_or_build", load_or_build)
    out = tmp_path / "c.json"
    assert main(["map", "check", "--world-seed", "2", "--base-noise", "white",
                 "--heading-reference", "odometry", "--json", str(out)]) == 0
    assert (asked["world_seed"], asked["profile"], asked["base_noise"]) == (2, "paper", "white")
    assert asked["params"].heading_reference == "odometry"
    assert json.loads(out.read_text())["hop_error_cm"]["max"] == pytest.approx(0.0)
