"""The fast renderer (painter's algorithm, OpenCV anti-aliasing) against the first, exact-depth
one kept as its oracle (issue #24: pixels in, fast rendering)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from shared.method.camera import StereoRig, camera_pose
from shared.method.geometry import Pose2D
from shared.method.stereo import detect_segments
from shared.sim.crowd import box, place
from shared.sim.exploration import exploration_path
from shared.sim.painter import painter_order
from shared.sim.render import depth_buffer
from shared.sim.stereo_images import ImageParams, render_image
from shared.sim.stereo_images_reference import render_image_reference

RIG = StereoRig()
#: (exploration path index, head pan): the corridor, a room corner close to a wall, a turn
VIEWS = ((0, 0.0), (20, 1.0), (45, -2.0))


def _camera(world, view):
    x, y = exploration_path(world)[view[0]]
    return camera_pose(Pose2D(float(x), float(y), 0.0), RIG, view[1])


def _painted_ids(painted) -> np.ndarray:
    ids = np.full((RIG.height_px, RIG.width_px), -1, np.int32)
    for k in range(len(painted)):
        outline = np.rint(painted.polygons_px[k] * 16).astype(np.int32)
        cv2.fillConvexPoly(ids, outline, int(painted.index[k]), cv2.LINE_8, 4)
    return ids


@pytest.mark.parametrize("view", VIEWS)
def test_painting_far_to_near_leaves_the_face_the_depth_buffer_finds_nearest(world0, view):
    """Away from face outlines (a pixel whose 3 x 3 neighbourhood sees one face), the last face
    painted at a pixel is the nearest one there (measured: all of them, at the three views)."""
    cam = _camera(world0, view)
    ids = _painted_ids(painter_order(world0.faces, world0.face_normals, RIG, cam))
    db = depth_buffer(world0, RIG, cam)
    nearest = np.where(db.face_id >= 0, db.world_face[np.maximum(db.face_id, 0)], -1)
    grown = (nearest + 1).astype(np.float32)
    inner = cv2.erode(grown, np.ones((3, 3))) == cv2.dilate(grown, np.ones((3, 3)))
    assert inner.mean() > 0.8
    assert np.mean(ids[inner] == nearest[inner]) >= 0.999


def test_a_box_before_the_far_end_of_a_long_wall_is_painted_over_it():
    """A depth sort of face centres gets this wrong: the long wall's centre lies nearer than
    the box standing in front of its far end."""
    wall = place(box(12.0, 0.2, 2.5), [Pose2D(6.0, 1.5, 0.0)])  # x 0-12 m, y 1.4-1.6 m
    cabinet = place(box(0.6, 0.6, 1.5), [Pose2D(9.0, 0.9, 0.0)])  # in front of x = 9 m
    faces = np.concatenate([wall.faces, cabinet.faces])
    normals = np.concatenate([wall.normals, cabinet.normals])
    cam = camera_pose(Pose2D(0.0, 0.0, 0.0), RIG, 0.0)  # looking along the wall, at x
    painted = painter_order(faces, normals, RIG, cam)
    order = painted.index.tolist()
    wall_side = [k for k in order if k < len(wall.faces)
                 and np.allclose(normals[k], [0.0, -1.0, 0.0])]  # the face towards us
    cabinet_faces = [k for k in order if k >= len(wall.faces)]
    assert wall_side and cabinet_faces
    assert all(order.index(wall_side[0]) < order.index(k) for k in cabinet_faces)
    centre_depth = cam.to_camera(faces.mean(axis=1))[:, 2]
    assert centre_depth[wall_side[0]] < centre_depth[cabinet_faces].min()  # the trap is set


@pytest.fixture(scope="module")
def image_pairs(world0):
    """(fast, reference) images without noise, at each view."""
    params = ImageParams(noise_sigma=0.0)
    return [(render_image(world0, RIG, cam, np.random.default_rng(0), params),
             render_image_reference(world0, RIG, cam, np.random.default_rng(0), params))
            for cam in (_camera(world0, v) for v in VIEWS)]


def test_fast_images_match_the_reference_away_from_edges(image_pairs):
    """At least 99 % of the pixels more than 2 px from any edge of the reference are within
    4 grey levels of it (measured 99.90-99.96 %)."""
    for fast, ref in image_pairs:
        near_edge = cv2.dilate(cv2.Canny(ref, 20, 60), np.ones((5, 5), np.uint8)) > 0
        diff = np.abs(fast.astype(int) - ref.astype(int))
        assert np.mean(~near_edge) > 0.6
        assert np.mean(diff[~near_edge] <= 4) >= 0.99


def _covered(lines: np.ndarray, others: np.ndarray, tol_px: float = 1.5,
             samples: int = 10) -> np.ndarray:
    """(N,) share of 10 points along each line within tol_px of one of `others`."""
    t = (np.arange(samples) + 0.5) / samples
    pts = (lines[:, None, :2] + t[None, :, None] * (lines[:, None, 2:] - lines[:, None, :2]))
    a, d = others[:, :2], others[:, 2:] - others[:, :2]
    q = pts.reshape(-1, 2)
    s = np.clip(((q[:, None] - a[None]) * d[None]).sum(-1) / np.maximum((d * d).sum(1), 1e-12),
                0.0, 1.0)
    dist = np.linalg.norm(a[None] + s[..., None] * d[None] - q[:, None], axis=-1).min(axis=1)
    return (dist.reshape(len(lines), samples) <= tol_px).mean(axis=1)


def test_the_front_end_finds_the_same_segments_in_both(image_pairs):
    """LSD's segments longer than 20 px in either image lie along segments of the other: at
    least 85 % of them over 80 % of their length (measured 92-95 % both ways, with noise)."""
    for fast, ref in image_pairs:
        found = []
        for image in (fast, ref):
            lines = detect_segments(image)
            found.append(lines[np.hypot(lines[:, 2] - lines[:, 0],
                                        lines[:, 3] - lines[:, 1]) > 20])
        assert len(found[0]) > 100 and len(found[1]) > 100
        assert np.mean(_covered(found[0], found[1]) >= 0.8) >= 0.85
        assert np.mean(_covered(found[1], found[0]) >= 0.8) >= 0.85
