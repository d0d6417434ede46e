"""The wire-frame world (DESIGN §3): a seeded indoor space of 3D line segments and opaque faces.

A space of 20 m x 15 m x 2.5 m (world frame: x east, y north, z up; origin at the south-west
floor corner). An east-west corridor crosses it; rooms lie south and north of it, each with a
doorway into the corridor and sometimes one into its neighbour. Walls are 0.1 m thick solids,
so both faces carry edges (floor and ceiling junctions, room corners, door jambs and heads,
architraves). Rooms hold furniture of a kind that depends on the room (desks with monitors
and chairs, bookcases with shelf boards and books, filing cabinets, cupboards, wall
cabinets, benches, cardboard boxes), the walls hold items (posters, windows with mullions,
whiteboards, noticeboards, clocks, radiators, switches), floors and ceilings their panel
edges and the ceilings light fittings.

Layout for whoever lays a path through it (`World.rooms`, `World.doors`):

- `rooms[0]` is the corridor; the others are rooms. Each `Room` is the axis-aligned free
  interior between its walls' inner faces (m).
- Furniture stands against the walls, within `FURNITURE_BAND_M` of them; a disc of radius
  `CENTRE_FREE_M` around each room's centre, a zone `DOOR_FREE_M` deep in front of each side
  of every doorway, and the corridor's middle band (all but `CORRIDOR_BAND_M` at either wall)
  are always free, so room centres, doorways and the corridor centre line join up.
- A `Door` is a doorway: its centre on the wall's mid-plane (floor level), its width, and
  `normal_rad`, the direction across the wall from `rooms[0]` into `rooms[1]`.

The free-space description is an occupancy grid at robot height (walls and furniture
footprints; doorways are free): `occupancy[i, j]` covers x in origin_x + [j, j+1) * res and
y in origin_y + [i, i+1) * res (row = y, so `imshow(origin="lower")` draws the floor plan).

Everything is drawn from `np.random.default_rng(seed)`: one seed gives identical arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

WIDTH_M = 20.0  #: extent along x [m]
DEPTH_M = 15.0  #: extent along y [m]
HEIGHT_M = 2.5  #: floor to ceiling [m]
WALL_M = 0.1  #: wall thickness [m]
DOOR_HEIGHT_M = 2.1  #: doorway height [m]
GRID_RESOLUTION_M = 0.05  #: occupancy grid cell [m]
MIN_SEGMENTS = 7300  #: wall items are added until the world holds this many segments

CENTRE_FREE_M = 1.1  #: radius of the free disc at each room centre [m]
DOOR_FREE_M = 1.6  #: depth of the free zone in front of each side of a doorway [m]
FURNITURE_BAND_M = 1.3  #: furniture stands within this distance of a wall [m]
CORRIDOR_BAND_M = 0.45  #: corridor furniture stands within this distance of its walls [m]

#: what each segment belongs to (`World.segment_labels` indexes this tuple)
SEGMENT_KINDS = ("wall", "floor", "ceiling", "furniture", "wall_item")
WALL, FLOOR, CEILING, FURNITURE, WALL_ITEM = range(5)

_BOX_EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]]
)
_BOX_VERTICAL = _BOX_EDGES[8:]


@dataclass(frozen=True)
class Room:
    """Axis-aligned free interior of a room or of the corridor (m)."""

    x_min_m: float
    y_min_m: float
    x_max_m: float
    y_max_m: float
    kind: str  # "corridor", "office", "library", "lab", "store", "kitchen"

    @property
    def centre_m(self) -> np.ndarray:
        return np.array([(self.x_min_m + self.x_max_m) / 2, (self.y_min_m + self.y_max_m) / 2])

    @property
    def size_m(self) -> np.ndarray:
        return np.array([self.x_max_m - self.x_min_m, self.y_max_m - self.y_min_m])

    def contains(self, xy_m: np.ndarray | tuple[float, float]) -> bool:
        x, y = float(xy_m[0]), float(xy_m[1])
        return self.x_min_m <= x <= self.x_max_m and self.y_min_m <= y <= self.y_max_m


@dataclass(frozen=True)
class Door:
    """A doorway: centre on the wall's mid-plane (m), width (m), crossing direction (rad)."""

    x_m: float
    y_m: float
    width_m: float
    #: direction across the wall, from rooms[0] into rooms[1] (0 = +x, pi/2 = +y)
    normal_rad: float
    rooms: tuple[int, int]

    @property
    def centre_m(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m])

    def approach_points_m(self, distance_m: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
        """Points `distance_m` in front of the doorway on the rooms[0] and rooms[1] sides."""
        n = np.array([math.cos(self.normal_rad), math.sin(self.normal_rad)])
        return self.centre_m - distance_m * n, self.centre_m + distance_m * n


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


# --------------------------------------------------------------------------------------------
# geometry helpers

ON_FACE_M = 0.03  #: a segment this close in front of a face (or 1 cm behind) lies on it [m]


def supporting_faces(segments: np.ndarray, faces: np.ndarray, normals: np.ndarray,
                     chunk: int = 512) -> np.ndarray:
    """(N, K) int32 indices of the faces each segment lies on, padded with -1.

    A segment lies on a face when both endpoints are within [-0.01, ON_FACE_M] m of the face's
    plane (along its outward normal) and a stretch of it (> 1 mm) falls inside the quad
    (1 mm margin): box edges lie on their two faces, posters on their wall, a carton's
    bottom edges on the cupboard it stands on."""
    n_seg = len(segments)
    if n_seg == 0 or len(faces) == 0:
        return np.full((n_seg, 1), -1, np.int32)
    offset = np.einsum("mj,mj->m", normals, faces[:, 0])  # (M,)
    edges = np.roll(faces, -1, axis=1) - faces  # (M, 4, 3)
    inward = np.cross(normals[:, None, :], edges)  # (M, 4, 3), in-plane normals of the edges
    centre = faces.mean(1)
    sign = np.sign(np.einsum("mkj,mkj->mk", inward, centre[:, None] - faces))
    inward = inward * sign[..., None]
    inward /= np.maximum(np.linalg.norm(inward, axis=-1, keepdims=True), 1e-12)
    rows, cols = [], []
    for lo in range(0, n_seg, chunk):
        seg = segments[lo:lo + chunk]
        dist = seg @ normals.T - offset  # (C, 2, M)
        cand = np.all((dist >= -0.01) & (dist <= ON_FACE_M), axis=1)  # (C, M)
        si, fi = np.nonzero(cand)
        if len(si) == 0:
            continue
        p0, d = seg[si, 0], seg[si, 1] - seg[si, 0]  # (P, 3)
        m, v = inward[fi], faces[fi]  # (P, 4, 3)
        alpha = np.einsum("pkj,pkj->pk", m, p0[:, None] - v) + 1e-3  # >= 0 inside
        beta = np.einsum("pkj,pj->pk", m, d)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = -alpha / beta
        t_lo = np.max(np.where(beta > 0, r, 0.0), axis=1, initial=0.0)
        t_hi = np.min(np.where(beta < 0, r, 1.0), axis=1, initial=1.0)
        miss = np.any((beta == 0) & (alpha < 0), axis=1)
        keep = ~miss & ((t_hi - t_lo) * np.linalg.norm(d, axis=1) > 1e-3)
        rows.append(si[keep] + lo)
        cols.append(fi[keep])
    r_all = np.concatenate(rows) if rows else np.zeros(0, np.int64)
    c_all = np.concatenate(cols) if cols else np.zeros(0, np.int64)
    counts = np.bincount(r_all, minlength=n_seg)
    out = np.full((n_seg, max(1, int(counts.max(initial=0)))), -1, np.int32)
    order = np.lexsort((c_all, r_all))
    r_all, c_all = r_all[order], c_all[order]
    slot = np.arange(len(r_all)) - np.concatenate([[0], np.cumsum(counts)])[r_all]
    out[r_all, slot] = c_all
    return out



@dataclass(frozen=True)
class _Frame:
    """A placement frame on the floor: origin, unit direction `u` and unit normal `n` (2D)."""

    origin: np.ndarray  # (2,)
    u: np.ndarray  # (2,)
    n: np.ndarray  # (2,)

    def pts(self, a: np.ndarray, b: np.ndarray, z: np.ndarray) -> np.ndarray:
        a, b, z = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float), np.asarray(z, float))
        xy = self.origin + a[..., None] * self.u + b[..., None] * self.n
        return np.concatenate([xy, z[..., None]], axis=-1)

    def at(self, a: float, b: float = 0.0) -> _Frame:
        return _Frame(self.origin + a * self.u + b * self.n, self.u, self.n)

    def rotated(self, yaw_rad: float) -> _Frame:
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        rot = np.array([[c, -s], [s, c]])
        return _Frame(self.origin, rot @ self.u, rot @ self.n)


def _frame_yaw(origin: np.ndarray, yaw_rad: float) -> _Frame:
    u = np.array([math.cos(yaw_rad), math.sin(yaw_rad)])
    return _Frame(np.asarray(origin, float), u, np.array([-u[1], u[0]]))


class _Builder:
    """Accumulates segments, faces and footprints while the world is generated."""

    def __init__(self) -> None:
        self.segments: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.faces: list[np.ndarray] = []
        self.normals: list[np.ndarray] = []
        self.footprints: list[np.ndarray] = []  # (k, 2) convex polygons that block

    def lines(self, seg: np.ndarray, label: int) -> None:
        seg = np.asarray(seg, dtype=np.float64).reshape(-1, 2, 3)
        keep = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1) > 1e-6
        self.segments.append(seg[keep])
        self.labels.append(np.full(int(keep.sum()), label, np.int8))

    def face(self, quad: np.ndarray, normal: np.ndarray) -> None:
        self.faces.append(np.asarray(quad, dtype=np.float64).reshape(1, 4, 3))
        self.normals.append(np.asarray(normal, dtype=np.float64).reshape(1, 3))

    def box(self, fr: _Frame, a0: float, a1: float, b0: float, b1: float, z0: float, z1: float,
            label: int = FURNITURE, edges: str = "all", faces: bool = True,
            footprint: bool = False) -> None:
        """A box [a0,a1] x [b0,b1] x [z0,z1] in frame `fr`: its edges, its faces (no face on
        the floor or the ceiling plane) and optionally its footprint."""
        a = np.array([a0, a1, a1, a0, a0, a1, a1, a0])
        b = np.array([b0, b0, b1, b1, b0, b0, b1, b1])
        z = np.array([z0, z0, z0, z0, z1, z1, z1, z1])
        v = fr.pts(a, b, z)  # (8, 3)
        if edges == "all":
            self.lines(v[_BOX_EDGES], label)
        elif edges == "vertical":
            self.lines(v[_BOX_VERTICAL], label)
        if faces:
            u3 = np.array([*fr.u, 0.0])
            n3 = np.array([*fr.n, 0.0])
            ez = np.array([0.0, 0.0, 1.0])
            self.face(v[[0, 1, 5, 4]], -n3)
            self.face(v[[1, 2, 6, 5]], u3)
            self.face(v[[2, 3, 7, 6]], n3)
            self.face(v[[3, 0, 4, 7]], -u3)
            if z1 < HEIGHT_M - 1e-6:
                self.face(v[[4, 5, 6, 7]], ez)
            if z0 > 1e-6:
                self.face(v[[0, 3, 2, 1]], -ez)
        if footprint:
            self.footprints.append(v[:4, :2].copy())

    def rect(self, fr: _Frame, a0: float, a1: float, z0: float, z1: float, b: float,
             label: int = WALL_ITEM) -> None:
        """A rectangle in the vertical plane b = const of frame `fr`."""
        v = fr.pts(np.array([a0, a1, a1, a0]), np.full(4, b), np.array([z0, z0, z1, z1]))
        self.lines(v[[[0, 1], [1, 2], [2, 3], [3, 0]]], label)

    def hrect(self, fr: _Frame, a0: float, a1: float, b0: float, b1: float, z: float,
              label: int) -> None:
        """A rectangle in the horizontal plane z = const of frame `fr`."""
        v = fr.pts(np.array([a0, a1, a1, a0]), np.array([b0, b0, b1, b1]), np.full(4, z))
        self.lines(v[[[0, 1], [1, 2], [2, 3], [3, 0]]], label)

    def seg(self, fr: _Frame, p: tuple[float, float, float], q: tuple[float, float, float],
            label: int) -> None:
        """One segment between local points p = (a, b, z) and q."""
        self.lines(fr.pts(np.array([p[0], q[0]]), np.array([p[1], q[1]]),
                          np.array([p[2], q[2]])), label)


# --------------------------------------------------------------------------------------------
# layout: corridor, rooms, walls, doorways


@dataclass
class _Wall:
    """A straight wall solid: along `axis` ('x' or 'y') over [s0, s1], across over [c0, c1]."""

    axis: str
    c0: float
    c1: float
    s0: float
    s1: float
    doors: list[tuple[float, float]]
    sides: tuple[bool, bool]  # faces at c0 / c1 exist (outer walls have no outside face)


@dataclass
class _Side:
    """One side of a room's interior: a wall face seen from inside the room."""

    frame: _Frame  # origin at the side's start corner (floor), u along it, n into the room
    length: float
    doors: list[tuple[float, float]]  # doorway intervals along u
    outer: bool  # on an outer wall (windows go here)
    occupied: list[tuple[float, float, float, float]]  # (a0, a1, z0, z1) taken on the face


def _room_sides(room: Room, outer: tuple[bool, bool, bool, bool]) -> list[_Side]:
    """South, east, north, west sides, each running counter-clockwise seen from above."""
    x0, y0, x1, y1 = room.x_min_m, room.y_min_m, room.x_max_m, room.y_max_m
    specs = [((x0, y0), (1, 0), (0, 1), x1 - x0), ((x1, y0), (0, 1), (-1, 0), y1 - y0),
             ((x1, y1), (-1, 0), (0, -1), x1 - x0), ((x0, y1), (0, -1), (1, 0), y1 - y0)]
    return [_Side(_Frame(np.array(o, float), np.array(u, float), np.array(n, float)), length,
                  [], outer[k], []) for k, (o, u, n, length) in enumerate(specs)]


def _cuts(rng: np.random.Generator, length: float, k: int, min_w: float) -> np.ndarray:
    """k+1 boundaries splitting [0, length] into k widths of at least min_w."""
    while True:
        w = rng.uniform(0.6, 1.4, size=k)
        w = w / w.sum() * length
        if w.min() >= min_w:
            return np.concatenate([[0.0], np.cumsum(w)])


ROOM_KINDS = ("office", "library", "lab", "store", "kitchen")


def _layout(rng: np.random.Generator) -> tuple[list[Room], list[_Wall], list[Door],
                                                 list[list[_Side]]]:
    t = WALL_M
    yc = rng.uniform(6.6, 8.4)
    wc = rng.uniform(1.9, 2.3)
    ys, yn = yc - wc / 2, yc + wc / 2  # corridor faces
    rooms = [Room(t, ys, WIDTH_M - t, yn, "corridor")]
    walls = [
        _Wall("x", 0.0, t, 0.0, WIDTH_M, [], (False, True)),
        _Wall("x", DEPTH_M - t, DEPTH_M, 0.0, WIDTH_M, [], (True, False)),
        _Wall("y", 0.0, t, t, DEPTH_M - t, [], (False, True)),
        _Wall("y", WIDTH_M - t, WIDTH_M, t, DEPTH_M - t, [], (True, False)),
    ]
    corridor_s = _Wall("x", ys - t, ys, t, WIDTH_M - t, [], (True, True))
    corridor_n = _Wall("x", yn, yn + t, t, WIDTH_M - t, [], (True, True))
    walls += [corridor_s, corridor_n]
    doors: list[Door] = []
    kinds = list(rng.permutation(ROOM_KINDS))
    for south in (True, False):
        k = int(rng.integers(3, 5))
        cuts = _cuts(rng, WIDTH_M, k, 3.8)
        ya, yb = (t, ys - t) if south else (yn + t, DEPTH_M - t)
        first = len(rooms)
        for i in range(k):
            xa = cuts[i] + (t if i == 0 else t / 2)
            xb = cuts[i + 1] - (t if i == k - 1 else t / 2)
            kind = str(kinds.pop()) if kinds else str(rng.choice(ROOM_KINDS))
            rooms.append(Room(float(xa), float(ya), float(xb), float(yb), kind))
            # step: one doorway into the corridor
            w = rng.uniform(0.9, 1.1)
            xd = rng.uniform(xa + 0.7 + w / 2, xb - 0.7 - w / 2)
            wall = corridor_s if south else corridor_n
            wall.doors.append((xd - w / 2, xd + w / 2))
            y_mid = (wall.c0 + wall.c1) / 2
            # normal from room into corridor
            doors.append(Door(float(xd), float(y_mid), float(w),
                              math.pi / 2 if south else -math.pi / 2, (len(rooms) - 1, 0)))
        for i in range(1, k):
            part = _Wall("y", cuts[i] - t / 2, cuts[i] + t / 2, ya, yb, [], (True, True))
            if rng.random() < 0.5:
                w = rng.uniform(0.9, 1.0)
                yd = rng.uniform(ya + 0.8 + w / 2, yb - 0.8 - w / 2)
                part.doors.append((yd - w / 2, yd + w / 2))
                doors.append(Door(float(cuts[i]), float(yd), float(w), 0.0,
                                  (first + i - 1, first + i)))
            walls.append(part)
    for wall in walls:
        wall.doors.sort()
    # the sides of every room and the doorways on them
    sides_all = []
    for room in rooms:
        outer = (room.y_min_m <= t + 1e-9, room.x_max_m >= WIDTH_M - t - 1e-9,
                 room.y_max_m >= DEPTH_M - t - 1e-9, room.x_min_m <= t + 1e-9)
        sides = _room_sides(room, outer)
        for side in sides:
            o, u = side.frame.origin, side.frame.u
            axis = "x" if abs(u[0]) > 0.5 else "y"
            across = o[1] if axis == "x" else o[0]
            along0 = o[0] if axis == "x" else o[1]
            sign = u[0] if axis == "x" else u[1]
            for wall in walls:
                if wall.axis != axis or min(abs(across - wall.c0), abs(across - wall.c1)) > 1e-6:
                    continue
                for d0, d1 in wall.doors:
                    a0, a1 = sorted(((d0 - along0) * sign, (d1 - along0) * sign))
                    if a0 >= -1e-6 and a1 <= side.length + 1e-6:
                        side.doors.append((a0, a1))
            side.doors.sort()
        sides_all.append(sides)
    return rooms, walls, doors, sides_all


def _build_walls(bld: _Builder, walls: list[_Wall], sides_all: list[list[_Side]]) -> None:
    h, hd = HEIGHT_M, DOOR_HEIGHT_M
    for wall in walls:
        # the solid: faces, footprint pieces, across-thickness edges at doorways
        if wall.axis == "x":
            fr = _Frame(np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0]))
        else:
            fr = _Frame(np.array([0.0, 0.0]), np.array([0.0, 1.0]), np.array([1.0, 0.0]))
        # in this frame a = along (s), b = across (c); normals: +n at c1
        n3 = np.array([*fr.n, 0.0])
        u3 = np.array([*fr.u, 0.0])
        edges = [wall.s0] + [e for d in wall.doors for e in d] + [wall.s1]
        pieces = [(edges[2 * i], edges[2 * i + 1]) for i in range(len(edges) // 2)]
        for s0, s1 in pieces:
            bld.footprints.append(fr.pts(np.array([s0, s1, s1, s0]),
                                         np.array([wall.c0, wall.c0, wall.c1, wall.c1]),
                                         np.zeros(4))[:, :2])
        spans = [(s0, s1, 0.0) for s0, s1 in pieces] + [(d0, d1, hd) for d0, d1 in wall.doors]
        for c, normal, on in ((wall.c0, -n3, wall.sides[0]), (wall.c1, n3, wall.sides[1])):
            if not on:
                continue
            for s0, s1, z0 in spans:
                quad = fr.pts(np.array([s0, s1, s1, s0]), np.full(4, c), np.array([z0, z0, h, h]))
                bld.face(quad, normal)
        for d0, d1 in wall.doors:
            for s, normal in ((d0, u3), (d1, -u3)):  # jambs face into the opening
                quad = fr.pts(np.full(4, s), np.array([wall.c0, wall.c1, wall.c1, wall.c0]),
                              np.array([0.0, 0.0, hd, hd]))
                bld.face(quad, normal)
                bld.seg(fr, (s, wall.c0, 0.0), (s, wall.c1, 0.0), WALL)
                bld.seg(fr, (s, wall.c0, hd), (s, wall.c1, hd), WALL)
            quad = fr.pts(np.array([d0, d1, d1, d0]), np.array([wall.c0, wall.c0, wall.c1, wall.c1]),
                          np.full(4, hd))
            bld.face(quad, np.array([0.0, 0.0, -1.0]))
    for sides in sides_all:
        for side in sides:
            fr, length = side.frame, side.length
            # step: floor junction between doorways, ceiling junction, the start corner
            cuts = [0.0] + [e for d in side.doors for e in d] + [length]
            for i in range(len(cuts) // 2):
                bld.seg(fr, (cuts[2 * i], 0, 0), (cuts[2 * i + 1], 0, 0), WALL)
            bld.seg(fr, (0, 0, h), (length, 0, h), WALL)
            bld.seg(fr, (0, 0, 0), (0, 0, h), WALL)
            for d0, d1 in side.doors:
                # jambs, head, architrave proud of the wall
                bld.seg(fr, (d0, 0, 0), (d0, 0, hd), WALL)
                bld.seg(fr, (d1, 0, 0), (d1, 0, hd), WALL)
                bld.seg(fr, (d0, 0, hd), (d1, 0, hd), WALL)
                e, p = 0.07, 0.015
                bld.seg(fr, (d0 - e, p, 0), (d0 - e, p, hd + e), WALL_ITEM)
                bld.seg(fr, (d1 + e, p, 0), (d1 + e, p, hd + e), WALL_ITEM)
                bld.seg(fr, (d0 - e, p, hd + e), (d1 + e, p, hd + e), WALL_ITEM)
                side.occupied.append((d0 - 0.15, d1 + 0.15, 0.0, h))


# --------------------------------------------------------------------------------------------
# furniture


class _Placer:
    """A floor mask of what is taken (furniture, reserved free zones) for placing furniture."""

    def __init__(self, res: float) -> None:
        self.res = res
        self.taken = np.zeros((int(round(DEPTH_M / res)), int(round(WIDTH_M / res))), np.uint8)

    def _poly(self, poly: np.ndarray) -> np.ndarray:
        return np.round(poly / self.res * 16.0).astype(np.int32)

    def fits(self, poly: np.ndarray, margin: float = 0.05) -> bool:
        lo = np.floor((poly.min(0) - margin) / self.res).astype(int)
        hi = np.ceil((poly.max(0) + margin) / self.res).astype(int) + 1
        if lo.min() < 0 or hi[0] > self.taken.shape[1] or hi[1] > self.taken.shape[0]:
            return False
        c = poly.mean(0)
        grown = c + (poly - c) * (1.0 + 0.0) + margin * np.sign(poly - c)
        mask = np.zeros((hi[1] - lo[1], hi[0] - lo[0]), np.uint8)
        cv2.fillConvexPoly(mask, self._poly(grown - lo * self.res), 1, cv2.LINE_8, 4)
        return not np.any(mask & self.taken[lo[1]:hi[1], lo[0]:hi[0]])

    def take(self, poly: np.ndarray) -> None:
        cv2.fillConvexPoly(self.taken, self._poly(poly), 1, cv2.LINE_8, 4)

    def reserve_disc(self, centre: np.ndarray, radius: float) -> None:
        c = np.round(centre / self.res * 16.0).astype(int)
        cv2.circle(self.taken, (int(c[0]), int(c[1])), int(round(radius / self.res * 16)), 1,
                   -1, cv2.LINE_8, 4)


def _footprint(fr: _Frame, w: float, d: float) -> np.ndarray:
    return fr.pts(np.array([-w / 2, w / 2, w / 2, -w / 2]), np.array([0, 0, d, d]),
                  np.zeros(4))[:, :2]


def _desk(bld: _Builder, fr: _Frame, rng: np.random.Generator, w: float, d: float,
          monitor: bool = True) -> float:
    h = rng.uniform(0.72, 0.76)
    bld.box(fr, -w / 2, w / 2, 0, d, h - 0.03, h)
    for a in (-w / 2 + 0.03, w / 2 - 0.08):
        for b in (0.03, d - 0.08):
            bld.box(fr, a, a + 0.05, b, b + 0.05, 0, h - 0.03, edges="vertical")
    if rng.random() < 0.6:  # modesty panel
        bld.box(fr, -w / 2 + 0.1, w / 2 - 0.1, 0.06, 0.08, h - 0.4, h - 0.03)
    if monitor and rng.random() < 0.8:  # monitor on a stand, keyboard
        a = rng.uniform(-w / 2 + 0.35, w / 2 - 0.35)
        mw, mh = rng.uniform(0.45, 0.6), rng.uniform(0.3, 0.36)
        bld.box(fr, a - 0.03, a + 0.03, 0.12, 0.16, h, h + 0.12, edges="vertical", faces=False)
        bld.box(fr, a - mw / 2, a + mw / 2, 0.1, 0.14, h + 0.1, h + 0.1 + mh)
        bld.rect(fr, a - mw / 2 + 0.02, a + mw / 2 - 0.02, h + 0.12, h + 0.08 + mh, 0.142,
                 FURNITURE)
        bld.box(fr, a - 0.22, a + 0.22, 0.3, 0.45, h, h + 0.025, faces=False)
    return h


def _chair(bld: _Builder, fr: _Frame) -> None:
    """A chair facing -n (towards its desk), its back at b = 0.42..0.46."""
    bld.box(fr, -0.22, 0.22, 0.0, 0.44, 0.42, 0.47)
    bld.box(fr, -0.21, 0.21, 0.42, 0.46, 0.52, 0.9)
    for a in (-0.2, 0.17):
        for b in (0.02, 0.39):
            bld.box(fr, a, a + 0.03, b, b + 0.03, 0.0, 0.42, edges="vertical", faces=False)


def _bookcase(bld: _Builder, fr: _Frame, rng: np.random.Generator, w: float, d: float,
              h: float) -> None:
    t = 0.02
    bld.box(fr, -w / 2, -w / 2 + t, 0, d, 0, h)
    bld.box(fr, w / 2 - t, w / 2, 0, d, 0, h)
    bld.box(fr, -w / 2 + t, w / 2 - t, 0, t, 0, h, faces=False)  # back panel
    n = int(rng.integers(4, 6))
    levels = np.linspace(0.08, h - t, n + 1)
    for z in levels:
        bld.box(fr, -w / 2 + t, w / 2 - t, t, d, z - t, z)
    for z0, z1 in zip(levels[:-1], levels[1:], strict=True):
        if rng.random() < 0.55:  # a row of books: a block with spines
            bw = rng.uniform(0.25, w - 0.1)
            a0 = rng.uniform(-w / 2 + t, w / 2 - t - bw)
            bh = min(rng.uniform(0.18, 0.28), z1 - z0 - 0.04)
            bd = d - rng.uniform(0.03, 0.08)
            bld.box(fr, a0, a0 + bw, t, bd, z0, z0 + bh, faces=True)
            for a in np.sort(rng.uniform(a0 + 0.02, a0 + bw - 0.02, int(rng.integers(3, 8)))):
                bld.seg(fr, (a, bd + 0.001, z0), (a, bd + 0.001, z0 + bh), FURNITURE)


def _cabinet(bld: _Builder, fr: _Frame, rng: np.random.Generator, w: float, d: float,
             h: float, drawers: int) -> None:
    bld.box(fr, -w / 2, w / 2, 0, d, 0.0, h)
    if drawers:
        z = np.linspace(0.05, h - 0.03, drawers + 1)
        for z0, z1 in zip(z[:-1], z[1:], strict=True):
            bld.rect(fr, -w / 2 + 0.03, w / 2 - 0.03, z0 + 0.01, z1 - 0.01, d + 0.002, FURNITURE)
            zh = z1 - 0.06
            bld.seg(fr, (-0.08, d + 0.02, zh), (0.08, d + 0.02, zh), FURNITURE)
    else:  # two doors
        for a0, a1 in ((-w / 2 + 0.02, -0.005), (0.005, w / 2 - 0.02)):
            bld.rect(fr, a0, a1, 0.06, h - 0.02, d + 0.002, FURNITURE)
        for a in (-0.04, 0.04):
            bld.seg(fr, (a, d + 0.02, h * 0.55), (a, d + 0.02, h * 0.55 + 0.14), FURNITURE)


def _counter(bld: _Builder, fr: _Frame, rng: np.random.Generator, w: float, d: float) -> None:
    """A kitchen counter: a plinth, base units of doors or drawers, a worktop."""
    h = 0.88
    bld.box(fr, -w / 2, w / 2, 0, d, 0.0, h)
    bld.seg(fr, (-w / 2, d + 0.001, 0.1), (w / 2, d + 0.001, 0.1), FURNITURE)
    n = max(1, int(round(w / 0.6)))
    a = np.linspace(-w / 2, w / 2, n + 1)
    for a0, a1 in zip(a[:-1], a[1:], strict=True):
        if rng.random() < 0.35:  # a drawer stack
            z = np.linspace(0.1, h - 0.01, 4)
            for z0, z1 in zip(z[:-1], z[1:], strict=True):
                bld.rect(fr, a0 + 0.005, a1 - 0.005, z0 + 0.005, z1 - 0.005, d + 0.002, FURNITURE)
                bld.seg(fr, ((a0 + a1) / 2 - 0.08, d + 0.02, z1 - 0.05),
                        ((a0 + a1) / 2 + 0.08, d + 0.02, z1 - 0.05), FURNITURE)
        else:
            bld.rect(fr, a0 + 0.005, a1 - 0.005, 0.105, h - 0.01, d + 0.002, FURNITURE)
            bld.seg(fr, (a1 - 0.05, d + 0.02, h - 0.25), (a1 - 0.05, d + 0.02, h - 0.1), FURNITURE)
    bld.box(fr, -w / 2, w / 2, 0, d + 0.03, h, h + 0.04)
    if rng.random() < 0.5:  # a sink
        sa = rng.uniform(-w / 2 + 0.35, w / 2 - 0.35)
        bld.hrect(fr, sa - 0.25, sa + 0.25, 0.12, 0.52, h + 0.041, FURNITURE)
        bld.hrect(fr, sa - 0.2, sa + 0.2, 0.16, 0.48, h + 0.041, FURNITURE)


def _wall_cabinet(bld: _Builder, fr: _Frame, w: float) -> None:
    z0, z1, d = 1.45, 2.15, 0.35
    bld.box(fr, -w / 2, w / 2, 0, d, z0, z1)
    n = max(1, int(round(w / 0.5)))
    a = np.linspace(-w / 2 + 0.01, w / 2 - 0.01, n + 1)
    for a0, a1 in zip(a[:-1], a[1:], strict=True):
        bld.rect(fr, a0 + 0.005, a1 - 0.005, z0 + 0.01, z1 - 0.01, d + 0.002, FURNITURE)


def _carton(bld: _Builder, fr: _Frame, rng: np.random.Generator, z0: float = 0.0,
            size: tuple[float, float, float] | None = None) -> None:
    sx, sy, sz = size if size is not None else rng.uniform([0.3, 0.25, 0.2], [0.6, 0.5, 0.5])
    bld.box(fr, -sx / 2, sx / 2, -sy / 2, sy / 2, z0, z0 + sz, footprint=False)
    bld.seg(fr, (-sx / 2, 0, z0 + sz + 0.001), (sx / 2, 0, z0 + sz + 0.001), FURNITURE)


#: furniture kinds along walls per room kind, with weights
_MENUS = {
    "office": (("desk", 5), ("cabinet", 2), ("bookcase", 2), ("cupboard", 1), ("cartons", 1)),
    "library": (("bookcase", 7), ("desk", 1), ("cupboard", 1), ("cartons", 1)),
    "lab": (("bench", 5), ("cupboard", 2), ("cabinet", 1), ("bookcase", 1), ("cartons", 1)),
    "store": (("bookcase", 3), ("cartons", 4), ("cabinet", 2), ("cupboard", 2)),
    "kitchen": (("counter", 5), ("cupboard", 1), ("desk", 1), ("cartons", 1)),
    "corridor": (("cabinet", 2), ("cartons", 1), ("bench_seat", 1)),
}


def _place_along(bld: _Builder, placer: _Placer, side: _Side, rng: np.random.Generator,
                 kind: str, corridor: bool) -> None:
    """Walk along one side, standing furniture against it where it fits."""
    names = [m[0] for m in _MENUS[kind]]
    weights = np.array([m[1] for m in _MENUS[kind]], float)
    a = rng.uniform(0.05, 0.6)
    while a < side.length - 0.4:
        name = str(rng.choice(names, p=weights / weights.sum()))
        if corridor:
            if rng.random() < 0.5:  # corridors stay mostly bare
                a += rng.uniform(1.0, 3.0)
                continue
            w, d, h = rng.uniform(0.5, 1.0), 0.35, rng.uniform(0.7, 1.1)
        elif name in ("desk", "bench", "counter"):
            w = rng.uniform(1.2, 1.8) if name != "counter" else rng.uniform(1.5, 2.6)
            d, h = rng.uniform(0.6, 0.8), 0.75
        elif name == "bookcase":
            w, d, h = rng.uniform(0.7, 1.1), rng.uniform(0.3, 0.4), rng.uniform(1.6, 2.1)
        elif name == "cabinet":
            w, d, h = rng.uniform(0.4, 0.5), 0.6, rng.uniform(0.7, 1.35)
        elif name == "cupboard":
            w, d, h = rng.uniform(0.8, 1.4), 0.45, rng.uniform(0.8, 1.0)
        else:  # cartons
            w, d, h = rng.uniform(0.5, 1.0), 0.55, 0.9
        if a + w > side.length - 0.02:
            break
        centre = a + w / 2
        tall = h > 0.88
        blocked = any(centre + w / 2 > d0 - 0.45 and centre - w / 2 < d1 + 0.45
                      for d0, d1 in side.doors)
        blocked |= tall and any(o0 < centre + w / 2 and o1 > centre - w / 2 and z0 < h
                                for o0, o1, z0, _ in side.occupied)
        fr = side.frame.at(centre, 0.02)
        foot = _footprint(fr, w, d + (0.6 if name in ("desk", "bench") else 0.0))
        probe = _footprint(fr.at(0, 0.06), w, d - 0.06 + (0.6 if name in ("desk", "bench") else 0))
        if blocked or not placer.fits(probe):
            a += rng.uniform(0.1, 0.3)
            continue
        placer.take(foot)
        bld.footprints.append(_footprint(fr, w, d))
        top = h
        if corridor:
            if name == "cartons":
                _carton(bld, fr.at(0, d / 2), rng, size=(w, d, h * 0.6))
                top = h * 0.6
            elif name == "bench_seat":
                bld.box(fr, -w / 2, w / 2, 0, d, 0.42, 0.46)
                bld.box(fr, -w / 2 + 0.02, -w / 2 + 0.06, 0, d, 0, 0.42, edges="vertical")
                bld.box(fr, w / 2 - 0.06, w / 2 - 0.02, 0, d, 0, 0.42, edges="vertical")
                top = 0.46
            else:
                _cabinet(bld, fr, rng, w, d, h, int(rng.integers(0, 3)))
        elif name in ("desk", "bench"):
            top = _desk(bld, fr, rng, w, d, monitor=name == "desk")
            if name == "desk" and rng.random() < 0.85:  # a chair in front, facing the desk
                chair = fr.at(rng.uniform(-w / 4, w / 4), d - 0.1).rotated(rng.uniform(-0.4, 0.4))
                _chair(bld, chair)
                bld.footprints.append(chair.pts(np.array([-0.25, 0.25, 0.25, -0.25]),
                                                np.array([-0.02, -0.02, 0.48, 0.48]),
                                                np.zeros(4))[:, :2])
            if name == "bench":
                for _ in range(int(rng.integers(1, 3))):  # equipment on the bench
                    ew = rng.uniform(0.2, 0.45)
                    ea = rng.uniform(-w / 2 + ew / 2 + 0.02, w / 2 - ew / 2 - 0.02)
                    _carton(bld, fr.at(ea, d / 2), rng, z0=top,
                            size=(ew, rng.uniform(0.2, 0.4), rng.uniform(0.15, 0.4)))
        elif name == "bookcase":
            _bookcase(bld, fr, rng, w, d, h)
        elif name == "cabinet":
            _cabinet(bld, fr, rng, w, d, h, int(rng.integers(2, 5)))
        elif name == "cupboard":
            _cabinet(bld, fr, rng, w, d, h, 0)
            if rng.random() < 0.5:
                _carton(bld, fr.at(rng.uniform(-w / 4, w / 4), d / 2), rng, z0=h,
                        size=(rng.uniform(0.25, 0.4), rng.uniform(0.2, 0.35), rng.uniform(0.1, 0.3)))
        elif name == "counter":
            _counter(bld, fr, rng, w, d)
            top = 2.15
            _wall_cabinet(bld, fr.at(0, -0.02), w)
        else:  # a stack of cartons
            for k in range(int(rng.integers(1, 3))):
                # centred off the wall so that the turned carton stays clear of it
                _carton(bld, fr.at(rng.uniform(-0.05, 0.05), 0.3).rotated(rng.uniform(-0.2, 0.2)),
                        rng, z0=0.45 * k, size=(min(w, 0.55), 0.42, 0.45))
            top = 0.9
        side.occupied.append((centre - w / 2 - 0.05, centre + w / 2 + 0.05, 0.0, top + 0.05))
        a += w + rng.uniform(0.03, 0.4)


def _scatter_cartons(bld: _Builder, placer: _Placer, room: Room, rng: np.random.Generator,
                     count: int) -> None:
    """Loose cartons at random yaw near the walls (cardboard boxes, sometimes stacked)."""
    for _ in range(count * 6):
        if count <= 0:
            break
        x = rng.uniform(room.x_min_m + 0.3, room.x_max_m - 0.3)
        y = rng.uniform(room.y_min_m + 0.3, room.y_max_m - 0.3)
        edge = min(x - room.x_min_m, room.x_max_m - x, y - room.y_min_m, room.y_max_m - y)
        if edge > FURNITURE_BAND_M - 0.3:
            continue
        fr = _frame_yaw(np.array([x, y]), rng.uniform(0, math.pi))
        size = rng.uniform([0.3, 0.25, 0.2], [0.6, 0.5, 0.5])
        foot = fr.pts(np.array([-1, 1, 1, -1]) * size[0] / 2, np.array([-1, -1, 1, 1]) * size[1] / 2,
                      np.zeros(4))[:, :2]
        if not placer.fits(foot, margin=0.08):
            continue
        placer.take(foot)
        bld.footprints.append(foot)
        _carton(bld, fr, rng, size=tuple(size))
        if rng.random() < 0.35:
            top = rng.uniform([0.2, 0.2, 0.15], [size[0], size[1], 0.4])
            _carton(bld, fr.rotated(rng.uniform(-0.4, 0.4)), rng, z0=size[2], size=tuple(top))
        count -= 1


# --------------------------------------------------------------------------------------------
# wall items, floors and ceilings


def _free_spot(side: _Side, rng: np.random.Generator, w: float, z0: float, z1: float,
               tries: int = 12) -> float | None:
    """A position along the side where [a - w/2, a + w/2] x [z0, z1] is free, or None."""
    if side.length < w + 0.3:
        return None
    for _ in range(tries):
        a = rng.uniform(0.15 + w / 2, side.length - 0.15 - w / 2)
        if all(a + w / 2 + 0.1 <= o0 or a - w / 2 - 0.1 >= o1 or z1 + 0.05 <= oz0 or z0 - 0.05 >= oz1
               for o0, o1, oz0, oz1 in side.occupied):
            side.occupied.append((a - w / 2, a + w / 2, z0, z1))
            return float(a)
    return None


def _wall_items(bld: _Builder, sides: list[_Side], rng: np.random.Generator, corridor: bool) -> None:
    # windows on outer walls (mullions and a transom), a radiator below each
    for side in sides:
        if not side.outer:
            continue
        for _ in range(int(rng.integers(1, 3)) if side.length > 3.0 else 1):
            w = rng.uniform(1.0, 1.8)
            a = _free_spot(side, rng, w, 0.9, 2.15)
            if a is None:
                continue
            fr, b = side.frame, 0.004
            z0, z1, f = 0.92, 2.12, 0.06
            bld.rect(fr, a - w / 2, a + w / 2, z0, z1, b)
            bld.rect(fr, a - w / 2 + f, a + w / 2 - f, z0 + f, z1 - f, b)
            bld.box(fr, a - w / 2 - 0.05, a + w / 2 + 0.05, 0.0, 0.12, z0 - 0.03, z0, faces=False)
            nm = int(rng.integers(1, 4))
            for x in np.linspace(a - w / 2 + f, a + w / 2 - f, nm + 2)[1:-1]:
                bld.seg(fr, (x - 0.02, b, z0 + f), (x - 0.02, b, z1 - f), WALL_ITEM)
                bld.seg(fr, (x + 0.02, b, z0 + f), (x + 0.02, b, z1 - f), WALL_ITEM)
            zt = z1 - f - rng.uniform(0.3, 0.4)
            bld.seg(fr, (a - w / 2 + f, b, zt), (a + w / 2 - f, b, zt), WALL_ITEM)
            if not any(o0 < a + w / 2 and o1 > a - w / 2 and oz0 < 0.75 for o0, o1, oz0, _
                       in side.occupied[:-1]):
                rw = w - 0.2
                bld.box(side.frame, a - rw / 2, a + rw / 2, 0.04, 0.12, 0.15, 0.7, label=WALL_ITEM)
                for x in np.arange(a - rw / 2 + 0.08, a + rw / 2 - 0.04, 0.08):
                    bld.seg(fr, (x, 0.121, 0.17), (x, 0.121, 0.68), WALL_ITEM)
    # posters, boards, clocks, switches: on any side
    n_items = int(rng.integers(6, 10)) if not corridor else int(rng.integers(10, 16))
    for _ in range(n_items):
        _wall_item(bld, sides, rng)


def _wall_item(bld: _Builder, sides: list[_Side], rng: np.random.Generator) -> None:
    """One poster, board, clock or switch on a side drawn by length, where it fits."""
    lengths = np.array([sd.length for sd in sides])
    side = sides[int(rng.choice(len(sides), p=lengths / lengths.sum()))]
    fr, b = side.frame, 0.005
    kind = rng.choice(["poster", "poster", "whiteboard", "noticeboard", "clock", "switch"])
    if kind == "poster":
        w, hgt = rng.uniform(0.4, 0.9), rng.uniform(0.5, 1.0)
        zc = rng.uniform(1.35, 1.75)
        a = _free_spot(side, rng, w, zc - hgt / 2, zc + hgt / 2)
        if a is None:
            return
        z0, z1 = zc - hgt / 2, zc + hgt / 2
        bld.rect(fr, a - w / 2, a + w / 2, z0, z1, b)
        m = rng.uniform(0.03, 0.07)
        bld.rect(fr, a - w / 2 + m, a + w / 2 - m, z0 + m + 0.3 * hgt, z1 - m, b)
        for z in np.sort(rng.uniform(z0 + m, z0 + 0.28 * hgt, int(rng.integers(1, 4)))):
            ln = rng.uniform(0.3, 1.0) * (w - 2 * m)
            bld.seg(fr, (a - w / 2 + m, b, z), (a - w / 2 + m + ln, b, z), WALL_ITEM)
        if rng.random() < 0.5:  # a diagonal in the picture
            bld.seg(fr, (a - w / 2 + m, b, z0 + m + 0.3 * hgt), (a + w / 2 - m, b, z1 - m),
                    WALL_ITEM)
    elif kind in ("whiteboard", "noticeboard"):
        w, hgt = rng.uniform(1.0, 2.0), rng.uniform(0.8, 1.2)
        z0 = rng.uniform(0.9, 1.0)
        a = _free_spot(side, rng, w, z0, z0 + hgt)
        if a is None:
            return
        bld.rect(fr, a - w / 2, a + w / 2, z0, z0 + hgt, 0.02)
        bld.rect(fr, a - w / 2 + 0.03, a + w / 2 - 0.03, z0 + 0.03, z0 + hgt - 0.03, 0.01)
        if kind == "whiteboard":
            bld.box(fr, a - w / 2 + 0.1, a + w / 2 - 0.1, 0.02, 0.07, z0 - 0.03, z0,
                    label=WALL_ITEM, faces=False)
        else:
            for _ in range(int(rng.integers(3, 7))):
                pw, ph = rng.uniform(0.15, 0.3), rng.uniform(0.2, 0.3)
                pa = rng.uniform(a - w / 2 + 0.05 + pw / 2, a + w / 2 - 0.05 - pw / 2)
                pz = rng.uniform(z0 + 0.05, z0 + hgt - 0.05 - ph)
                bld.rect(fr, pa - pw / 2, pa + pw / 2, pz, pz + ph, 0.012)
    elif kind == "clock":
        r = rng.uniform(0.15, 0.2)
        zc = rng.uniform(1.9, 2.1)
        a = _free_spot(side, rng, 2 * r, zc - r, zc + r)
        if a is None:
            return
        ang = np.linspace(0, 2 * np.pi, 11)
        pts = fr.pts(a + r * np.cos(ang), np.full(11, b), zc + r * np.sin(ang))
        bld.lines(np.stack([pts[:-1], pts[1:]], axis=1), WALL_ITEM)
        hand = rng.uniform(0, 2 * np.pi, 2)
        for k, ln in enumerate((0.5 * r, 0.8 * r)):
            bld.seg(fr, (a, b, zc), (a + ln * np.cos(hand[k]), b, zc + ln * np.sin(hand[k])),
                    WALL_ITEM)
    else:
        if not side.doors:
            return
        d0, d1 = side.doors[int(rng.integers(len(side.doors)))]
        a = d1 + 0.25 if d1 + 0.4 < side.length else d0 - 0.25
        bld.rect(fr, a - 0.04, a + 0.04, 1.05, 1.17, b)
        bld.rect(fr, a - 0.02, a + 0.02, 1.08, 1.14, b)


def _floor_ceiling(bld: _Builder, room: Room, rng: np.random.Generator) -> None:
    x0, y0, x1, y1 = room.x_min_m, room.y_min_m, room.x_max_m, room.y_max_m
    fr = _Frame(np.zeros(2), np.array([1.0, 0.0]), np.array([0.0, 1.0]))
    # step: floor tiles (a grid of panel edges with a random phase)
    tile = rng.choice([0.5, 0.6]) if room.kind != "corridor" else 0.5
    for lo, hi, other0, other1, along_x in ((x0, x1, y0, y1, False), (y0, y1, x0, x1, True)):
        for c in np.arange(lo + rng.uniform(0.1, tile), hi - 0.05, tile):
            if along_x:
                bld.seg(fr, (other0, c, 0.0), (other1, c, 0.0), FLOOR)
            else:
                bld.seg(fr, (c, other0, 0.0), (c, other1, 0.0), FLOOR)
    if room.kind in ("office", "library") and rng.random() < 0.7:  # a rug
        cx, cy = room.centre_m + rng.uniform(-0.3, 0.3, 2)
        rw, rh = rng.uniform(1.2, 2.0, 2)
        bld.hrect(fr, cx - rw / 2, cx + rw / 2, cy - rh / 2, cy + rh / 2, 0.004, FLOOR)
        bld.hrect(fr, cx - rw / 2 + 0.08, cx + rw / 2 - 0.08, cy - rh / 2 + 0.08,
                  cy + rh / 2 - 0.08, 0.004, FLOOR)
    # step: ceiling panels 0.6 x 0.6 (corridor 0.6 x 1.2) with light fittings
    h = HEIGHT_M
    px, py = (0.6, 0.6) if room.kind != "corridor" else (1.2, 0.6)
    gx = np.arange(x0 + rng.uniform(0.05, px), x1 - 0.05, px)
    gy = np.arange(y0 + rng.uniform(0.05, py), y1 - 0.05, py)
    for c in gx:
        bld.seg(fr, (c, y0, h), (c, y1, h), CEILING)
    for c in gy:
        bld.seg(fr, (x0, c, h), (x1, c, h), CEILING)
    cells = [(i, j) for i in range(len(gx) - 1) for j in range(len(gy) - 1)]
    n_lights = max(2, int(round(len(cells) * rng.uniform(0.12, 0.18))))
    for k in rng.choice(len(cells), size=min(n_lights, len(cells)), replace=False):
        i, j = cells[int(k)]
        a0, a1, b0, b1 = gx[i] + 0.03, gx[i + 1] - 0.03, gy[j] + 0.03, gy[j + 1] - 0.03
        bld.hrect(fr, a0, a1, b0, b1, h - 0.002, CEILING)
        bld.hrect(fr, a0 + 0.06, a1 - 0.06, b0 + 0.06, b1 - 0.06, h - 0.004, CEILING)
        if rng.random() < 0.5:
            for y in np.linspace(b0 + 0.06, b1 - 0.06, 4)[1:-1]:
                bld.seg(fr, (a0 + 0.06, y, h - 0.004), (a1 - 0.06, y, h - 0.004), CEILING)


# --------------------------------------------------------------------------------------------
# the occupancy grid


def _occupancy(footprints: list[np.ndarray], res: float) -> tuple[np.ndarray, np.ndarray]:
    """Rasterise the blocking footprints; a cell is blocked when the polygon touches it."""
    h, w = int(round(DEPTH_M / res)), int(round(WIDTH_M / res))
    grid = np.zeros((h, w), np.uint8)
    for poly in footprints:
        c = poly.mean(0)
        grown = poly + 0.5 * res * np.sign(np.round(poly - c, 9))  # touch = overlap the cell
        pix = np.round((grown / res - 0.5) * 16.0).astype(np.int32)  # cell centres at j + 0.5
        cv2.fillConvexPoly(grid, pix, 1, cv2.LINE_8, 4)
    grid[0, :] = grid[-1, :] = 1
    grid[:, 0] = grid[:, -1] = 1
    occupancy = grid.astype(bool)
    dist = cv2.distanceTransform((~occupancy).astype(np.uint8), cv2.DIST_L2, 5)
    clearance = np.maximum(dist * res - 0.5 * res, 0.0).astype(np.float32)
    clearance[occupancy] = 0.0
    return occupancy, clearance


def generate_world(seed: int = 0) -> World:
    """A seeded wire-frame world: identical arrays for one seed (DESIGN §3)."""
    rng = np.random.default_rng(seed)
    bld = _Builder()
    # step 1: corridor, rooms, walls with doorways
    rooms, walls, doors, sides_all = _layout(rng)
    _build_walls(bld, walls, sides_all)
    # step 2: furniture against the walls, keeping room centres and doorways free
    placer = _Placer(GRID_RESOLUTION_M)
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
            _place_along(bld, placer, sides[int(i)], rng, room.kind, corridor)
        if not corridor:
            _scatter_cartons(bld, placer, room, rng, int(rng.integers(3, 8)))
    # step 3: wall items, floor and ceiling panels
    for room, sides in zip(rooms, sides_all, strict=True):
        _wall_items(bld, sides, rng, room.kind == "corridor")
        _floor_ceiling(bld, room, rng)
    # step 4: top up with wall items until the world holds enough edges
    rooms_only = [k for k, r in enumerate(rooms) if r.kind != "corridor"]
    for _ in range(400):
        if sum(len(s) for s in bld.segments) >= MIN_SEGMENTS:
            break
        _wall_item(bld, sides_all[int(rng.choice(rooms_only))], rng)
    # step 5: free space at robot height
    occupancy, clearance = _occupancy(bld.footprints, GRID_RESOLUTION_M)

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
