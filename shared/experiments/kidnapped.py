"""Kidnapped-robot trials (issue 10, `stereonav localize-eval`): a simulated robot put at a
random free pose within 1 m of a random node with a random heading relocalises and approaches
the node it names; the trial is judged on the ground truth.

Outcomes (DESIGN §8: "correct = after relocalising and servoing onto the node it named, the
robot is on that node"): **correct** when the node it ends on is the true nearest node of the
map to where it ends (true capture poses) and it ends within `ON_NODE_M` of that node's
capture pose — a robot that servoed onto the node it named is on it, one that named a node it
could not reach stops elsewhere; a map may hold two nodes at one place (a path through a
junction twice: world 11's nodes 44 and 48 lie 1 cm apart), so the named node counts as the
nearest when it is within `SAME_PLACE_M` of the nearest's distance; **wrong** when it named a
node and is not on it (:func:`judge`); **lost** when it said it did not know, or
reached no node it named: a missed approach is followed by a look from where it stopped, as
in the controller (``approach.reach_named_node``), and the controller answers `lost` too.
`compute_s` counts every look, `approach_s` every approach.
`start_nearest` says, for comparison, whether the named node was the true nearest to the
start (ill-posed where nodes lie 0.4 m apart: DESIGN §8); `first_look` whether the first look
already named the node the robot ends on (a look after a missed approach not needed).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import TypeVar

import numpy as np

from shared.method.geometry import Pose2D
from shared.method.local_navigation import LocalNavigator
from shared.method.navigation import NavigationParams
from shared.method.relocalisation.approach import approach, reach_named_node, servo_probe
from shared.method.relocalisation.relocalise import (
    InProcessConfirmer,
    Localisation,
    RelocalisationParams,
    locate,
)
from shared.method.relocalisation.shortlist import ModelIndex
from shared.method.topomap import TopologicalMap
from shared.sim.capture_truth import true_pose_of
from shared.sim.perturbation import DetectorNoise, PerturbationProfile
from shared.sim.robot import SimulatedRobot
from shared.sim.world import World

#: a start keeps this far from anything blocked (the robot's footprint) [m]
START_CLEARANCE_M = 0.3
T = TypeVar("T")

#: nodes this much nearer than the named one to where the robot stopped are the same place
SAME_PLACE_M = 0.05

#: a robot on a node ends this near its capture pose (DESIGN §8: "within ~10 cm") [m]
ON_NODE_M = 0.10


def draw_starts(world: World, tmap: TopologicalMap, n: int, seed: int,
                radius_m: float = 1.0) -> list[tuple[int, Pose2D]]:
    """`n` (node, start pose): a random node, a free point uniform over the disc of
    `radius_m` about its true position in line of sight of it, a random heading."""
    rng = np.random.default_rng([seed, 10])
    out: list[tuple[int, Pose2D]] = []
    for _ in range(n * 1000):
        if len(out) == n:
            break
        node = tmap.nodes[int(rng.integers(len(tmap.nodes)))]
        r, a = radius_m * math.sqrt(rng.uniform()), rng.uniform(0.0, math.tau)
        t = true_pose_of(node)
        xy = np.array([t.x_m + r * math.cos(a), t.y_m + r * math.sin(a)])
        if world.is_free(xy, START_CLEARANCE_M) and world.line_of_sight(xy, (t.x_m, t.y_m)):
            out.append((node.id, Pose2D(float(xy[0]), float(xy[1]),
                                        float(rng.uniform(-math.pi, math.pi)))))
    if len(out) < n:
        raise ValueError(f"found only {len(out)} free starts near the map's nodes")
    return out


def true_nearest(tmap: TopologicalMap, pose: Pose2D) -> tuple[int, float]:
    """The node whose true capture position is nearest `pose`, and its distance [m]."""
    xy = np.array([[true_pose_of(n).x_m, true_pose_of(n).y_m] for n in tmap.nodes])
    d = np.hypot(xy[:, 0] - pose.x_m, xy[:, 1] - pose.y_m)
    k = int(np.argmin(d))
    return tmap.nodes[k].id, float(d[k])


def on_node(tmap: TopologicalMap, node_id: int, pose: Pose2D) -> bool:
    """Whether `pose` is on node `node_id` as the trials judge it: that node is the true
    nearest, or as near as the nearest but for `SAME_PLACE_M` (two nodes at one place)."""
    named = true_pose_of(tmap.node(node_id))
    return math.hypot(named.x_m - pose.x_m, named.y_m - pose.y_m) <= (
        true_nearest(tmap, pose)[1] + SAME_PLACE_M)


def judge(tmap: TopologicalMap, node_id: int, end: Pose2D) -> str:
    """A trial that named `node_id` and ended at `end` (truth): "correct" when it is on that
    node (:func:`on_node`) within `ON_NODE_M` of its capture pose, else "wrong"."""
    named = true_pose_of(tmap.node(node_id))
    near = math.hypot(named.x_m - end.x_m, named.y_m - end.y_m) <= ON_NODE_M
    return "correct" if near and on_node(tmap, node_id, end) else "wrong"


@dataclass
class TrialResult:
    start_node: int
    start: list[float]
    outcome: str  # correct | wrong | lost
    node: int | None
    view: int | None
    confidence: float
    start_nearest: bool
    end_nearest: int | None
    end_distance_m: float | None
    compute_s: float  #: the relocalisation (turns, shortlist, confirm), renders excluded
    approach_s: float  #: the approach's wall time, the renders excluded
    shortlist: list[int]
    message: str
    attempts: int = 1  #: looks taken (a lost robot with a hint steps and looks again)
    timings_s: dict = field(default_factory=dict)  #: shortlist_s, confirm_s, jobs, attempts
    first_look_node: int | None = None  #: the node the first look named (None: lost)
    #: the first look named the node the robot ends on (correctly)
    first_look: bool = False
    #: the robot's end from the named node's capture pose [m]
    end_named_m: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)


class _TimedCaptures:
    """The robot's captures, with the time spent rendering them (the simulation's, not the
    method's)."""

    def __init__(self, robot: SimulatedRobot) -> None:
        self.robot, self.render_s = robot, 0.0

    def capture(self) -> np.ndarray:
        t0 = time.perf_counter()
        try:
            return self.robot.capture()
        finally:
            self.render_s += time.perf_counter() - t0


def run_trial(world: World, tmap: TopologicalMap, index: ModelIndex,
              confirmer: InProcessConfirmer, start_node: int, start: Pose2D,
              profile: PerturbationProfile, *, seed: int,
              params: RelocalisationParams | None = None,
              nav_params: NavigationParams | None = None,
              approach_node: bool = True, sensor_mode: str = "lines") -> TrialResult:
    """One kidnapped-robot trial (see the module); `sensor_mode`: the head's mode."""
    params, nav_params = params or RelocalisationParams(), nav_params or NavigationParams()
    robot = SimulatedRobot(world, start, profile, np.random.default_rng([seed, 11, start_node]),
                           sensor_mode=sensor_mode)
    sensor = _TimedCaptures(robot)
    # a lost robot servos onto its best candidate to look again (`probe_steps` 0: steps)
    probe = servo_probe(tmap.node, sensor, robot, LocalNavigator(
        rng=np.random.default_rng([seed, 13, start_node]), line_noise=DetectorNoise(profile)), params,
        nav_params) if params.probe_steps > 0 else None
    local = LocalNavigator(rng=np.random.default_rng([seed, 12, start_node]),
                           line_noise=DetectorNoise(profile))
    spent = {"compute_s": 0.0, "approach_s": 0.0}
    timings: dict[str, float] = {}

    def timed(key: str, work: Callable[[], T]) -> T:
        """`work`'s wall time less the renders in it, added to `spent[key]`."""
        t0, rendered = time.perf_counter(), sensor.render_s
        try:
            return work()
        finally:
            spent[key] += time.perf_counter() - t0 - (sensor.render_s - rendered)

    looks: list[Localisation] = []

    def look() -> Localisation:
        loc = timed("compute_s", lambda: locate(sensor, robot, tmap, index, confirmer, params,
                                                nav_params=nav_params, probe=probe))
        for k, v in loc.timings_s.items():
            timings[k] = timings.get(k, 0.0) + v
        looks.append(loc)
        return loc

    def approach_to(loc: Localisation) -> None:
        timed("approach_s", lambda: approach(loc, tmap, sensor, robot, local, nav_params))

    # the controller answers `lost` for a node it could not reach, and looks again from
    # there first (`reach_named_node`), so the trial judges what the system says
    loc = reach_named_node(look, approach_to, params) if approach_node else look()
    short = [c.node for c in loc.candidates]
    attempts = int(timings.get("attempts", 1))
    begun = [start.x_m, start.y_m, start.theta_rad]
    first = looks[0].node if looks and not looks[0].lost else None
    if loc.lost or loc.node is None:
        return TrialResult(start_node, begun, "lost", None, None, loc.confidence, False, None,
                           None, spent["compute_s"], spent["approach_s"], short, loc.message,
                           attempts, timings, first)
    start_nearest = true_nearest(tmap, start)[0] == loc.node
    end = robot.truth()
    end_node, end_m = true_nearest(tmap, end)
    named = true_pose_of(tmap.node(loc.node))
    if approach_node:
        outcome = judge(tmap, loc.node, end)
    else:
        outcome = "correct" if start_nearest else "wrong"
    return TrialResult(start_node, begun, outcome, loc.node, loc.view, loc.confidence,
                       start_nearest, end_node, end_m, spent["compute_s"], spent["approach_s"],
                       short, loc.message, attempts, timings, first,
                       outcome == "correct" and first == loc.node,
                       math.hypot(named.x_m - end.x_m, named.y_m - end.y_m))


def summary(results: list[TrialResult]) -> dict:
    """The rates of `localize-eval`'s JSON over the trials."""
    n = len(results)

    def rate(outcome: str) -> float:
        return float(sum(r.outcome == outcome for r in results) / n) if n else float("nan")

    compute = np.array([r.compute_s for r in results])
    return {
        "trials": n,
        "correct_rate": rate("correct"),
        "lost_rate": rate("lost"),
        "wrong_rate": rate("wrong"),
        # the first look named the node the robot ends on (no second look needed)
        "first_look_rate": float(np.mean([r.first_look for r in results])) if n else
        float("nan"),
        "median_s": float(np.median(compute)) if n else float("nan"),
        "p95_s": float(np.percentile(compute, 95)) if n else float("nan"),
        "start_nearest_rate": float(np.mean([r.start_nearest for r in results])) if n else
        float("nan"),
        "median_approach_s": float(np.median([r.approach_s for r in results if r.node is not None]
                                             or [float("nan")])),
    }
