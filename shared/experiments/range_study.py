"""The recognition's working range (issue #23 item 4): how far behind a node its view is still
recognised, and how well its scale is read there.

For each sampled (node, view) the camera is placed `d` metres behind the node's true capture
pose along the view's true direction, facing it, and one control step of the local navigator
looks at the scene there (a fresh reference: no coherence from earlier steps, as on the first
step of an approach). It records whether the step trusted its estimate and the scale it read.

The scale a uniform-scale model should read from `d` behind is not one number: each model
line's image shrinks by z / (z + d) for its own depth z. The study compares the reading with
that ratio at the model's median depth (`expected_scale`), and also reports the spread of the
ratio over the model's lines (the 10th to 90th percentile): where that spread is wider than
the tolerance, no uniform scale can describe the view (DESIGN §4's scaled model database
meets its limit) and the reading's error says as much about the method as about the tuning.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from shared.method.geometry import Pose2D
from shared.method.local_navigation import LocalNavigator
from shared.method.topomap import TopologicalMap
from shared.sim.capture_truth import true_view_pose
from shared.sim.perturbation import PerturbationProfile
from shared.sim.robot import SimulatedRobot
from shared.sim.world import World

#: the distances behind a node the study places the camera at [m]
DISTANCES_M = tuple(round(0.15 * k, 2) for k in range(11))
#: the robot's body must fit where the camera stands [m]
CLEARANCE_M = 0.3


@dataclass(frozen=True)
class Placement:
    """One look at node `node`'s view `view` from `distance_m` behind it."""

    world_seed: int
    node: int
    view: int
    distance_m: float
    trusted: bool
    scale: float
    expected_scale: float
    #: the 10th / 90th percentile of z / (z + d) over the model's line midpoints
    expected_scale_p10: float
    expected_scale_p90: float
    confidence: float

    @property
    def scale_error(self) -> float:
        """The reading against the median-depth ratio (relative)."""
        return self.scale / self.expected_scale - 1.0


def sample_views(tmap: TopologicalMap, n: int, rng: np.random.Generator, *,
                 min_segments: int = 40, min_depth_m: float = 1.5) -> list[tuple[int, int]]:
    """`n` (node, view) pairs drawn without repetition among the views a hop could take as its
    reference (enough lines, deep enough: `Node.usable_view`)."""
    pool = [(node.id, v) for node in tmap.nodes for v in range(len(node.models))
            if node.usable_view(v, min_segments, min_depth_m)]
    picks = rng.choice(len(pool), size=min(n, len(pool)), replace=False)
    return [pool[int(k)] for k in sorted(picks)]


def depth_ratios(segments_cam_m: np.ndarray, distance_m: float) -> np.ndarray:
    """z / (z + d) of every model line's midpoint: how much its image shrinks from `d`
    further back."""
    z = segments_cam_m[..., 2].mean(axis=1).astype(np.float64)
    return z / (z + distance_m)


def study_view(tmap: TopologicalMap, world: World, node_id: int, view: int,
               profile: PerturbationProfile, make_navigator: Callable[[], LocalNavigator], *,
               distances_m: Sequence[float] = DISTANCES_M, seed: int = 0) -> list[Placement]:
    """Every distance of one view (those where the robot would stand in a wall or furniture
    are left out)."""
    node = tmap.node(node_id)
    ref = true_view_pose(node, view)
    nav = make_navigator()
    segs = node.models[view].segments_cam_m
    out = []
    for k, d in enumerate(distances_m):
        x, y = ref.x_m - d * math.cos(ref.theta_rad), ref.y_m - d * math.sin(ref.theta_rad)
        if not world.is_free(np.array([x, y]), CLEARANCE_M):
            continue
        robot = SimulatedRobot(world, Pose2D(x, y, ref.theta_rad), profile,
                               np.random.default_rng([seed, node_id, view, k]))
        nav.begin(node, view)
        step = nav.step(robot.capture())
        ratios = depth_ratios(segs, d)
        z = float(np.median(segs[..., 2]))
        out.append(Placement(int(tmap.meta.get("world_seed", -1)), node_id, view, float(d),
                             bool(step.estimates.trusted), float(step.estimates.scale),
                             z / (z + d), float(np.percentile(ratios, 10)),
                             float(np.percentile(ratios, 90)),
                             float(step.estimates.confidence)))
    return out


def summarise(placements: Sequence[Placement], distances_m: Sequence[float] = DISTANCES_M,
              tolerance: float = 0.05) -> list[dict]:
    """Per distance: placements, trusted fraction, the scale error (relative; median and
    p95 of its magnitude over the trusted ones), the fraction trusted *and* within
    `tolerance`, and the median spread of z / (z + d) over a view's lines (p90 − p10)."""
    rows = []
    for d in distances_m:
        at = [p for p in placements if abs(p.distance_m - d) < 1e-9]
        trusted = [p for p in at if p.trusted]
        err = np.abs([p.scale_error for p in trusted])
        spread = [p.expected_scale_p90 - p.expected_scale_p10 for p in at]
        rows.append({
            "distance_m": float(d),
            "placements": len(at),
            "trusted_fraction": len(trusted) / len(at) if at else math.nan,
            "scale_error_median": float(np.median(err)) if len(err) else math.nan,
            "scale_error_p95": float(np.percentile(err, 95)) if len(err) else math.nan,
            "within_tolerance_fraction": (float(np.sum(err <= tolerance)) / len(at)
                                          if at else math.nan),
            "depth_ratio_spread_median": float(np.median(spread)) if spread else math.nan,
        })
    return rows


def as_dicts(placements: Sequence[Placement]) -> list[dict]:
    return [{**asdict(p), "scale_error": p.scale_error} for p in placements]
