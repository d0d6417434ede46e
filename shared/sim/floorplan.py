"""The floor plan of a world seen from above: wall and furniture outlines as 2D segments.

What the operator console draws under the topological map (and what the paper's Fig. 7 shows
as its background). Two layers, both (K, 2, 2) float32 arrays of segment endpoints (x, y) in
metres, world frame:

- walls: where wall faces meet the floor (both faces of every 0.1 m wall, door jambs
  included), i.e. exactly the free-space boundary the robot sees;
- furniture: every horizontal furniture edge projected onto the floor (tops, shelves, bottom
  rails), snapped to ``SNAP_M`` and deduplicated, edges shorter than ``MIN_EDGE_M`` dropped
  (books and handles clutter the drawing without telling where the furniture stands).

Measured on world 0: 72 wall segments, ~970 furniture segments (from 5071 furniture edges),
about 30 KB as JSON.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.sim.world import FURNITURE, WALL, World

SNAP_M = 0.02  #: endpoints snapped to this grid before deduplication [m]
MIN_EDGE_M = 0.1  #: shorter projected furniture edges are left out [m]
_FLAT_M = 1e-6  #: a segment whose ends differ less than this in height is horizontal [m]
_FLOOR_M = 0.01  #: a wall edge this close to the floor is a floor junction [m]


@dataclass(frozen=True, eq=False)
class FloorPlan:
    """Outlines of walls and furniture seen from above, (K, 2, 2) float32 [m]."""

    walls_m: np.ndarray
    furniture_m: np.ndarray
    bounds_m: tuple[float, float]  #: extent along x and y [m]
    world_seed: int


def _unique_2d(seg_xy_m: np.ndarray, snap_m: float) -> np.ndarray:
    """Segments snapped to ``snap_m`` with duplicates (either direction) removed."""
    if len(seg_xy_m) == 0:
        return np.zeros((0, 2, 2), np.float32)
    q = np.round(seg_xy_m / snap_m).astype(np.int64)
    # canonical direction: the endpoint with the smaller (x, y) first
    swap = (q[:, 0, 0] > q[:, 1, 0]) | ((q[:, 0, 0] == q[:, 1, 0]) & (q[:, 0, 1] > q[:, 1, 1]))
    q[swap] = q[swap][:, ::-1]
    uniq = np.unique(q.reshape(-1, 4), axis=0).reshape(-1, 2, 2)
    return (uniq * snap_m).astype(np.float32)


def floor_plan(world: World, *, snap_m: float = SNAP_M,
               min_edge_m: float = MIN_EDGE_M) -> FloorPlan:
    """The wall and furniture outlines of ``world`` (see the module docstring)."""
    seg = np.asarray(world.segments, dtype=np.float64)
    labels = np.asarray(world.segment_labels)
    z = seg[:, :, 2]
    flat = np.abs(z[:, 0] - z[:, 1]) < _FLAT_M
    walls = seg[(labels == WALL) & flat & (z[:, 0] < _FLOOR_M)][:, :, :2]
    furniture = seg[(labels == FURNITURE) & flat][:, :, :2]
    length = np.hypot(*(furniture[:, 1] - furniture[:, 0]).T) if len(furniture) else np.zeros(0)
    return FloorPlan(
        walls_m=_unique_2d(walls, snap_m),
        furniture_m=_unique_2d(furniture[length >= min_edge_m], snap_m),
        bounds_m=(float(world.bounds_m[0]), float(world.bounds_m[1])),
        world_seed=int(world.seed),
    )
