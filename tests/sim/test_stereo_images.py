"""Stereo images of the wire-frame world (issue #24 item 2): what the front end makes of them
lands on the world's own segments."""

from __future__ import annotations

import numpy as np
import pytest

from shared.method.camera import StereoRig, camera_pose
from shared.method.geometry import Pose2D
from shared.method.stereo import DisparityParams, FrontEndParams, RigCalibration, stereo_edges
from shared.sim.exploration import exploration_path
from shared.sim.stereo_images import ImageParams, render_stereo_pair
from tests.support.nearest_segment import distance_to_nearest_segment

RIG = StereoRig()
NOMINAL = RigCalibration(RIG.fx_px, RIG.cx_px, RIG.cy_px, RIG.baseline_m)
#: the corridor is 12 m deep: the search range covers points from 0.6 m on
FRONT_END = FrontEndParams(disparity=DisparityParams(num_disparities=96))


def _start(world) -> Pose2D:
    x, y = exploration_path(world)[0]
    return Pose2D(float(x), float(y), 0.0)  # looking east along the corridor


@pytest.fixture(scope="module")
def corridor_pair(world0):
    return render_stereo_pair(world0, RIG, _start(world0), 0.0, np.random.default_rng(0))


def test_images_are_grey_frames_with_floor_below_and_ceiling_above(corridor_pair):
    left, right = corridor_pair
    assert left.dtype == np.uint8 and left.shape == (480, 640) and right.shape == left.shape
    assert left[:40].mean() > left[-40:].mean() + 40  # ceiling tiles over floor tiles
    assert not np.array_equal(left, right)


def test_front_end_on_the_rendered_pair_lands_on_the_worlds_segments(world0, corridor_pair):
    """Lifted 3D endpoints, taken to the world frame, lie on the world's segments: median
    within 5 cm, 80 % within 10 cm (measured 3.4 cm and 81 %, depths up to 12 m; 86 % with
    the exact-depth renderer that came first)."""
    edges = stereo_edges(*corridor_pair, NOMINAL, FRONT_END)
    assert edges.lifted.sum() >= 150
    cam = camera_pose(_start(world0), RIG, 0.0)
    points = cam.to_world(edges.segments_cam_m[edges.lifted].reshape(-1, 3))
    d = distance_to_nearest_segment(points, world0.segments)
    assert np.median(d) < 0.05 and np.mean(d < 0.10) >= 0.8, (np.median(d), np.mean(d < 0.1))


def test_the_true_rig_renders_and_its_error_reaches_the_disparities(world0, corridor_pair):
    """Source 8: a baseline 5 % longer in the rendering rig makes the disparities 5 % larger
    for a front end that believes the nominal rig (measured: median ratio 1.048, over the
    segments lifted in both)."""
    longer = RIG.with_(baseline_m=RIG.baseline_m * 1.05)
    pair = render_stereo_pair(world0, longer, _start(world0), 0.0, np.random.default_rng(0))
    assert np.array_equal(pair[0], corridor_pair[0])  # the left camera did not move
    base = stereo_edges(*corridor_pair, NOMINAL, FRONT_END)
    more = stereo_edges(*pair, NOMINAL, FRONT_END)
    both = base.lifted & more.lifted  # the same left segments, one list
    ratio = np.median(more.disparity_px[both] / base.disparity_px[both])
    assert ratio == pytest.approx(1.05, abs=0.01), ratio


def test_rendering_is_deterministic_given_the_generator(world0):
    params = ImageParams(noise_sigma=2.0)
    a = render_stereo_pair(world0, RIG, _start(world0), 0.5, np.random.default_rng(4), params)
    b = render_stereo_pair(world0, RIG, _start(world0), 0.5, np.random.default_rng(4), params)
    c = render_stereo_pair(world0, RIG, _start(world0), 0.5, np.random.default_rng(5), params)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    noise = np.abs(a[0].astype(int) - c[0].astype(int))
    assert 1.0 < noise.mean() < 4.0  # two draws of sigma 2 differ by ~2.3 on average
