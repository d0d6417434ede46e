"""People and robots (profile ``crowded``) in the simulated images (issue #24: pixels in):
solids that hide the world, with their inner edges drawn."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from shared.method.camera import StereoRig, camera_pose
from shared.method.geometry import Pose2D
from shared.method.stereo import detect_segments
from shared.sim.crowd import PERSON, ROBOT, merge, place, with_obstacles
from shared.sim.exploration import exploration_path
from shared.sim.stereo_images import ImageParams, render_image, render_stereo_pair
from shared.sim.stereo_images_reference import render_image_reference

RIG = StereoRig()
QUIET = ImageParams(noise_sigma=0.0)
PERSON_AHEAD_M = 2.5


@pytest.fixture(scope="module")
def scene(world0):
    """The corridor's start, a person 2.5 m ahead and a robot beside and behind them."""
    x, y = (float(v) for v in exploration_path(world0)[0])
    robot = Pose2D(x, y, 0.0)
    obstacles = merge(place(PERSON, [Pose2D(x + PERSON_AHEAD_M, y, 0.0)]),
                      place(ROBOT, [Pose2D(x + 4.0, y + 0.5, 0.3)]))
    return robot, obstacles


def _person_box_px(robot: Pose2D) -> tuple[int, int, int, int]:
    """Columns and rows (x0, x1, y0, y1) inside the person's front face, a margin in."""
    depth = PERSON_AHEAD_M - 0.15  # the front face, 0.3 m deep
    half_w = 0.25 * RIG.fx_px / depth
    top = RIG.cy_px + RIG.fy_px * (1.2 - 1.7) / depth  # camera 1.2 m up, person 1.7 m tall
    bottom = RIG.cy_px + RIG.fy_px * 1.2 / depth
    return (int(RIG.cx_px - half_w) + 4, int(RIG.cx_px + half_w) - 4, int(top) + 4,
            min(int(bottom) - 4, RIG.height_px))


def test_people_hide_the_world_behind_them(world0, scene):
    robot, obstacles = scene
    empty = render_stereo_pair(world0, RIG, robot, 0.0, np.random.default_rng(0), QUIET)
    crowded = render_stereo_pair(world0, RIG, robot, 0.0, np.random.default_rng(0), QUIET,
                                 obstacles=obstacles)
    x0, x1, y0, y1 = _person_box_px(robot)
    inside = (slice(y0, y1), slice(x0, x1))
    # the corridor's floor, walls and far end are gone behind the person: the region is
    # the person's few flat shades, not the empty view's varied grey
    changed = np.abs(crowded[0][inside].astype(int) - empty[0][inside].astype(int)) > 4
    assert changed.mean() > 0.5
    outside = np.ones(empty[0].shape, bool)
    outside[max(y0 - 60, 0):, x0 - 80:x1 + 80] = False
    assert np.mean(crowded[0][outside] == empty[0][outside]) > 0.9
    assert not np.array_equal(crowded[1], empty[1])


def test_a_persons_waist_ring_is_an_edge_the_front_end_finds(world0, scene):
    """The ring at 0.85 m lies on the front face only (no shade step): it is drawn as a
    line, and LSD finds a horizontal segment at its image row across the person."""
    robot, obstacles = scene
    left, _ = render_stereo_pair(world0, RIG, robot, 0.0, np.random.default_rng(0),
                                 obstacles=obstacles)
    x0, x1, _, _ = _person_box_px(robot)
    row = RIG.cy_px + RIG.fy_px * (1.2 - 0.85) / (PERSON_AHEAD_M - 0.15)
    lines = detect_segments(left)
    horizontal = np.abs(lines[:, 3] - lines[:, 1]) < 1.5
    at_row = np.abs(0.5 * (lines[:, 1] + lines[:, 3]) - row) < 2.0
    across = (np.minimum(lines[:, 0], lines[:, 2]) < x0 + 20) & \
        (np.maximum(lines[:, 0], lines[:, 2]) > x1 - 20)
    assert np.any(horizontal & at_row & across)


def test_crowded_images_match_the_reference_renderer(world0, scene):
    """The oracle draws the same solids with exact depth: 99 % of the pixels away from
    edges within 4 grey levels."""
    robot, obstacles = scene
    world = with_obstacles(world0, obstacles)
    cam = camera_pose(robot, RIG, 0.0)
    n = len(world0.segments)
    fast = render_image(world, RIG, cam, np.random.default_rng(0), QUIET, n)
    ref = render_image_reference(world, RIG, cam, np.random.default_rng(0), QUIET, n)
    near_edge = cv2.dilate(cv2.Canny(ref, 20, 60), np.ones((5, 5), np.uint8)) > 0
    diff = np.abs(fast.astype(int) - ref.astype(int))
    assert np.mean(diff[~near_edge] <= 4) >= 0.99
