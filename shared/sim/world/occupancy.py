"""The occupancy grid: free space at robot height (walls and furniture footprints).

`occupancy[i, j]` covers x in origin_x + [j, j+1) * res and y in origin_y + [i, i+1) * res
(row = y); doorways are free. `clearance_m` is the distance to the nearest blocked cell.
"""

from __future__ import annotations

import cv2
import numpy as np

from shared.sim.world.builder import (
    DEPTH_M,
    WIDTH_M,
)


def occupancy_grid(footprints: list[np.ndarray], res: float) -> tuple[np.ndarray, np.ndarray]:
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
