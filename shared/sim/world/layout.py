"""The layout: an east-west corridor, rooms south and north of it, walls with doorways.

Rooms (`Room`) are the free interiors between the walls' inner faces; `rooms[0]` is the
corridor. Every room has a doorway (`Door`) into the corridor and sometimes one into its
neighbour. Walls are 0.1 m solids: both faces carry the junction, corner, jamb, head and
architrave edges (:func:`build_walls`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.sim.world.builder import (
    DEPTH_M,
    DOOR_HEIGHT_M,
    HEIGHT_M,
    WALL,
    WALL_ITEM,
    WALL_M,
    WIDTH_M,
    Builder,
    Frame,
)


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



@dataclass
class Wall:
    """A straight wall solid: along `axis` ('x' or 'y') over [s0, s1], across over [c0, c1]."""

    axis: str
    c0: float
    c1: float
    s0: float
    s1: float
    doors: list[tuple[float, float]]
    sides: tuple[bool, bool]  # faces at c0 / c1 exist (outer walls have no outside face)


@dataclass
class Side:
    """One side of a room's interior: a wall face seen from inside the room."""

    frame: Frame  # origin at the side's start corner (floor), u along it, n into the room
    length: float
    doors: list[tuple[float, float]]  # doorway intervals along u
    outer: bool  # on an outer wall (windows go here)
    occupied: list[tuple[float, float, float, float]]  # (a0, a1, z0, z1) taken on the face


def _room_sides(room: Room, outer: tuple[bool, bool, bool, bool]) -> list[Side]:
    """South, east, north, west sides, each running counter-clockwise seen from above."""
    x0, y0, x1, y1 = room.x_min_m, room.y_min_m, room.x_max_m, room.y_max_m
    specs = [((x0, y0), (1, 0), (0, 1), x1 - x0), ((x1, y0), (0, 1), (-1, 0), y1 - y0),
             ((x1, y1), (-1, 0), (0, -1), x1 - x0), ((x0, y1), (0, -1), (1, 0), y1 - y0)]
    return [Side(Frame(np.array(o, float), np.array(u, float), np.array(n, float)), length,
                  [], outer[k], []) for k, (o, u, n, length) in enumerate(specs)]


def _cuts(rng: np.random.Generator, length: float, k: int, min_w: float) -> np.ndarray:
    """k+1 boundaries splitting [0, length] into k widths of at least min_w."""
    while True:
        w = rng.uniform(0.6, 1.4, size=k)
        w = w / w.sum() * length
        if w.min() >= min_w:
            return np.concatenate([[0.0], np.cumsum(w)])


ROOM_KINDS = ("office", "library", "lab", "store", "kitchen")


def plan_layout(rng: np.random.Generator) -> tuple[list[Room], list[Wall], list[Door],
                                                 list[list[Side]]]:
    t = WALL_M
    yc = rng.uniform(6.6, 8.4)
    wc = rng.uniform(1.9, 2.3)
    ys, yn = yc - wc / 2, yc + wc / 2  # corridor faces
    rooms = [Room(t, ys, WIDTH_M - t, yn, "corridor")]
    walls = [
        Wall("x", 0.0, t, 0.0, WIDTH_M, [], (False, True)),
        Wall("x", DEPTH_M - t, DEPTH_M, 0.0, WIDTH_M, [], (True, False)),
        Wall("y", 0.0, t, t, DEPTH_M - t, [], (False, True)),
        Wall("y", WIDTH_M - t, WIDTH_M, t, DEPTH_M - t, [], (True, False)),
    ]
    corridor_s = Wall("x", ys - t, ys, t, WIDTH_M - t, [], (True, True))
    corridor_n = Wall("x", yn, yn + t, t, WIDTH_M - t, [], (True, True))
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
            part = Wall("y", cuts[i] - t / 2, cuts[i] + t / 2, ya, yb, [], (True, True))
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


def build_walls(bld: Builder, walls: list[Wall], sides_all: list[list[Side]]) -> None:
    h, hd = HEIGHT_M, DOOR_HEIGHT_M
    for wall in walls:
        # the solid: faces, footprint pieces, across-thickness edges at doorways
        if wall.axis == "x":
            fr = Frame(np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0]))
        else:
            fr = Frame(np.array([0.0, 0.0]), np.array([0.0, 1.0]), np.array([1.0, 0.0]))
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
