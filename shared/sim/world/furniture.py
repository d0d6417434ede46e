"""Furniture against the walls, of a kind that depends on the room (DESIGN §3).

Desks with monitors and chairs, bookcases with shelf boards and books, filing cabinets,
cupboards, wall cabinets, benches and cardboard boxes, placed within `FURNITURE_BAND_M` of
a wall where the `Placer`'s floor mask is free (room centres, doorway zones and the
corridor's middle band are reserved), each box opaque and its footprint blocking.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from shared.sim.world.builder import (
    DEPTH_M,
    FURNITURE,
    FURNITURE_BAND_M,
    WIDTH_M,
    Builder,
    Frame,
    frame_yaw,
)
from shared.sim.world.layout import Room, Side


class Placer:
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


def _footprint(fr: Frame, w: float, d: float) -> np.ndarray:
    return fr.pts(np.array([-w / 2, w / 2, w / 2, -w / 2]), np.array([0, 0, d, d]),
                  np.zeros(4))[:, :2]


def _desk(bld: Builder, fr: Frame, rng: np.random.Generator, w: float, d: float,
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


def _chair(bld: Builder, fr: Frame) -> None:
    """A chair facing -n (towards its desk), its back at b = 0.42..0.46."""
    bld.box(fr, -0.22, 0.22, 0.0, 0.44, 0.42, 0.47)
    bld.box(fr, -0.21, 0.21, 0.42, 0.46, 0.52, 0.9)
    for a in (-0.2, 0.17):
        for b in (0.02, 0.39):
            bld.box(fr, a, a + 0.03, b, b + 0.03, 0.0, 0.42, edges="vertical", faces=False)


def _bookcase(bld: Builder, fr: Frame, rng: np.random.Generator, w: float, d: float,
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


def _cabinet(bld: Builder, fr: Frame, rng: np.random.Generator, w: float, d: float,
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


def _counter(bld: Builder, fr: Frame, rng: np.random.Generator, w: float, d: float) -> None:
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


def _wall_cabinet(bld: Builder, fr: Frame, w: float) -> None:
    z0, z1, d = 1.45, 2.15, 0.35
    bld.box(fr, -w / 2, w / 2, 0, d, z0, z1)
    n = max(1, int(round(w / 0.5)))
    a = np.linspace(-w / 2 + 0.01, w / 2 - 0.01, n + 1)
    for a0, a1 in zip(a[:-1], a[1:], strict=True):
        bld.rect(fr, a0 + 0.005, a1 - 0.005, z0 + 0.01, z1 - 0.01, d + 0.002, FURNITURE)


def _carton(bld: Builder, fr: Frame, rng: np.random.Generator, z0: float = 0.0,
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


def place_along(bld: Builder, placer: Placer, side: Side, rng: np.random.Generator,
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


def scatter_cartons(bld: Builder, placer: Placer, room: Room, rng: np.random.Generator,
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
        fr = frame_yaw(np.array([x, y]), rng.uniform(0, math.pi))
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
