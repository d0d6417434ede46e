"""Robots are solid: two robots' footprints that overlap are a collision (DESIGN §12).

A robot's footprint is a disc of `FOOTPRINT_RADIUS_M` about its true position: the circle
that covers its 0.5 x 0.5 m body (`crowd.ROBOT_SIZE_M`, half diagonal 0.354 m) at any
heading, since a holonomic robot turns on the spot. Two robots collide when their centres
are closer than the sum of their radii. The disc is conservative (two bodies face to face
may be up to 0.2 m closer without touching): a collision counted here is one the fleet
should never come near.

`contacts` is a pure function over the robots' true poses at one instant; `CollisionLog`
turns a stream of such instants into collisions, one per pair per contact (a pair that stays
in contact is one collision, a pair that parts and meets again is two).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass

from shared.method.geometry import Pose2D

#: a robot's footprint: the disc covering its 0.5 x 0.5 m body at any heading [m]
FOOTPRINT_RADIUS_M = 0.36


@dataclass(frozen=True)
class Collision:
    """Robots `robot_a` < `robot_b` (ids) touched at `time_s` (simulated), at the midpoint
    (`x_m`, `y_m`) of their centres, which were `distance_m` apart."""

    robot_a: str
    robot_b: str
    time_s: float
    x_m: float
    y_m: float
    distance_m: float


def contacts(
    poses: Mapping[str, Pose2D], time_s: float, radius_m: float = FOOTPRINT_RADIUS_M
) -> list[Collision]:
    """Every pair of robots in `poses` (id -> true pose) whose footprints overlap at
    `time_s`, ordered by ids."""
    found = []
    for a, b in itertools.combinations(sorted(poses), 2):
        pa, pb = poses[a], poses[b]
        d = math.hypot(pa.x_m - pb.x_m, pa.y_m - pb.y_m)
        if d < 2.0 * radius_m:
            found.append(Collision(a, b, time_s, (pa.x_m + pb.x_m) / 2,
                                   (pa.y_m + pb.y_m) / 2, d))
    return found


class CollisionLog:
    """Collisions over time: `observe` each instant's poses; a pair's contact is recorded
    once, when it begins."""

    def __init__(self, radius_m: float = FOOTPRINT_RADIUS_M) -> None:
        self.radius_m = radius_m
        self.collisions: list[Collision] = []
        self._touching: set[tuple[str, str]] = set()

    def observe(self, poses: Mapping[str, Pose2D], time_s: float) -> list[Collision]:
        """The collisions that begin at `time_s` (also appended to `collisions`)."""
        now = contacts(poses, time_s, self.radius_m)
        pairs = {(c.robot_a, c.robot_b) for c in now}
        new = [c for c in now if (c.robot_a, c.robot_b) not in self._touching]
        # only pairs both observed now can have parted: a robot missing from `poses` (its
        # base not heard from this instant) keeps its contacts open
        seen = set(poses)
        self._touching = {p for p in self._touching
                          if p in pairs or not (p[0] in seen and p[1] in seen)} | pairs
        self.collisions.extend(new)
        return new
