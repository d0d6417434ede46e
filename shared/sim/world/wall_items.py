"""Wall items, floors and ceilings: the flat detail that gives a wall its edges.

Posters, windows with mullions (outer walls only), whiteboards, noticeboards, clocks,
radiators and switches on free stretches of the room sides; floor and ceiling panel edges and
ceiling light fittings. The world is topped up with wall items until it holds
`MIN_SEGMENTS` segments.
"""

from __future__ import annotations

import numpy as np

from shared.sim.world.builder import (
    CEILING,
    FLOOR,
    HEIGHT_M,
    WALL_ITEM,
    Builder,
    Frame,
)
from shared.sim.world.layout import Room, Side


def _free_spot(side: Side, rng: np.random.Generator, w: float, z0: float, z1: float,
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


def add_wall_items(bld: Builder, sides: list[Side], rng: np.random.Generator, corridor: bool) -> None:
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
        add_wall_item(bld, sides, rng)


def add_wall_item(bld: Builder, sides: list[Side], rng: np.random.Generator) -> None:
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


def add_floor_ceiling(bld: Builder, room: Room, rng: np.random.Generator) -> None:
    x0, y0, x1, y1 = room.x_min_m, room.y_min_m, room.x_max_m, room.y_max_m
    fr = Frame(np.zeros(2), np.array([1.0, 0.0]), np.array([0.0, 1.0]))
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
