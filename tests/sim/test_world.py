"""The seeded wire-frame world: determinism, size, geometry of faces, free space."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.sim.world import (
    CENTRE_FREE_M,
    CORRIDOR_BAND_M,
    DOOR_HEIGHT_M,
    HEIGHT_M,
    SEGMENT_KINDS,
    WALL_M,
    World,
    generate_world,
)

ARRAYS = ("segments", "segment_labels", "faces", "face_normals", "segment_faces", "occupancy",
          "clearance_m", "bounds_m", "grid_origin_m")


def test_same_seed_gives_identical_world(world0):
    again = generate_world(0)
    for name in ARRAYS:
        a, b = getattr(world0, name), getattr(again, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert a.tobytes() == b.tobytes(), name
    assert world0.rooms == again.rooms
    assert world0.doors == again.doors


def test_another_seed_gives_another_world(world0):
    other = generate_world(1)
    assert other.seed == 1
    same_shape = other.segments.shape == world0.segments.shape
    assert not (same_shape and np.array_equal(other.segments, world0.segments))
    assert other.rooms != world0.rooms


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_segment_count(seed):
    n = len(generate_world(seed).segments)
    assert 7000 <= n <= 10000


def test_extent_is_20_by_15_by_2_5(world0):
    np.testing.assert_allclose(world0.bounds_m, [20.0, 15.0, 2.5])
    pts = world0.segments.reshape(-1, 3)
    assert np.all(pts >= -1e-9) and np.all(pts <= world0.bounds_m + 1e-9)
    span = pts.max(0) - pts.min(0)
    assert span[0] > 19.5 and span[1] > 14.5 and span[2] > 2.45
    assert world0.occupancy.shape == (300, 400)
    assert world0.occupancy.dtype == bool


def test_arrays_have_documented_shapes_and_are_read_only(world0):
    n, m = len(world0.segments), len(world0.faces)
    assert world0.segments.shape == (n, 2, 3) and world0.segments.dtype == np.float64
    assert world0.faces.shape == (m, 4, 3) and world0.face_normals.shape == (m, 3)
    assert world0.segment_labels.shape == (n,)
    assert set(np.unique(world0.segment_labels)) == set(range(len(SEGMENT_KINDS)))
    assert world0.segment_faces.shape[0] == n and world0.segment_faces.max() < m
    with pytest.raises(ValueError):
        world0.segments[0, 0, 0] = 1.0
    lengths = np.linalg.norm(world0.segments[:, 1] - world0.segments[:, 0], axis=1)
    assert lengths.min() > 1e-6


def test_faces_are_planar_convex_quads_with_outward_unit_normals(world0):
    f, n = world0.faces, world0.face_normals
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    # every vertex lies in the plane through vertex 0 with the face normal
    off = np.einsum("mkj,mj->mk", f - f[:, :1], n)
    assert np.abs(off).max() < 1e-9
    # convex: consecutive edge turns all have the same sense about the normal, none zero
    e = np.roll(f, -1, axis=1) - f
    turn = np.einsum("mkj,mj->mk", np.cross(e, np.roll(e, -1, axis=1)), n)
    assert np.all(np.abs(turn) > 1e-8)
    assert np.all((turn > 0).all(1) | (turn < 0).all(1))
    # no face lies in the floor or ceiling plane
    z = f[..., 2]
    assert not np.any(np.all(z < 1e-9, axis=1)) and not np.any(np.all(z > HEIGHT_M - 1e-9, axis=1))


def test_face_normals_point_out_of_their_solid(world0):
    """Just behind a floor-to-ceiling face (walls, jambs, tall furniture) lies its solid,
    which the occupancy grid blocks; just in front of a wall face lies a room."""
    f, n = world0.faces, world0.face_normals
    tall = (f[..., 2].min(1) < 1e-9) & (f[..., 2].max(1) > 1.9) & (np.abs(n[:, 2]) < 1e-9)
    assert tall.sum() > 100
    behind = f[tall].mean(1)[:, :2] - 0.01 * n[tall, :2]
    assert all(not world0.is_free(p) for p in behind)
    walls = tall & (f[..., 2].max(1) > HEIGHT_M - 1e-9) & (np.ptp(f[..., :2], axis=1).max(1) > 1.0)
    in_front = f[walls].mean(1)[:, :2] + 0.06 * n[walls, :2]
    assert all(world0.room_at(p) is not None for p in in_front)


def test_doorway_jambs_carry_edges_on_both_wall_faces(world0):
    pts = world0.segments
    for door in world0.doors:
        n = np.array([math.cos(door.normal_rad), math.sin(door.normal_rad)])
        t = np.array([-n[1], n[0]])
        for side in (-1, 1):
            for face in (-1, 1):
                xy = door.centre_m + side * door.width_m / 2 * t + face * WALL_M / 2 * n
                want = np.array([[*xy, 0.0], [*xy, DOOR_HEIGHT_M]])
                d = np.minimum(np.abs(pts - want).max(axis=(1, 2)),
                               np.abs(pts[:, ::-1] - want).max(axis=(1, 2)))
                assert d.min() < 1e-9, (door, side, face)


def test_room_centres_and_doorways_are_free(world0):
    assert world0.rooms[0].kind == "corridor"
    corridor = world0.rooms[0]
    for room in world0.rooms[1:]:
        assert world0.is_free(room.centre_m, CENTRE_FREE_M - 0.1)
        assert world0.room_at(room.centre_m) == world0.rooms.index(room)
    half = corridor.size_m[1] / 2
    for x in np.linspace(corridor.x_min_m + 1.0, corridor.x_max_m - 1.0, 25):
        assert world0.is_free((x, corridor.centre_m[1]), half - CORRIDOR_BAND_M - 0.1)
    for door in world0.doors:
        assert world0.is_free(door.centre_m, door.width_m / 2 - 0.15)
        assert not world0.is_free(door.centre_m, door.width_m / 2 + 0.1)
        a, b = door.approach_points_m(0.8)
        assert world0.line_of_sight(a, b, clearance_m=0.2)
        # from each side of the doorway the room centre (the corridor's centre line) is clear
        for end, k in ((a, door.rooms[0]), (b, door.rooms[1])):
            room = world0.rooms[k]
            target = room.centre_m if k else np.array([door.x_m, room.centre_m[1]])
            assert world0.line_of_sight(end, target, clearance_m=0.2)


def test_walls_and_outside_are_blocked(world0):
    corridor = world0.rooms[0]
    y_wall = corridor.y_min_m - WALL_M / 2  # mid-plane of the corridor's south wall
    xs = np.linspace(0.5, 19.5, 200)
    in_door = np.zeros(len(xs), bool)
    near_jamb = np.zeros(len(xs), bool)  # the grid blocks a cell either side of a jamb
    for door in world0.doors:
        if abs(door.y_m - y_wall) < 1e-6:
            in_door |= np.abs(xs - door.x_m) < door.width_m / 2 - 0.1
            near_jamb |= np.abs(np.abs(xs - door.x_m) - door.width_m / 2) <= 0.1
    assert in_door.any() and (~in_door).sum() > 100
    for x, door, jamb in zip(xs, in_door, near_jamb, strict=True):
        if not jamb:
            assert world0.is_free((x, y_wall)) == bool(door)
    for p in [(-0.5, 5.0), (20.5, 5.0), (5.0, -0.1), (5.0, 15.2), (0.05, 7.0)]:
        assert not world0.is_free(p)


def test_line_of_sight_passes_doorways_and_stops_at_walls(world0):
    corridor = world0.rooms[0]
    checked = 0
    for door in world0.doors:
        if 0 not in door.rooms:
            continue
        room = world0.rooms[door.rooms[0]]
        x = room.centre_m[0]
        if abs(x - door.x_m) < door.width_m / 2 + 0.3:
            continue
        # straight across the corridor wall, away from the doorway: blocked
        assert not world0.line_of_sight(room.centre_m, (x, corridor.centre_m[1]))
        # the same room and corridor through the doorway: clear
        a, b = door.approach_points_m(0.8)
        assert world0.line_of_sight(a, b)
        checked += 1
    assert checked >= 2


def test_occupancy_clearance_is_consistent(world0):
    occ, clr = world0.occupancy, world0.clearance_m
    assert np.all(clr[occ] == 0) and np.all(clr[~occ] > 0)
    free = 1.0 - occ.mean()
    assert 0.5 < free < 0.9  # walls and furniture take a fair part of the floor
    # clearance grows by at most a cell per cell (it is a distance)
    step = world0.grid_resolution_m * 1.01
    assert np.abs(np.diff(clr, axis=1)).max() <= step + 1e-6
    assert np.abs(np.diff(clr, axis=0)).max() <= step + 1e-6


def test_from_arrays_builds_a_bare_world():
    seg = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [[0.0, 1.0, 0.5], [0.0, 1.0, 1.5]]])
    face = np.array([[[0.0, 1.0, 0.0], [1.0, 1.0, 0.0], [1.0, 1.0, 2.0], [0.0, 1.0, 2.0]]])
    w = World.from_arrays(seg, face, np.array([[0.0, -1.0, 0.0]]))
    assert len(w.segments) == 2 and len(w.faces) == 1
    # the second segment lies on the face, the first does not
    assert list(w.segment_faces[:, 0]) == [-1, 0]
    assert w.is_free((0.5, 0.5))
