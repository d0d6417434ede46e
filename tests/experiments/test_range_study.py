"""The range study's arithmetic, and one view of world 0 looked at from on and behind its node."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from shared.experiments.range_study import (
    Placement,
    depth_ratios,
    sample_views,
    study_view,
    summarise,
)
from shared.method.local_navigation import LocalNavigator
from shared.sim.perturbation import DetectorNoise
from shared.sim.perturbation import profile as perturbation_profile


def _p(d: float, trusted: bool, scale: float, expected: float = 0.8) -> Placement:
    return Placement(0, 1, 2, d, trusted, scale, expected, expected - 0.1, expected + 0.1, 0.5)


def test_depth_ratios_shrink_each_line_by_its_own_depth():
    segs = np.array([[[0, 0, 2.0], [0, 1, 2.0]], [[0, 0, 4.0], [1, 0, 4.0]]], np.float32)
    assert depth_ratios(segs, 1.0) == pytest.approx([2 / 3, 0.8])
    assert depth_ratios(segs, 0.0) == pytest.approx([1.0, 1.0])


def test_summary_counts_trust_and_scale_error_per_distance():
    rows = summarise([_p(0.3, True, 0.8), _p(0.3, True, 0.88), _p(0.3, False, 0.5),
                      _p(0.6, False, 1.0)], distances_m=(0.3, 0.6, 0.9))
    at3, at6, at9 = rows
    assert at3["placements"] == 3 and at3["trusted_fraction"] == pytest.approx(2 / 3)
    assert at3["scale_error_median"] == pytest.approx(0.05)  # |0| and |0.1|
    assert at3["within_tolerance_fraction"] == pytest.approx(1 / 3)  # of all three looks
    assert at3["depth_ratio_spread_median"] == pytest.approx(0.2)
    assert at6["trusted_fraction"] == 0.0 and math.isnan(at6["scale_error_median"])
    assert at9["placements"] == 0 and math.isnan(at9["trusted_fraction"])


@pytest.mark.timeout(600)
def test_a_view_is_trusted_on_its_node_and_reads_a_smaller_scale_from_behind(map0, world0):
    paper = perturbation_profile("paper")
    node, view = sample_views(map0, 1, np.random.default_rng(0))[0]
    nav = functools.partial(LocalNavigator, rng=np.random.default_rng(1),
                            line_noise=DetectorNoise(paper))
    on, behind = study_view(map0, world0, node, view, paper, nav, distances_m=(0.0, 0.3))
    assert on.distance_m == 0.0 and on.trusted and abs(on.scale - 1.0) < 0.03, on
    assert on.expected_scale == 1.0
    assert behind.expected_scale < 1.0 and behind.scale < on.scale, behind
