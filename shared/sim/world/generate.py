"""The `World` and :func:`generate_world`: one seed, identical arrays (DESIGN §3).

Generation in steps: layout and walls, furniture, wall items and floor/ceiling detail, a top
up to `MIN_SEGMENTS`, then the occupancy grid. Everything is drawn from
`np.random.default_rng(seed)`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.sim.world.builder import (
    CENTRE_FREE_M,
    CORRIDOR_BAND_M,
    DEPTH_M,
    DOOR_FREE_M,
    GRID_RESOLUTION_M,
    HEIGHT_M,
    MIN_SEGMENTS,
    WIDTH_M,
    Builder,
)
from shared.sim.world.faces import supporting_faces
from shared.sim.world.furniture import Placer, place_along, scatter_cartons
from shared.sim.world.layout import Door, Room, build_walls, plan_layout
from shared.sim.world.occupancy import occupancy_grid
from shared.sim.world.wall_items import add_floor_ceiling, add_wall_item, add_wall_items


@dataclass(frozen=True, eq=False)
class World:
    """The wire-frame world. Arrays are read-only.

    segments: (N, 2, 3) line segments, world frame (m).
    segment_labels: (N,) int8 index into `SEGMENT_KINDS`.
    faces: (M, 4, 3) planar convex quads that occlude (wall sides, jambs, soffits, furniture
      sides and tops); the floor and ceiling planes are not faces.
    face_normals: (M, 3) outward unit normals: every face bounds a closed solid (the floor
      and ceiling close the walls), so a face whose normal points away from a camera is
      hidden behind the solid's other faces (back-face culling is exact).
    segment_faces: (N, K) int32 the faces each segment lies on (within `ON_FACE_M` in front
      of the face, overlapping it), padded with -1: a face never hides its own segments.
    occupancy: (H, W) bool, True = blocked (walls, furniture footprints, outside).
    clearance_m: (H, W) float32, distance from each cell centre to the nearest blocked cell's
      edge (m); 0 on blocked cells.
    """

    segments: np.ndarray
    segment_labels: np.ndarray
    faces: np.ndarray
    face_normals: np.ndarray
    segment_faces: np.ndarray
    bounds_m: np.ndarray
    seed: int
    occupancy: np.ndarray
    clearance_m: np.ndarray
    grid_resolution_m: float
    grid_origin_m: np.ndarray
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]

    @staticmethod
    def from_arrays(segments: np.ndarray, faces: np.ndarray | None = None,
                    face_normals: np.ndarray | None = None) -> World:
        """A bare world of given segments and faces (for tests and hand-made scenes): no
        rooms or doors, an all-free occupancy grid over the segments' extent."""
        seg = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 3)
        fc = np.zeros((0, 4, 3)) if faces is None else np.asarray(faces, np.float64).reshape(-1, 4, 3)
        nr = np.zeros((0, 3)) if face_normals is None else np.asarray(face_normals, np.float64)
        pts = np.concatenate([seg.reshape(-1, 3), fc.reshape(-1, 3), np.zeros((1, 3))])
        lo, hi = pts.min(0), pts.max(0)
        shape = tuple(int(v) for v in np.maximum(np.ceil((hi - lo)[:2][::-1] / 0.05), 1))
        nr = nr.reshape(-1, 3)
        return World(segments=seg, segment_labels=np.zeros(len(seg), np.int8), faces=fc,
                     face_normals=nr, segment_faces=supporting_faces(seg, fc, nr),
                     bounds_m=hi - lo, seed=-1,
                     occupancy=np.zeros(shape, bool), clearance_m=np.full(shape, np.inf, np.float32),
                     grid_resolution_m=0.05, grid_origin_m=lo, rooms=(), doors=())

    def _cell(self, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(..., 2) points -> row, col indices and an in-grid mask."""
        p = (np.asarray(xy_m, dtype=np.float64) - self.grid_origin_m[:2]) / self.grid_resolution_m
        col = np.floor(p[..., 0]).astype(np.int64)
        row = np.floor(p[..., 1]).astype(np.int64)
        h, w = self.occupancy.shape
        inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        return np.clip(row, 0, h - 1), np.clip(col, 0, w - 1), inside

    def is_free(self, xy_m: np.ndarray | tuple[float, float], clearance_m: float = 0.0) -> bool:
        """True where a disc of radius `clearance_m` about `xy_m` touches nothing blocked."""
        row, col, inside = self._cell(np.asarray(xy_m, dtype=np.float64))
        return bool(inside) and bool(self.clearance_m[row, col] >= max(clearance_m, 1e-9))

    def line_of_sight(
        self,
        a_xy_m: np.ndarray | tuple[float, float],
        b_xy_m: np.ndarray | tuple[float, float],
        clearance_m: float = 0.0,
    ) -> bool:
        """True when the straight line a -> b at robot height crosses no wall or furniture
        (doorways pass), keeping `clearance_m` from anything blocked all along it."""
        a = np.asarray(a_xy_m, dtype=np.float64)
        b = np.asarray(b_xy_m, dtype=np.float64)
        n = max(2, int(math.ceil(np.hypot(*(b - a)) / (0.25 * self.grid_resolution_m))) + 1)
        pts = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        row, col, inside = self._cell(pts)
        return bool(np.all(inside) and np.all(self.clearance_m[row, col] >= max(clearance_m, 1e-9)))

    def room_at(self, xy_m: np.ndarray | tuple[float, float]) -> int | None:
        """Index into `rooms` of the room holding `xy_m`, or None (inside a wall)."""
        for k, room in enumerate(self.rooms):
            if room.contains(xy_m):
                return k
        return None


def generate_world(seed: int = 0) -> World:
    """A seeded wire-frame world: identical arrays for one seed (DESIGN §3)."""
    rng = np.random.default_rng(seed)
    bld = Builder()
    # step 1: corridor, rooms, walls with doorways
    rooms, walls, doors, sides_all = plan_layout(rng)
    build_walls(bld, walls, sides_all)
    # step 2: furniture against the walls, keeping room centres and doorways free
    placer = Placer(GRID_RESOLUTION_M)
    for fp in bld.footprints:
        placer.take(fp)
    for room in rooms:
        if room.kind == "corridor":
            band = room.size_m[1] - 2 * CORRIDOR_BAND_M
            placer.take(np.array([[room.x_min_m, room.centre_m[1] - band / 2],
                                  [room.x_max_m, room.centre_m[1] - band / 2],
                                  [room.x_max_m, room.centre_m[1] + band / 2],
                                  [room.x_min_m, room.centre_m[1] + band / 2]]))
        else:
            placer.reserve_disc(room.centre_m, CENTRE_FREE_M)
    for door in doors:
        n = np.array([math.cos(door.normal_rad), math.sin(door.normal_rad)])
        t = np.array([-n[1], n[0]])
        c = door.centre_m
        hw = door.width_m / 2 + 0.3
        placer.take(np.array([c - hw * t - DOOR_FREE_M * n, c + hw * t - DOOR_FREE_M * n,
                              c + hw * t + DOOR_FREE_M * n, c - hw * t + DOOR_FREE_M * n]))
    for room, sides in zip(rooms, sides_all, strict=True):
        corridor = room.kind == "corridor"
        for i in rng.permutation(4):
            place_along(bld, placer, sides[int(i)], rng, room.kind, corridor)
        if not corridor:
            scatter_cartons(bld, placer, room, rng, int(rng.integers(3, 8)))
    # step 3: wall items, floor and ceiling panels
    for room, sides in zip(rooms, sides_all, strict=True):
        add_wall_items(bld, sides, rng, room.kind == "corridor")
        add_floor_ceiling(bld, room, rng)
    # step 4: top up with wall items until the world holds enough edges
    rooms_only = [k for k, r in enumerate(rooms) if r.kind != "corridor"]
    for _ in range(400):
        if sum(len(s) for s in bld.segments) >= MIN_SEGMENTS:
            break
        add_wall_item(bld, sides_all[int(rng.choice(rooms_only))], rng)
    # step 5: free space at robot height
    occupancy, clearance = occupancy_grid(bld.footprints, GRID_RESOLUTION_M)

    def frozen(a: np.ndarray) -> np.ndarray:
        a = np.ascontiguousarray(a)
        a.setflags(write=False)
        return a

    segments = np.concatenate(bld.segments)
    faces = np.concatenate(bld.faces)
    normals = np.concatenate(bld.normals)
    return World(
        segments=frozen(segments),
        segment_labels=frozen(np.concatenate(bld.labels)),
        faces=frozen(faces),
        face_normals=frozen(normals),
        segment_faces=frozen(supporting_faces(segments, faces, normals)),
        bounds_m=frozen(np.array([WIDTH_M, DEPTH_M, HEIGHT_M])),
        seed=int(seed),
        occupancy=frozen(occupancy),
        clearance_m=frozen(clearance),
        grid_resolution_m=GRID_RESOLUTION_M,
        grid_origin_m=frozen(np.zeros(3)),
        rooms=tuple(rooms),
        doors=tuple(doors),
    )
