"""Global navigation (paper §3.3): A* over the map, then local navigation edge by edge.

The mission runner talks to the robot through the method's ports (`shared.method.ports`), so
the same logic runs in process (evaluation, tests) and over the bus (the controller service):

- a **sensor** that captures the sampled scene at the robot's current pose,
- a **base** that takes one velocity command per control period and reads the compass,
- a **local navigator** that turns one scene and the reference model into velocity
  commands and says when the node is reached (recognition + the three control loops).

At each node the robot turns by compass towards the reference model of the next node: the
model of the next node best aligned with the travel direction (paper §3.3), among the models
rich and deep enough to servo on (a node at a corridor's end has a model facing the end wall
a metre away; the holonomic base approaches along a neighbouring view instead). It faces that
model's view direction rather than the bare travel direction, since that is the heading the
visual loops converge to, and a holonomic base can translate sideways while it does.
A node not reached within `max_steps_per_node` control periods fails the mission with
`NodeNotReached`, never an endless loop.

Approach by dead reckoning (an addition to the paper, on by default). Visual servoing
converges reliably from well inside a node's catchment (about 0.9 m in the generated world's
deep views), less so from the previous node: from 1.2 m back, the near floor, walls and
ceiling that the model never saw dominate the scene and the scale reads wrong. So the robot
first drives the map's node-to-node displacement open loop, stopping `approach_standoff_m`
short of the next node, and the three visual loops then take it the rest of the way; the
residual at the node is the visual loops' alone. The displacement comes from the map's
believed node poses, which are locally consistent (their odometry drift between two
neighbouring nodes is millimetres); no distance to the scene is ever used. Set
`approach_standoff_m=None` for the paper's pure visual servoing from node to node.

Another view when one cannot be reached (an addition, on with the dead-reckoned approach). A
reference view whose readings cannot place the node is not reached however long it is
tried: its scale swings from step to step, or sticks near one database entry until the loops
have driven past, or the hop ended a few degrees turned and the view is never trusted. After `view_patience_steps` the runner gives the view up for the node's next usable
view best aligned with the travel direction (:func:`approach_node`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from shared.method.ports import Base, Residuals, Sensor
from shared.method.topomap import Node, TopologicalMap

logger = logging.getLogger(__name__)


class ControlStep(Protocol):
    """What the navigation loops read of a local navigator's step: the velocity command and
    whether the reference is reached. `LocalStep` is the plain one;
    `shared.method.local_navigation.NavigationStep` adds the estimates and signals behind it."""

    @property
    def vx_mps(self) -> float: ...

    @property
    def vy_mps(self) -> float: ...

    @property
    def omega_radps(self) -> float: ...

    @property
    def reached(self) -> bool: ...


@dataclass(frozen=True)
class LocalStep:
    """What a local navigator decided from one scene (the plain `ControlStep`)."""

    vx_mps: float
    vy_mps: float
    omega_radps: float
    reached: bool
    info: dict[str, Any] = field(default_factory=dict)


class LocalNavigator(Protocol):
    def begin(self, node: Node, view: int) -> None:
        """Take model `view` of `node` as the reference for the next steps."""
        ...

    def step(self, scene_lines_px: np.ndarray) -> ControlStep: ...


class NavigationError(RuntimeError):
    """A mission that stopped short; `approaches` holds the nodes reached before."""

    code = "navigation_failed"

    def __init__(self, message: str, approaches: list[NodeApproach] | None = None) -> None:
        super().__init__(message)
        self.approaches = list(approaches or [])


class NodeNotReached(NavigationError):
    """`node`: the node not reached; `from_node`: the node the robot last stood on (None
    where the caller does not know it)."""

    code = "node_not_reached"

    def __init__(self, message: str, approaches: list[NodeApproach] | None = None, *,
                 node: int | None = None, from_node: int | None = None) -> None:
        super().__init__(message, approaches)
        self.node, self.from_node = node, from_node


class Canceled(NavigationError):
    code = "canceled"


@dataclass(frozen=True)
class NavigationParams:
    max_steps_per_node: int = 600
    #: compass alignment before local navigation starts [rad]
    turn_tolerance_rad: float = math.radians(1.0)
    turn_gain: float = 1.0
    max_turn_steps: int = 200
    #: drive open loop to this far short of the next node before the visual loops take over
    #: [m]; None: visual servoing all the way (the paper)
    approach_standoff_m: float | None = 0.3
    #: the reference is the best-aligned model among those with at least this many segments
    #: and this median depth (a model facing a wall 1 m away gives no usable scale signal)
    min_model_segments: int = 60
    min_model_depth_m: float = 2.0
    approach_speed_mps: float = 0.4
    period_s: float = 0.1
    #: turn and hop in the map's frame (the compass-minus-map offset measured at each node
    #: reached); False: turn to the map's headings by raw compass, as the paper does
    map_frame_turns: bool = True
    #: after a dead-reckoned hop, a node declared reached while the visual loops' own
    #: commands covered less than the standoff less this [m] is doubted once (see
    #: `run_mission`); None: every declaration stands
    doubt_short_m: float | None = 0.1
    #: a reference view not reached within this many control steps is given up for the
    #: node's next-best usable view, approached afresh from its standoff (see
    #: `approach_node`); None: one view for all `max_steps_per_node` (the paper)
    view_patience_steps: int | None = 200


@dataclass(frozen=True)
class NodeApproach:
    """One approached node: where local navigation declared it reached."""

    node: int
    view: int
    steps: int
    #: residual of the true pose against the node's true capture pose (None without truth)
    dx_m: float | None = None
    dy_m: float | None = None
    dtheta_rad: float | None = None


@dataclass
class MissionEvents:
    """Optional callbacks a runner reports through (status publishing, progress bars)."""

    on_plan: Callable[[list[int]], None] | None = None
    on_node_start: Callable[[int, int], None] | None = None  # (node, view)
    on_step: Callable[[int, ControlStep], None] | None = None  # (node, step)
    on_node_reached: Callable[[NodeApproach], None] | None = None
    should_cancel: Callable[[], bool] | None = None
    #: the right of way of a fleet (traffic control, DESIGN §12): called before each hop
    #: (here, there), it returns once the hop is released (True) or its bounded wait is over
    #: (False: the hop counts as a node not reached, so recovery tries the edge again and then
    #: re-plans around it)
    may_hop: Callable[[int, int], bool] | None = None


def hop_reference_view(here: Node, there: Node, params: NavigationParams) -> int:
    """The reference model of the hop `here` → `there`: the view of `there` best aligned with
    the travel direction (among those with enough segments, deep enough)."""
    travel = math.atan2(there.pose.y_m - here.pose.y_m, there.pose.x_m - here.pose.x_m)
    return there.best_aligned_view(travel, min_segments=params.min_model_segments,
                                   min_depth_m=params.min_model_depth_m)


def next_reference_view(here: Node, there: Node, tried: Sequence[int],
                        params: NavigationParams) -> int | None:
    """The view of `there` to fall back on once the views `tried` were given up: the usable
    one (enough segments, deep enough) best aligned with the travel direction; None when no
    other is usable."""
    travel = math.atan2(there.pose.y_m - here.pose.y_m, there.pose.x_m - here.pose.x_m)
    left = [k for k in range(len(there.models)) if k not in tried
            and there.usable_view(k, params.min_model_segments, params.min_model_depth_m)]
    if not left:
        return None
    return min(left, key=lambda k: abs(math.remainder(there.view_direction_rad(k) - travel,
                                                      math.tau)))


def turn_to(base: Base, heading_rad: float, params: NavigationParams,
            period_s: float = 0.1, max_omega_radps: float = 0.5) -> None:
    """Rotate in place by compass until within tolerance of `heading_rad`."""
    for _ in range(params.max_turn_steps):
        err = math.remainder(heading_rad - base.compass_rad(), math.tau)
        if abs(err) < params.turn_tolerance_rad:
            return
        omega = max(-max_omega_radps, min(max_omega_radps, params.turn_gain * err / period_s))
        base.command(0.0, 0.0, omega)


def dead_reckon(base: Base, here: Node, there: Node, view: int, params: NavigationParams,
                heading_offset_rad: float = 0.0) -> int:
    """Drive from node `here` towards `there`, stopping `approach_standoff_m` short of it.

    The displacement is taken between the map's believed node poses and expressed in the
    robot frame by the robot's heading in the map's frame: the compass less
    `heading_offset_rad` (see :func:`run_mission`); the robot keeps its heading. Returns the
    commands sent.
    """
    if params.approach_standoff_m is None:
        return 0
    theta = base.compass_rad() - heading_offset_rad
    # a hop shorter than the standoff: nothing to gain open loop, let vision work. Any other
    # direction is fine: the base is holonomic and the reference view may point away from
    # the travel direction (see `min_model_depth_m`)
    hop_m = math.hypot(there.pose.x_m - here.pose.x_m, there.pose.y_m - here.pose.y_m)
    if hop_m <= params.approach_standoff_m:
        return 0
    return _drive(base, (here.pose.x_m, here.pose.y_m), standoff_xy(there, view, params),
                  theta, params)


def standoff_xy(node: Node, view: int, params: NavigationParams) -> tuple[float, float]:
    """Where the dead-reckoned approach to model `view` of `node` ends (map frame, m):
    `approach_standoff_m` short of the node along the view direction."""
    heading = node.view_direction_rad(view)
    d = params.approach_standoff_m or 0.0
    return (node.pose.x_m - d * math.cos(heading), node.pose.y_m - d * math.sin(heading))


def _drive(base: Base, from_xy: tuple[float, float], goal_xy: tuple[float, float],
           heading_rad: float, params: NavigationParams) -> int:
    """Drive open loop from `from_xy` to `goal_xy` (map frame, m) keeping the heading, the
    robot's map heading being `heading_rad`. Returns the commands sent."""
    d_world = np.asarray(goal_xy, dtype=float) - np.asarray(from_xy, dtype=float)
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    d_robot = np.array([c * d_world[0] + s * d_world[1], -s * d_world[0] + c * d_world[1]])
    dist = float(np.hypot(*d_robot))
    if dist < 1e-3:
        return 0
    steps = math.ceil(dist / (params.approach_speed_mps * params.period_s))
    v = d_robot / (steps * params.period_s)
    for _ in range(steps):
        base.command(float(v[0]), float(v[1]), 0.0)
    return steps


def servo_to(node: Node, view: int, sensor: Sensor, base: Base, local: LocalNavigator,
             params: NavigationParams, events: MissionEvents,
             approaches: list[NodeApproach] | None = None, from_node: int | None = None,
             *, hopped: bool = False, max_steps: int | None = None) -> int:
    """The three visual loops onto model `view` of `node` until it is reached; returns the
    control steps taken. Raises NodeNotReached after `max_steps` (None:
    `max_steps_per_node`), Canceled when
    `events.should_cancel` says so (both carry `approaches`, the nodes reached before).

    `hopped`: the robot was just dead-reckoned to `approach_standoff_m` short of the node.
    That hop ends there to within a few cm (the map's neighbouring poses agree to mm, the
    odometry over a metre to ~1 %), so loops that declare the node reached having driven much
    less than the standoff are doubted: some views' scale reading follows the database entry
    it was labelled at (reading 1.00 from 25 cm short, where the entry below reads 0.93), and
    the loops stop there. A doubted node is driven open loop the
    rest of the standoff and approached afresh, once: the next declaration stands, so a
    previous node that ended well off (a hop that truly is short) costs steps, never the
    mission."""
    local.begin(node, view)
    if events.on_node_start:
        events.on_node_start(node.id, view)
    standoff_m = params.approach_standoff_m if hopped else None
    doubt_m = params.doubt_short_m if standoff_m is not None else None
    covered_m = 0.0
    limit = params.max_steps_per_node if max_steps is None else max_steps
    for steps in range(1, limit + 1):
        if events.should_cancel and events.should_cancel():
            raise Canceled(f"canceled on the way to node {node.id}", approaches)
        out = local.step(sensor.capture())
        if events.on_step:
            events.on_step(node.id, out)
        if out.reached:
            if doubt_m is None or standoff_m is None or standoff_m - covered_m <= doubt_m:
                return steps
            doubt_m = None
            _creep(base, standoff_m - covered_m, params)
            local.begin(node, view)
            continue
        # the loops keep the robot facing the reference (within a degree or so): its forward
        # command is its progress along the view direction
        covered_m += out.vx_mps * params.period_s
        base.command(out.vx_mps, out.vy_mps, out.omega_radps)
    raise NodeNotReached(
        f"node {node.id} not reached within {limit} control steps",
        approaches, node=node.id, from_node=from_node)


def _creep(base: Base, distance_m: float, params: NavigationParams) -> None:
    """Drive `distance_m` straight ahead open loop at the approach speed."""
    steps = math.ceil(distance_m / (params.approach_speed_mps * params.period_s))
    v = distance_m / (steps * params.period_s)
    for _ in range(steps):
        base.command(v, 0.0, 0.0)


def run_mission(
    tmap: TopologicalMap,
    start_node: int,
    target_node: int,
    sensor: Sensor,
    base: Base,
    local: LocalNavigator,
    *,
    params: NavigationParams | None = None,
    truth: Residuals | None = None,
    events: MissionEvents | None = None,
    start_view: int | None = None,
    path: list[int] | None = None,
) -> list[NodeApproach]:
    """Drive from `start_node` to `target_node`; returns one NodeApproach per node reached.

    `start_view`: the model of the start node the robot reached it on (it then faces that
    model's view direction); None when the robot stands on the start node's own pose.
    `path`: the nodes to drive, `start_node` to `target_node` (a path already planned, e.g.
    around blocked edges); None: A* on `tmap`.

    Raises KeyError (unknown node), astar.NoPathError (unreachable), NodeNotReached or
    Canceled. `truth` (simulation only) adds residuals to the approaches.
    """
    params = params or NavigationParams()
    events = events or MissionEvents()
    if path is None:
        path = tmap.plan(start_node, target_node)
    elif not path or path[0] != start_node or path[-1] != target_node:
        raise ValueError(f"path {path} does not run from node {start_node} to {target_node}")
    if events.on_plan:
        events.on_plan(path)
    approaches: list[NodeApproach] = []
    # The map's headings are the odometry's belief, rotated from the compass's by the drift
    # of the exploration (world 2: -3.7 deg around nodes 50-54, whose believed poses are off
    # by 0.4-0.6 m), so a turn to a map heading by compass ends that far off and the hop is
    # driven that far askew. The drift is nearly the same at neighbouring nodes, so measure
    # it where the robot's map heading is known: on the start node's pose, and at each node
    # reached (the visual loops end facing the reference's view direction); turn and drive
    # in the map's frame. Measured over both directions of every edge of the maps of worlds
    # 0, 1, 2 (simulated base and compass, the robot on the previous node's view pose): mean
    # |heading error| after the turn 0.50 / 1.63 / 2.05 deg -> 0.65 / 0.68 / 0.88 deg, mean
    # |lateral error| after the hop 1.5 / 2.6 / 3.1 cm -> 1.6 / 1.6 / 1.9 cm (world 0 drifts
    # little, and the one more compass reading costs it 0.15 deg).
    start = tmap.node(start_node)
    facing = start.pose.theta_rad if start_view is None else start.view_direction_rad(start_view)
    offset = math.remainder(base.compass_rad() - facing, math.tau)
    if not params.map_frame_turns:
        offset = 0.0
    for here, there in zip(path, path[1:], strict=False):
        if events.may_hop is not None and not events.may_hop(here, there):
            raise NodeNotReached(f"node {there}: no right of way from node {here}",
                                 approaches, node=there, from_node=here)
        a, b = tmap.node(here), tmap.node(there)
        # step 1: the reference is the next node's model best aligned with the travel direction
        view = hop_reference_view(a, b, params)
        turn_to(base, b.view_direction_rad(view) + offset, params)
        hopped = dead_reckon(base, a, b, view, params, offset) > 0
        # step 2: local navigation until the three constraints are met
        view, steps = approach_node(a, b, view, sensor, base, local, params, events,
                                    approaches, offset, hopped=hopped)
        if params.map_frame_turns:
            offset = math.remainder(base.compass_rad() - b.view_direction_rad(view), math.tau)
        approach = NodeApproach(there, view, steps)
        if truth is not None:
            dx, dy, dth = truth(there, view)
            approach = NodeApproach(there, view, steps, dx, dy, dth)
        approaches.append(approach)
        if events.on_node_reached:
            events.on_node_reached(approach)
    return approaches


def approach_node(here: Node, there: Node, view: int, sensor: Sensor, base: Base,
                  local: LocalNavigator, params: NavigationParams, events: MissionEvents,
                  approaches: list[NodeApproach], heading_offset_rad: float, *,
                  hopped: bool) -> tuple[int, int]:
    """Servo onto `there` from wherever the hop from `here` left the robot (facing model
    `view`); returns (the view it was reached on, the control steps taken).

    A view whose readings cannot place the node (trusted on a few steps in ten, its scale
    stuck near one database entry, or lost once the loops drove past) is not reached however
    long it is tried, while reached approaches took 13–68 control steps on worlds 0–9 (157 of
    them, paper and double noise). So after `view_patience_steps` on one view the robot gives
    it up for the next usable view best aligned with the travel direction: it turns to that
    view's direction by compass and drives open loop from where its own commands since the
    hop put it (odometry: cm over the decimetres of a servo) to that view's standoff, and
    servos there afresh. The node's budget stays `max_steps_per_node` over all its views.
    """
    patience = params.view_patience_steps
    budget = params.max_steps_per_node
    tried = [view]
    start_xy = (standoff_xy(there, view, params) if hopped
                else (here.pose.x_m, here.pose.y_m))
    spent = 0
    while True:
        # no patience or no standoff to drive to: one view for the whole budget
        fallback = None
        limit = budget - spent
        if patience is not None and params.approach_standoff_m is not None:
            fallback = next_reference_view(here, there, tried, params)
            if fallback is not None:
                limit = min(patience, limit)
        # the odometry starts in the frame the robot faced; its heading is read once, by
        # compass, only if the view is given up (no compass draw on an approach that works)
        odometry = CommandOdometry(base, params.period_s)
        try:
            return view, spent + servo_to(there, view, sensor, odometry, local, params, events,
                                          approaches, here.id, hopped=hopped,
                                          max_steps=limit)
        except NodeNotReached as e:
            spent += limit
            if fallback is None or spent >= budget:
                raise NodeNotReached(
                    f"node {there.id} not reached within {spent} control steps",
                    e.approaches, node=there.id, from_node=here.id) from None
        # where the robot stands, in the map's frame, by its own commands since `start_xy`
        heading_now = base.compass_rad() - heading_offset_rad
        dx, dy = odometry.displacement_m(heading_now - odometry.turned_rad)
        at_xy = (start_xy[0] + dx, start_xy[1] + dy)
        logger.info("node %d: view %d not reached in %d steps, falling back on view %d",
                    there.id, view, limit, fallback)
        view = fallback
        tried.append(view)
        turn_to(base, there.view_direction_rad(view) + heading_offset_rad, params)
        start_xy = standoff_xy(there, view, params)
        heading = base.compass_rad() - heading_offset_rad
        hopped = _drive(base, at_xy, start_xy, heading, params) > 0


class CommandOdometry:
    """A base that passes commands through and integrates them: the robot's displacement
    since it was made, from the commands alone, in the frame it then faced."""

    def __init__(self, base: Base, period_s: float = 0.1) -> None:
        self._base = base
        self._period_s = period_s
        self.turned_rad = 0.0
        self.x_m = 0.0
        self.y_m = 0.0

    def command(self, vx_mps: float, vy_mps: float, omega_radps: float) -> None:
        c, s = math.cos(self.turned_rad), math.sin(self.turned_rad)
        self.x_m += (c * vx_mps - s * vy_mps) * self._period_s
        self.y_m += (s * vx_mps + c * vy_mps) * self._period_s
        self.turned_rad += omega_radps * self._period_s
        self._base.command(vx_mps, vy_mps, omega_radps)

    def compass_rad(self) -> float:
        return self._base.compass_rad()

    def displacement_m(self, start_heading_rad: float) -> tuple[float, float]:
        """The displacement in a frame where the start heading was `start_heading_rad`."""
        c, s = math.cos(start_heading_rad), math.sin(start_heading_rad)
        return (c * self.x_m - s * self.y_m, s * self.x_m + c * self.y_m)
