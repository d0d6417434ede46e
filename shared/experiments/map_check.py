"""How far a taught map is from the simulator's truth (DESIGN §9, issue #23).

Two figures, both over a map's believed node poses against the true capture poses:

- **hop error**: for every directed edge i → j, the node-to-node displacement a hop drives.
  The robot on node i measures its heading offset there (compass against the map's heading
  of i, `shared.method.navigation.run_mission`) and drives the map's displacement in that frame, so
  what it drives is the map's displacement expressed in node i's frame, and what it should
  drive is the true one in the true frame of i: the error is the norm of their difference.
- **node error**: the distance between each node's believed and true position (the map and
  the simulator share the frame the teach run started in).

Pure functions over poses; the CLI (`stereonav map check`) adds the map and the JSON.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from shared.method.geometry import Pose2D


@dataclass(frozen=True)
class Spread:
    """Median, 95th percentile and maximum of a set of errors."""

    median: float
    p95: float
    max: float

    @staticmethod
    def of(values: np.ndarray) -> Spread:
        if len(values) == 0:
            return Spread(math.nan, math.nan, math.nan)
        return Spread(float(np.median(values)), float(np.percentile(values, 95)),
                      float(np.max(values)))


@dataclass(frozen=True)
class MapCheck:
    hop_error_cm: Spread
    node_error_m: Spread
    edges_directed: int
    nodes: int
    #: the directed edge with the largest hop error (i, j)
    worst_edge: tuple[int, int] | None

    def as_dict(self) -> dict:
        return asdict(self)


def _xy(poses: Sequence[Pose2D]) -> np.ndarray:
    return np.array([[p.x_m, p.y_m] for p in poses], np.float64).reshape(-1, 2)


def _theta(poses: Sequence[Pose2D]) -> np.ndarray:
    return np.array([p.theta_rad for p in poses], np.float64)


def directed(edges: Iterable[tuple[int, int]]) -> np.ndarray:
    """Both directions of every undirected edge, (2E, 2)."""
    e = np.array(list(edges), np.int64).reshape(-1, 2)
    return np.concatenate([e, e[:, ::-1]])


def hop_errors_m(believed: Sequence[Pose2D], truth: Sequence[Pose2D],
                 edges: np.ndarray) -> np.ndarray:
    """(len(edges),) m: |R(-θb_i)(pb_j - pb_i) - R(-θt_i)(pt_j - pt_i)| for each directed
    edge (i, j) of `edges` (E, 2): the map's displacement read in node i's frame against the
    true one in i's true frame."""
    pb, pt = _xy(believed), _xy(truth)
    tb, tt = _theta(believed), _theta(truth)
    i, j = edges[:, 0], edges[:, 1]

    def in_frame_of_i(p: np.ndarray, th: np.ndarray) -> np.ndarray:
        d = p[j] - p[i]
        c, s = np.cos(th[i]), np.sin(th[i])
        return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)

    return np.linalg.norm(in_frame_of_i(pb, tb) - in_frame_of_i(pt, tt), axis=1)


def node_errors_m(believed: Sequence[Pose2D], truth: Sequence[Pose2D]) -> np.ndarray:
    """(N,) m: each node's believed position against its true one."""
    return np.linalg.norm(_xy(believed) - _xy(truth), axis=1)


def check_poses(believed: Sequence[Pose2D], truth: Sequence[Pose2D],
                edges: Iterable[tuple[int, int]]) -> MapCheck:
    """The map check of nodes believed at `believed`, truly at `truth`, joined by `edges`."""
    if len(believed) != len(truth):
        raise ValueError(f"{len(believed)} believed poses but {len(truth)} true ones")
    both = directed(edges)
    hops = hop_errors_m(believed, truth, both)
    worst = (int(both[np.argmax(hops), 0]), int(both[np.argmax(hops), 1])) if len(hops) else None
    return MapCheck(Spread.of(hops * 100.0), Spread.of(node_errors_m(believed, truth)),
                    len(both), len(believed), worst)
