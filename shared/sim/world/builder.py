"""The world's dimensions and segment kinds, and the builder its generators share.

A `Frame` is a placement frame on the floor (origin, direction along, normal); the `Builder`
accumulates segments (labelled with their kind), opaque faces with outward normals and the
footprints that block the floor while the world is generated (DESIGN §3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
class Frame:
    """A placement frame on the floor: origin, unit direction `u` and unit normal `n` (2D)."""

    origin: np.ndarray  # (2,)
    u: np.ndarray  # (2,)
    n: np.ndarray  # (2,)

    def pts(self, a: np.ndarray, b: np.ndarray, z: np.ndarray) -> np.ndarray:
        a, b, z = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float), np.asarray(z, float))
        xy = self.origin + a[..., None] * self.u + b[..., None] * self.n
        return np.concatenate([xy, z[..., None]], axis=-1)

    def at(self, a: float, b: float = 0.0) -> Frame:
        return Frame(self.origin + a * self.u + b * self.n, self.u, self.n)

    def rotated(self, yaw_rad: float) -> Frame:
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        rot = np.array([[c, -s], [s, c]])
        return Frame(self.origin, rot @ self.u, rot @ self.n)


def frame_yaw(origin: np.ndarray, yaw_rad: float) -> Frame:
    u = np.array([math.cos(yaw_rad), math.sin(yaw_rad)])
    return Frame(np.asarray(origin, float), u, np.array([-u[1], u[0]]))


class Builder:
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

    def box(self, fr: Frame, a0: float, a1: float, b0: float, b1: float, z0: float, z1: float,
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

    def rect(self, fr: Frame, a0: float, a1: float, z0: float, z1: float, b: float,
             label: int = WALL_ITEM) -> None:
        """A rectangle in the vertical plane b = const of frame `fr`."""
        v = fr.pts(np.array([a0, a1, a1, a0]), np.full(4, b), np.array([z0, z0, z1, z1]))
        self.lines(v[[[0, 1], [1, 2], [2, 3], [3, 0]]], label)

    def hrect(self, fr: Frame, a0: float, a1: float, b0: float, b1: float, z: float,
              label: int) -> None:
        """A rectangle in the horizontal plane z = const of frame `fr`."""
        v = fr.pts(np.array([a0, a1, a1, a0]), np.array([b0, b0, b1, b1]), np.full(4, z))
        self.lines(v[[[0, 1], [1, 2], [2, 3], [3, 0]]], label)

    def seg(self, fr: Frame, p: tuple[float, float, float], q: tuple[float, float, float],
            label: int) -> None:
        """One segment between local points p = (a, b, z) and q."""
        self.lines(fr.pts(np.array([p[0], q[0]]), np.array([p[1], q[1]]),
                          np.array([p[2], q[2]])), label)
