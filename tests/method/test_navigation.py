"""The mission runner's own logic: path, reference choice, turning, budget, cancel, residuals.

Local navigation is replaced here by a navigator that reads the simulated truth (a test
double for the vision loop, which has its own tests), so these tests isolate the runner.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.method.astar import NoPathError
from shared.method.geometry import Pose2D, relative_pose
from shared.method.navigation import (
    Canceled,
    LocalStep,
    MissionEvents,
    NavigationParams,
    NodeNotReached,
    run_mission,
)
from shared.method.topomap import Node, StereoModel, TopologicalMap
from shared.sim.base import BaseParams, HolonomicBase
from shared.sim.capture_truth import residual, residual_probe, true_view_pose


def truth_of(tmap, robot):
    """The residual port over the simulator's truth of `tmap` and the robot's true pose."""
    return residual_probe(tmap, lambda: robot.base.true_pose)


def line_map(n=5, spacing_m=1.2):
    empty = np.zeros((0, 2, 3), np.float32)
    nodes = tuple(
        Node(k, Pose2D(k * spacing_m, 0.0, 0.0), Pose2D(k * spacing_m + 0.02, -0.01, 0.003),
             tuple(StereoModel(empty, v * math.pi / 6) for v in range(12)))
        for k in range(n)
    )
    return TopologicalMap(nodes, tuple((k, k + 1) for k in range(n - 1)))


class Robot:
    def __init__(self, pose):
        self.base = HolonomicBase(np.random.default_rng(0), BaseParams.noise_free(), pose)
        self.commands = 0

    def capture(self):
        return np.zeros((0, 4))

    def command(self, vx, vy, omega):
        self.commands += 1
        self.base.command(vx, vy, omega)

    def compass_rad(self):
        return self.base.compass_rad()


class TruthServo:
    """Servos on the true pose towards the reference's true capture pose."""

    def __init__(self, robot, gain=1.0, tol_m=0.01):
        self.robot, self.gain, self.tol = robot, gain, tol_m
        self.begun = []

    def begin(self, node, view):
        self.begun.append((node.id, view))
        t = node.true_pose
        self.ref = Pose2D(t.x_m, t.y_m, true_view_pose(node, view).theta_rad)

    def step(self, scene):
        rel = relative_pose(self.robot.base.true_pose, self.ref)
        done = math.hypot(rel.x_m, rel.y_m) < self.tol and abs(rel.theta_rad) < 1e-3
        return LocalStep(self.gain * rel.x_m / 0.1, self.gain * rel.y_m / 0.1,
                         self.gain * rel.theta_rad / 0.1, done)


def test_mission_follows_the_a_star_path_and_reports_residuals():
    tmap = line_map()
    robot = Robot(tmap.node(0).true_pose)
    servo = TruthServo(robot)
    plans, reached = [], []
    events = MissionEvents(on_plan=plans.append, on_node_reached=reached.append)
    out = run_mission(tmap, 0, 4, robot, robot, servo, truth=truth_of(tmap, robot),
                      events=events)
    assert plans == [[0, 1, 2, 3, 4]]
    assert [a.node for a in out] == [1, 2, 3, 4] and reached == out
    assert [v for _, v in servo.begun] == [0, 0, 0, 0]  # travel east: the pan-0 model
    for a in out:
        assert abs(a.dx_m) < 0.01 and abs(a.dy_m) < 0.01 and abs(a.dtheta_rad) < 1e-3


def test_going_back_west_takes_the_model_facing_west():
    tmap = line_map()
    robot = Robot(tmap.node(3).true_pose)
    servo = TruthServo(robot)
    run_mission(tmap, 3, 1, robot, robot, servo)
    assert servo.begun == [(2, 6), (1, 6)]  # 180° = pan index 6


def test_step_budget_gives_node_not_reached_with_the_progress_so_far():
    tmap = line_map()
    robot = Robot(tmap.node(0).true_pose)
    servo = TruthServo(robot, gain=0.002)  # far too slow to arrive
    with pytest.raises(NodeNotReached, match="node 1 not reached within 50") as e:
        run_mission(tmap, 0, 4, robot, robot, servo, params=NavigationParams(max_steps_per_node=50))
    assert e.value.approaches == [] and e.value.code == "node_not_reached"


def test_cancel_stops_between_steps():
    tmap = line_map()
    robot = Robot(tmap.node(0).true_pose)
    calls = iter(range(1000))
    events = MissionEvents(should_cancel=lambda: next(calls) > 30)
    with pytest.raises(Canceled):
        run_mission(tmap, 0, 4, robot, robot, TruthServo(robot), events=events)


def test_unknown_and_unreachable_targets():
    tmap = line_map()
    robot = Robot(tmap.node(0).true_pose)
    with pytest.raises(KeyError):
        run_mission(tmap, 0, 17, robot, robot, TruthServo(robot))
    cut = TopologicalMap(tmap.nodes, ((0, 1), (2, 3), (3, 4)))
    with pytest.raises(NoPathError):
        run_mission(cut, 0, 4, robot, robot, TruthServo(robot))


def test_residual_is_expressed_along_the_reference_heading():
    tmap = line_map()  # node 1's true pose (1.22, -0.01), heading 0.003 rad
    view = 3  # pan 90°: the reference heading points north
    ref_heading = 0.003 + math.pi / 2
    # 5 cm ahead along the reference heading, 2 cm to its left, turned 0.01 rad
    ahead, left = np.array([math.cos(ref_heading), math.sin(ref_heading)]), None
    left = np.array([-ahead[1], ahead[0]])
    p = np.array([1.22, -0.01]) + 0.05 * ahead + 0.02 * left
    dx, dy, dth = residual(tmap, Pose2D(p[0], p[1], ref_heading + 0.01), 1, view)
    assert dx == pytest.approx(0.05) and dy == pytest.approx(0.02) and dth == pytest.approx(0.01)


def test_dead_reckoning_stops_the_standoff_short_of_the_next_node():
    from shared.method.navigation import dead_reckon

    tmap = line_map()
    a, b = tmap.node(0), tmap.node(1)
    robot = Robot(a.pose)  # on the believed pose of node 0, heading east
    sent = dead_reckon(robot, a, b, 0, NavigationParams(approach_standoff_m=0.3))
    assert sent == math.ceil(0.9 / 0.04)
    p = robot.base.true_pose
    assert p.x_m == pytest.approx(0.9, abs=1e-9) and p.y_m == pytest.approx(0.0, abs=1e-9)
    # a standoff beyond the hop never drives backwards, and None is the paper's pure servoing
    assert dead_reckon(robot, a, b, 0, NavigationParams(approach_standoff_m=2.0)) == 0
    assert dead_reckon(robot, a, b, 0, NavigationParams(approach_standoff_m=None)) == 0


def rotated_map(drift_deg: float, n=3, spacing_m=1.2):
    """A line map whose believed poses are the true ones turned by `drift_deg` about the
    origin (the exploration's odometry drifted in heading)."""
    empty = np.zeros((0, 2, 3), np.float32)
    d = math.radians(drift_deg)
    c, s = math.cos(d), math.sin(d)
    nodes = tuple(
        Node(k, Pose2D(c * k * spacing_m, s * k * spacing_m, d), Pose2D(k * spacing_m, 0.0, 0.0),
             tuple(StereoModel(empty, v * math.pi / 6) for v in range(12)))
        for k in range(n)
    )
    return TopologicalMap(nodes, tuple((k, k + 1) for k in range(n - 1)))


@pytest.mark.parametrize("drift_deg", [0.0, 4.0, -6.0])
def test_turn_and_hop_are_taken_in_the_frame_of_the_map(drift_deg: float) -> None:
    """The compass reads true headings, the map holds drifted ones: the runner measures the
    offset where the robot's map heading is known and turns and drives in the map's frame."""
    tmap = rotated_map(drift_deg)
    robot = Robot(tmap.node(0).true_pose)
    starts = []

    class Recorder(TruthServo):
        def begin(self, node, view):
            starts.append(relative_pose(Pose2D(node.true_pose.x_m, node.true_pose.y_m,
                                               true_view_pose(node, view).theta_rad),
                                        self.robot.base.true_pose))
            super().begin(node, view)

    run_mission(tmap, 0, 2, robot, robot, Recorder(robot),
                params=NavigationParams(turn_tolerance_rad=math.radians(0.1)))
    for rel in starts:  # 0.3 m short of each node, on its axis, facing along it
        assert rel.x_m == pytest.approx(-0.3, abs=2e-3) and abs(rel.y_m) < 2e-3
        assert abs(math.degrees(rel.theta_rad)) < 0.2



def test_without_map_frame_turns_the_robot_turns_by_raw_compass() -> None:
    """The paper's scheme: the map's (drifted) heading taken as a compass heading, so the
    robot ends the turn off by the map's drift."""
    tmap = rotated_map(4.0)
    robot = Robot(tmap.node(0).true_pose)
    errors = []

    class Recorder(TruthServo):
        def begin(self, node, view):
            true_heading = true_view_pose(node, view).theta_rad
            errors.append(math.degrees(math.remainder(
                self.robot.base.true_pose.theta_rad - true_heading, math.tau)))
            super().begin(node, view)

    run_mission(tmap, 0, 2, robot, robot, Recorder(robot),
                params=NavigationParams(turn_tolerance_rad=math.radians(0.1),
                                        approach_standoff_m=None, map_frame_turns=False))
    assert len(errors) == 2
    for err in errors:  # 4 deg of map drift, all of it in the turn
        assert abs(abs(err) - 4.0) < 0.2

def test_a_second_mission_turns_from_the_view_the_first_one_ended_on():
    """After reaching node 1 on its westward model, the robot faces west: the next mission's
    compass-to-map offset must start from that view, not from the node's own heading."""
    tmap = line_map()
    robot = Robot(tmap.node(3).true_pose)

    class Recorder(TruthServo):
        def begin(self, node, view):
            super().begin(node, view)
            self.headings = getattr(self, "headings", [])
            err = math.remainder(robot.base.true_pose.theta_rad - self.ref.theta_rad, math.tau)
            self.headings.append(abs(err))

    first = Recorder(robot)
    out = run_mission(tmap, 3, 1, robot, robot, first)
    assert out[-1].view == 6
    second = Recorder(robot)
    run_mission(tmap, 1, 3, robot, robot, second, start_view=out[-1].view)
    assert max(second.headings) < math.radians(2.0)  # turned to face east before servoing


class StuckServo(TruthServo):
    """A vision loop whose reading says "reached" from as far as `stuck_m` short (a scale
    reading that follows its database entry, world 104 node 18), and servos on the truth
    nearer than that."""

    def __init__(self, robot, stuck_m):
        super().__init__(robot)
        self.stuck_m = stuck_m

    def step(self, scene):
        rel = relative_pose(self.robot.base.true_pose, self.ref)
        out = super().step(scene)
        if rel.x_m > self.stuck_m - 0.02:  # short by about stuck_m: reads as reached
            return LocalStep(0.0, 0.0, 0.0, True)
        return out


def test_a_node_declared_reached_far_short_of_the_standoff_is_doubted_once():
    tmap = line_map(3)
    robot = Robot(tmap.node(0).true_pose)
    servo = StuckServo(robot, stuck_m=0.28)  # "reached" right after the hop, 0.3 m short
    out = run_mission(tmap, 0, 2, robot, robot, servo, truth=truth_of(tmap, robot))
    # each node approached twice: the doubted declaration, then the one that stands
    assert servo.begun == [(1, 0), (1, 0), (2, 0), (2, 0)]
    for a in out:  # the rest of the standoff driven open loop, the truth servo finishing
        assert abs(a.dx_m) < 0.01 and abs(a.dy_m) < 0.01
    # without the doubt the mission ends each node where the reading stopped it
    robot = Robot(tmap.node(0).true_pose)
    servo = StuckServo(robot, stuck_m=0.28)
    out = run_mission(tmap, 0, 2, robot, robot, servo, truth=truth_of(tmap, robot),
                      params=NavigationParams(doubt_short_m=None))
    assert servo.begun == [(1, 0), (2, 0)]
    assert out[0].dx_m == pytest.approx(-0.3, abs=0.02)


def test_a_truly_short_hop_costs_steps_not_the_mission():
    """The previous node's true pose 0.2 m nearer than the map believes: the visual loop
    rightly stops after 0.1 m, is doubted, driven 0.2 m past the node, and comes back."""
    empty = np.zeros((0, 2, 3), np.float32)
    models = tuple(StereoModel(empty, v * math.pi / 6) for v in range(12))
    tmap = TopologicalMap((Node(0, Pose2D(0.0, 0.0, 0.0), Pose2D(0.0, 0.0, 0.0), models),
                           Node(1, Pose2D(1.2, 0.0, 0.0), Pose2D(1.0, 0.0, 0.0), models)),
                          ((0, 1),))
    robot = Robot(tmap.node(0).true_pose)
    servo = TruthServo(robot)
    out = run_mission(tmap, 0, 1, robot, robot, servo, truth=truth_of(tmap, robot))
    assert servo.begun == [(1, 0), (1, 0)]
    assert abs(out[0].dx_m) < 0.01 and abs(out[0].dy_m) < 0.01


def servable_map(n=3, spacing_m=1.2):
    """A line map whose 12 models are all usable (60 segments, 3 m deep): the runner may
    fall back on any of them."""
    seg = np.zeros((60, 2, 3), np.float32)
    seg[..., 2] = 3.0
    nodes = tuple(
        Node(k, Pose2D(k * spacing_m, 0.0, 0.0), Pose2D(k * spacing_m, 0.0, 0.0),
             tuple(StereoModel(seg, v * math.pi / 6) for v in range(12)))
        for k in range(n)
    )
    return TopologicalMap(nodes, tuple((k, k + 1) for k in range(n - 1)))


class WeakViewServo(TruthServo):
    """A vision loop that cannot place the node on the views in `weak`: it wanders (forward,
    sideways and turning, as loops acting on biased readings do) and never declares the node
    reached; on any other view it servos on the truth. Records, at each `begin`, the robot's
    pose relative to the view's pose."""

    def __init__(self, robot, weak):
        super().__init__(robot)
        self.weak = set(weak)
        self.starts = []
        self.steps = 0

    def begin(self, node, view):
        super().begin(node, view)
        self.view = (node.id, view)
        self.starts.append(relative_pose(self.ref, self.robot.base.true_pose))

    def step(self, scene):
        self.steps += 1
        if self.view in self.weak:
            return LocalStep(0.02, -0.01, 0.004, False)
        return super().step(scene)


def test_a_view_that_is_never_reached_is_given_up_for_the_next_best_one():
    """Node 1's best-aligned view (0) cannot be servoed on: after `view_patience_steps` the
    robot turns to the next usable view (30 deg off), is driven by its own odometry from
    where the wandering left it to that view's standoff, and reaches the node there."""
    tmap = servable_map()
    robot = Robot(tmap.node(0).true_pose)
    servo = WeakViewServo(robot, weak={(1, 0)})
    params = NavigationParams(turn_tolerance_rad=math.radians(0.1))
    out = run_mission(tmap, 0, 2, robot, robot, servo, truth=truth_of(tmap, robot),
                      params=params)
    assert [b for b in servo.begun if b[0] == 1][:2] == [(1, 0), (1, 1)]
    assert out[0].node == 1 and out[0].view == 1
    assert out[0].steps > params.view_patience_steps
    assert abs(out[0].dx_m) < 0.01 and abs(out[0].dy_m) < 0.01
    # the wandering took the robot 0.4 m forward, 0.2 m aside and 4.6 deg turned; the
    # fallback starts on view 1's axis, 0.3 m short, facing it
    rel = servo.starts[1]
    assert rel.x_m == pytest.approx(-0.3, abs=0.01) and abs(rel.y_m) < 0.01
    assert abs(math.degrees(rel.theta_rad)) < 0.2
    assert out[1].view == 0  # node 2's best view is fine: no fallback there


def test_without_view_patience_one_weak_view_fails_the_node():
    """The paper's scheme (view_patience_steps None): the best-aligned view is the only one,
    and the node is not reached within its budget."""
    tmap = servable_map()
    robot = Robot(tmap.node(0).true_pose)
    servo = WeakViewServo(robot, weak={(1, 0)})
    with pytest.raises(NodeNotReached, match="within 600 control steps"):
        run_mission(tmap, 0, 2, robot, robot, servo,
                    params=NavigationParams(view_patience_steps=None))
    assert servo.begun == [(1, 0)] and servo.steps == 600


def test_a_node_whose_every_view_is_weak_fails_within_its_budget():
    """Fallbacks share the node's `max_steps_per_node`: 600 steps over three views, then
    NodeNotReached with the node and the node the robot came from."""
    tmap = servable_map()
    robot = Robot(tmap.node(0).true_pose)
    servo = WeakViewServo(robot, weak={(1, v) for v in range(12)})
    with pytest.raises(NodeNotReached, match="within 600 control steps") as e:
        run_mission(tmap, 0, 2, robot, robot, servo)
    assert (e.value.node, e.value.from_node) == (1, 0)
    assert servo.steps == 600
    assert [v for _, v in servo.begun] == [0, 1, 11]


def test_the_fallback_view_is_the_next_usable_one_best_aligned():
    """Views too poor to servo on (view 1: 10 segments) are never fallen back on; among the
    usable ones the best aligned with the travel direction comes first."""
    from shared.method.navigation import next_reference_view

    tmap = servable_map()
    poor = np.zeros((10, 2, 3), np.float32)
    poor[..., 2] = 3.0
    b = tmap.node(1)
    models = list(b.models)
    models[1] = StereoModel(poor, models[1].pan_rad)
    b = Node(b.id, b.pose, b.true_pose, tuple(models))
    params = NavigationParams()
    a = tmap.node(0)
    assert next_reference_view(a, b, [0], params) == 11
    assert next_reference_view(a, b, [0, 11], params) in (2, 10)  # 60 deg off, either side
    assert next_reference_view(a, b, [k for k in range(12) if k != 1], params) is None
