"""The floor plan the console draws: wall junctions and furniture outlines from above."""

from __future__ import annotations

import numpy as np

from shared.sim.floorplan import floor_plan
from shared.sim.world import World


def test_floor_plan_of_world0(world0) -> None:
    fp = floor_plan(world0)
    assert fp.walls_m.dtype == np.float32 and fp.walls_m.shape[1:] == (2, 2)
    assert fp.bounds_m == (20.0, 15.0) and fp.world_seed == 0
    # every wall junction lies inside the space, and the outer walls enclose it
    assert fp.walls_m.min() >= -0.2 and fp.walls_m[..., 0].max() <= 20.2
    xs, ys = fp.walls_m[..., 0], fp.walls_m[..., 1]
    assert xs.min() < 0.2 and xs.max() > 19.8 and ys.min() < 0.2 and ys.max() > 14.8
    # the corridor (rooms[0]) is free of furniture across its middle band
    corridor = world0.rooms[0]
    mid = fp.furniture_m.mean(axis=1)
    y_mid = corridor.centre_m[1]
    assert not np.any((np.abs(mid[:, 1] - y_mid) < 0.3) & (mid[:, 0] > corridor.x_min_m + 0.5)
                      & (mid[:, 0] < corridor.x_max_m - 0.5))
    assert 200 < len(fp.furniture_m) < 3000  # outlines, not every book


def test_furniture_outlines_deduplicated_and_short_edges_dropped() -> None:
    # one box 1 m x 0.5 m x 0.8 m drawn twice (once reversed), plus a 5 cm edge; a wall
    box = np.array([[[0, 0, 0.8], [1, 0, 0.8]], [[1, 0, 0.8], [1, 0.5, 0.8]],
                    [[1, 0.5, 0.8], [0, 0.5, 0.8]], [[0, 0.5, 0.8], [0, 0, 0.8]],
                    [[1, 0, 0.0], [0, 0, 0.0]],  # the bottom rail under the first top edge
                    [[0, 0, 0.0], [0, 0, 0.8]],  # vertical: not an outline
                    [[0.2, 0.2, 0.8], [0.25, 0.2, 0.8]]])  # too short
    wall = np.array([[[0, -1, 0.0], [3, -1, 0.0]], [[0, -1, 2.5], [3, -1, 2.5]]])
    world = World.from_arrays(np.concatenate([box, wall]))
    labels = np.array([3] * len(box) + [0] * len(wall), np.int8)  # FURNITURE, WALL
    world = World(**{**world.__dict__, "segment_labels": labels})
    fp = floor_plan(world)
    assert len(fp.furniture_m) == 4  # the bottom rail coincides with a top edge
    assert len(fp.walls_m) == 1  # the floor junction, not the ceiling one
    np.testing.assert_allclose(fp.walls_m[0], [[0, -1], [3, -1]])
