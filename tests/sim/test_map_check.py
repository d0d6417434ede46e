"""The map check's two figures (shared.experiments.map_check) on poses with known errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.experiments.map_check import check_poses, hop_errors_m, node_errors_m
from shared.method.geometry import Pose2D, compose

TRUTH = [Pose2D(0.0, 0.0, 0.0), Pose2D(1.2, 0.0, 0.3), Pose2D(2.0, 0.9, 1.2),
         Pose2D(1.0, 1.5, -2.0)]
EDGES = [(0, 1), (1, 2), (2, 3), (0, 3)]


def test_a_map_equal_to_the_truth_has_no_error():
    c = check_poses(TRUTH, TRUTH, EDGES)
    assert c.hop_error_cm.max == pytest.approx(0.0, abs=1e-9)
    assert c.node_error_m.max == pytest.approx(0.0, abs=1e-12)
    assert c.edges_directed == 2 * len(EDGES) and c.nodes == len(TRUTH)


def test_a_map_moved_rigidly_drives_every_hop_right_but_every_node_is_off():
    # the whole map turned by 20 deg and shifted: a hop driven in the frame of its start node
    # is the same hop, while every node is elsewhere
    move = Pose2D(0.5, -0.3, math.radians(20.0))
    moved = [compose(move, p) for p in TRUTH]
    c = check_poses(moved, TRUTH, EDGES)
    assert c.hop_error_cm.max == pytest.approx(0.0, abs=1e-9)
    assert c.node_error_m.median > 0.3


def test_a_node_placed_off_errs_on_its_own_edges_by_the_offset():
    believed = list(TRUTH)
    believed[2] = Pose2D(2.0 + 0.03, 0.9 - 0.04, 1.2)  # 5 cm off, heading right
    both = np.array([(i, j) for i, j in EDGES] + [(j, i) for i, j in EDGES])
    hops = hop_errors_m(believed, TRUTH, both)
    touches = (both == 2).any(axis=1)
    assert hops[touches] == pytest.approx(0.05)
    assert hops[~touches] == pytest.approx(0.0, abs=1e-12)
    assert node_errors_m(believed, TRUTH) == pytest.approx([0.0, 0.0, 0.05, 0.0])


def test_a_heading_error_turns_the_hops_that_start_there_only():
    delta = math.radians(2.0)
    believed = list(TRUTH)
    believed[0] = Pose2D(0.0, 0.0, delta)
    both = np.array([(0, 1), (1, 0), (0, 3), (3, 0)])
    hops = hop_errors_m(believed, TRUTH, both)
    chord = [2.0 * math.hypot(TRUTH[j].x_m, TRUTH[j].y_m) * math.sin(delta / 2) for j in (1, 3)]
    assert hops[[0, 2]] == pytest.approx(chord)
    assert hops[[1, 3]] == pytest.approx(0.0, abs=1e-12)
    c = check_poses(believed, TRUTH, [(0, 1), (0, 3)])
    assert c.worst_edge == (0, 3) and c.hop_error_cm.max == pytest.approx(100 * chord[1])


def test_poses_of_different_maps_are_refused():
    with pytest.raises(ValueError, match="3 believed poses but 4"):
        check_poses(TRUTH[:3], TRUTH, EDGES)
