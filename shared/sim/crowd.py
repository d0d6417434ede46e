"""People walking and the other robots of the fleet, as moving obstacles (DESIGN §7).

Profile `crowded` adds them to every scene; maps are still taught in the empty world, so
they are clutter the recognition must reject. Each is a closed wire-frame box with opaque
faces, so it hides the world behind it as well as adding its own edges:

- a person: 0.3 m deep (along the walk) x 0.5 m wide x 1.7 m tall, with a few inner edges
  (waist and shoulder rings, a leg split front and back);
- a robot: 0.5 x 0.5 x 0.6 m with a bumper ring, at its true pose.

People walk 0.5-1.2 m/s (a speed drawn for each walk) along random paths through free space:
shortest paths over a roadmap of free points of the world's occupancy grid (doorways and room
centres included, so it spans the rooms), whose every link keeps `PERSON_CLEARANCE_M` from
walls and furniture. A crowd is a pure function of time: `Crowd(world, seed).people_at(t)` is
the same wherever and whenever it is asked (a lockstep run stays reproducible, and two robots'
sensors see the same people at the same simulated time).
"""

from __future__ import annotations

import bisect
import heapq
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from shared.method.geometry import Pose2D
from shared.sim.world import FURNITURE, World
from shared.sim.world.faces import supporting_faces

PERSON_SIZE_M = (0.3, 0.5, 1.7)  #: depth (along the walk), width, height [m]
ROBOT_SIZE_M = (0.5, 0.5, 0.6)  #: length, width, height [m]
PERSON_SPEED_MPS = (0.5, 1.2)  #: walking speeds, drawn uniformly for each walk [m/s]
#: a person's box reaches 0.29 m from its centre (half diagonal); its path keeps this much
#: from anything blocked
PERSON_CLEARANCE_M = 0.35
N_PEOPLE = 6  #: people in profile `crowded`

_BOX_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
              (0, 4), (1, 5), (2, 6), (3, 7))
# faces as vertex loops, counter-clockwise seen from outside
_BOX_FACES = ((0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7))


@dataclass(frozen=True, eq=False)
class Solid:
    """Segments and opaque faces of moving obstacles (world frame), with `segment_faces`
    indexing `faces` (padded with -1) as `World.segment_faces` does."""

    segments: np.ndarray  # (N, 2, 3)
    faces: np.ndarray  # (M, 4, 3)
    normals: np.ndarray  # (M, 3)
    segment_faces: np.ndarray  # (N, K) int32

    @staticmethod
    def empty() -> Solid:
        return Solid(np.zeros((0, 2, 3)), np.zeros((0, 4, 3)), np.zeros((0, 3)),
                     np.full((0, 1), -1, np.int32))

    def __len__(self) -> int:
        return len(self.segments)


def box(length_m: float, width_m: float, height_m: float, rings_m: Sequence[float] = (),
        leg_split_m: float | None = None) -> Solid:
    """A box standing on the floor, centred on the origin, its length along +x (people,
    robots; an obstacle a test puts in the way)."""
    hx, hy = length_m / 2, width_m / 2
    corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    verts = np.array([[x, y, z] for z in (0.0, height_m) for x, y in corners])
    segs = [verts[list(e)] for e in _BOX_EDGES]
    for z in rings_m:  # horizontal rings on the four sides
        ring = np.column_stack([corners, np.full(4, z)])
        segs += [ring[[k, (k + 1) % 4]] for k in range(4)]
    if leg_split_m is not None:  # a vertical line up the middle of the front and back
        for x in (hx, -hx):
            segs.append(np.array([[x, 0.0, 0.0], [x, 0.0, leg_split_m]]))
    faces = np.stack([verts[list(f)] for f in _BOX_FACES])
    normals = np.cross(faces[:, 1] - faces[:, 0], faces[:, 2] - faces[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    segments = np.stack(segs)
    return Solid(segments, faces, normals, supporting_faces(segments, faces, normals))


PERSON = box(*PERSON_SIZE_M, rings_m=(0.85, 1.45), leg_split_m=0.85)
ROBOT = box(*ROBOT_SIZE_M, rings_m=(0.15,), leg_split_m=None)


def place(template: Solid, poses: Sequence[Pose2D]) -> Solid:
    """Copies of `template` at each floor pose (x, y, heading), in one Solid."""
    if not poses:
        return Solid.empty()
    segs, faces, normals, sf = [], [], [], []
    for k, p in enumerate(poses):
        c, s = math.cos(p.theta_rad), math.sin(p.theta_rad)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        shift = np.array([p.x_m, p.y_m, 0.0])
        segs.append(template.segments @ rot.T + shift)
        faces.append(template.faces @ rot.T + shift)
        normals.append(template.normals @ rot.T)
        sf.append(np.where(template.segment_faces >= 0,
                           template.segment_faces + k * len(template.faces), -1))
    return Solid(np.concatenate(segs), np.concatenate(faces), np.concatenate(normals),
                 np.concatenate(sf).astype(np.int32))


def bumps_into(obstacles: Sequence[Pose2D], size_m: tuple[float, float] = ROBOT_SIZE_M[:2],
               robot_radius_m: float = 0.25) -> Callable[[Pose2D], bool]:
    """For a base (`HolonomicBase.blocked`): whether a robot of `robot_radius_m` at a pose
    touches one of the boxes of footprint `size_m` (length, width) standing at `obstacles`."""
    half = np.array(size_m, np.float64) / 2.0

    def hit(pose: Pose2D) -> bool:
        for o in obstacles:
            c, s = math.cos(o.theta_rad), math.sin(o.theta_rad)
            dx, dy = pose.x_m - o.x_m, pose.y_m - o.y_m
            local = np.abs([c * dx + s * dy, -s * dx + c * dy])  # in the box's frame
            if np.hypot(*np.maximum(local - half, 0.0)) < robot_radius_m:
                return True
        return False

    return hit


def merge(*solids: Solid) -> Solid:
    """One Solid of several (face indices shifted, padding widened)."""
    solids = tuple(s for s in solids if len(s.faces))
    if not solids:
        return Solid.empty()
    width = max(s.segment_faces.shape[1] for s in solids)
    sf, offset = [], 0
    for s in solids:
        pad = np.full((len(s.segments), width), -1, np.int32)
        pad[:, :s.segment_faces.shape[1]] = np.where(s.segment_faces >= 0,
                                                      s.segment_faces + offset, -1)
        sf.append(pad)
        offset += len(s.faces)
    return Solid(np.concatenate([s.segments for s in solids]),
                 np.concatenate([s.faces for s in solids]),
                 np.concatenate([s.normals for s in solids]), np.concatenate(sf))


def with_obstacles(world: World, solid: Solid) -> World:
    """`world` with the obstacles' segments and faces added (what the camera sees now).

    The obstacles' own segments lie on their own faces; the world's segments never lie on
    an obstacle's face, so each keeps its supporting faces and the obstacles hide them."""
    if len(solid.faces) == 0:
        return world
    n_faces = len(world.faces)
    width = max(world.segment_faces.shape[1], solid.segment_faces.shape[1])
    sf = np.full((len(world.segments) + len(solid.segments), width), -1, np.int32)
    sf[:len(world.segments), :world.segment_faces.shape[1]] = world.segment_faces
    sf[len(world.segments):, :solid.segment_faces.shape[1]] = np.where(
        solid.segment_faces >= 0, solid.segment_faces + n_faces, -1)
    return replace(
        world,
        segments=np.concatenate([world.segments, solid.segments]),
        segment_labels=np.concatenate([world.segment_labels,
                                       np.full(len(solid.segments), FURNITURE, np.int8)]),
        faces=np.concatenate([world.faces, solid.faces]),
        face_normals=np.concatenate([world.face_normals, solid.normals]),
        segment_faces=sf,
    )


# --------------------------------------------------------------------------------------------
# where people walk


class Roadmap:
    """Free points of the world linked where a person can walk straight between them."""

    def __init__(self, world: World, seed: int, *, samples: int = 160, link_m: float = 4.0,
                 clearance_m: float = PERSON_CLEARANCE_M) -> None:
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 31])
        lo = world.grid_origin_m[:2]
        hi = lo + np.array(world.occupancy.shape[::-1]) * world.grid_resolution_m
        points = [room.centre_m for room in world.rooms]
        for door in world.doors:  # doorways are the narrow passages: seed them explicitly
            points += [door.centre_m, *door.approach_points_m(0.6)]
        for _ in range(samples * 20):
            if len(points) >= samples + len(world.rooms) + 3 * len(world.doors):
                break
            p = rng.uniform(lo, hi)
            if world.is_free(p, clearance_m):
                points.append(p)
        pts = np.array([p for p in points if world.is_free(p, clearance_m)], dtype=np.float64)
        self.points_m = pts
        self.links: list[list[tuple[int, float]]] = [[] for _ in range(len(pts))]
        for i in range(len(pts)):
            for j in range(i + 1, len(pts)):
                d = float(np.hypot(*(pts[j] - pts[i])))
                if d <= link_m and world.line_of_sight(pts[i], pts[j], clearance_m):
                    self.links[i].append((j, d))
                    self.links[j].append((i, d))
        # keep the largest connected component: a person can reach every point of it
        comp = np.full(len(pts), -1)
        for start in range(len(pts)):
            if comp[start] >= 0:
                continue
            stack, comp[start] = [start], start
            while stack:
                u = stack.pop()
                for v, _ in self.links[u]:
                    if comp[v] < 0:
                        comp[v] = start
                        stack.append(v)
        labels, counts = np.unique(comp, return_counts=True)
        self.reachable = np.flatnonzero(comp == labels[np.argmax(counts)]) if len(pts) else comp

    def path(self, a: int, b: int) -> list[int]:
        """Dijkstra's shortest path from point a to point b (both reachable)."""
        dist = {a: 0.0}
        prev: dict[int, int] = {}
        heap = [(0.0, a)]
        while heap:
            d, u = heapq.heappop(heap)
            if u == b:
                break
            if d > dist[u]:
                continue
            for v, w in self.links[u]:
                nd = d + w
                if nd < dist.get(v, math.inf):
                    dist[v], prev[v] = nd, u
                    heapq.heappush(heap, (nd, v))
        out = [b]
        while out[-1] != a:
            out.append(prev[out[-1]])
        return out[::-1]


class _Walker:
    """One person's itinerary: straight legs (t0, t1, p0, p1), extended as time asks."""

    def __init__(self, roadmap: Roadmap, rng: np.random.Generator) -> None:
        self._map = roadmap
        self._rng = rng
        self._at = int(rng.choice(roadmap.reachable))
        self._t = 0.0
        self._starts: list[float] = []
        self._legs: list[tuple[float, float, np.ndarray, np.ndarray, float]] = []
        self.speeds: list[float] = []

    def _walk_on(self) -> None:
        target = self._at
        while target == self._at:
            target = int(self._rng.choice(self._map.reachable))
        speed = float(self._rng.uniform(*PERSON_SPEED_MPS))
        self.speeds.append(speed)
        nodes = self._map.path(self._at, target)
        pts = self._map.points_m
        for u, v in zip(nodes, nodes[1:], strict=False):
            d = float(np.hypot(*(pts[v] - pts[u])))
            t1 = self._t + d / speed
            self._starts.append(self._t)
            self._legs.append((self._t, t1, pts[u], pts[v], speed))
            self._t = t1
        self._at = target

    def pose_at(self, t_s: float) -> Pose2D:
        while self._t <= t_s:
            self._walk_on()
        k = max(bisect.bisect_right(self._starts, t_s) - 1, 0)
        t0, t1, p0, p1, _ = self._legs[k]
        f = (t_s - t0) / (t1 - t0) if t1 > t0 else 0.0
        p = p0 + min(max(f, 0.0), 1.0) * (p1 - p0)
        return Pose2D(float(p[0]), float(p[1]), math.atan2(p1[1] - p0[1], p1[0] - p0[0]))

    def speed_at(self, t_s: float) -> float:
        self.pose_at(t_s)
        return self._legs[max(bisect.bisect_right(self._starts, t_s) - 1, 0)][4]


class Crowd:
    """`n_people` walking through `world`, a pure function of simulated time."""

    def __init__(self, world: World, seed: int = 0, n_people: int = N_PEOPLE) -> None:
        self.world = world
        self.roadmap = Roadmap(world, seed)
        self._walkers = [_Walker(self.roadmap, np.random.default_rng([int(seed) & 0xFFFFFFFF,
                                                                      32, k]))
                         for k in range(n_people)] if len(self.roadmap.reachable) > 1 else []

    def __len__(self) -> int:
        return len(self._walkers)

    def people_at(self, t_s: float) -> list[Pose2D]:
        """Each person's floor pose at simulated time `t_s` (heading = walking direction)."""
        return [w.pose_at(max(t_s, 0.0)) for w in self._walkers]

    def speeds_at(self, t_s: float) -> list[float]:
        return [w.speed_at(max(t_s, 0.0)) for w in self._walkers]

    def solid_at(self, t_s: float, robots: Sequence[Pose2D] = ()) -> Solid:
        """The people at `t_s` and robot boxes at `robots` (the *other* robots' true poses)."""
        return merge(place(PERSON, self.people_at(t_s)), place(ROBOT, list(robots)))
