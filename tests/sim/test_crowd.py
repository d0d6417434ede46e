"""People and other robots in view (DESIGN §7): where people walk, how fast, what they hide."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.method.camera import StereoRig, camera_pose
from shared.method.geometry import Pose2D
from shared.sim.crowd import (
    PERSON,
    PERSON_SIZE_M,
    ROBOT,
    Crowd,
    merge,
    place,
    with_obstacles,
)
from shared.sim.perturbation import profile as perturbation_profile
from shared.sim.profiles import sim_profile
from shared.sim.render import render_view
from shared.sim.robot import SimulatedRobot
from shared.sim.world import World


@pytest.fixture(scope="module")
def crowd(world0: World) -> Crowd:
    return Crowd(world0, seed=3)


def box_corners(p: Pose2D, depth_m: float, width_m: float) -> np.ndarray:
    c, s = math.cos(p.theta_rad), math.sin(p.theta_rad)
    local = np.array([[sx * depth_m / 2, sy * width_m / 2] for sx in (-1, 1) for sy in (-1, 1)])
    return local @ np.array([[c, s], [-s, c]]) + [p.x_m, p.y_m]


def test_people_never_walk_through_walls_or_furniture(world0: World, crowd: Crowd):
    assert len(crowd) == 6
    visited = []
    for t in np.arange(0.0, 400.0, 0.5):
        for p in crowd.people_at(float(t)):
            visited.append((p.x_m, p.y_m))
            for corner in box_corners(p, *PERSON_SIZE_M[:2]):
                assert world0.is_free(corner), f"a person's box in a wall at t={t}: {p}"
    # they walk through much of the space, not up and down one corridor
    visited = np.array(visited)
    rooms = {world0.room_at(v) for v in visited[::50]}
    assert len(rooms) >= 4
    assert np.ptp(visited[:, 0]) > 10.0 and np.ptp(visited[:, 1]) > 5.0


def test_people_walk_at_the_stated_speeds(crowd: Crowd):
    dt = 0.1
    speeds, chord = [], []
    prev = crowd.people_at(0.0)
    for t in np.arange(dt, 300.0, dt):
        now = crowd.people_at(float(t))
        speeds += crowd.speeds_at(float(t))
        chord += [math.hypot(a.x_m - b.x_m, a.y_m - b.y_m) / dt for a, b in zip(prev, now, strict=True)]
        prev = now
    speeds, chord = np.array(speeds), np.array(chord)
    assert speeds.min() >= 0.5 and speeds.max() <= 1.2
    assert np.ptp(speeds) > 0.3  # each walk draws its own speed
    # a chord over 0.1 s is the walking speed, shorter only where the path turns
    assert chord.max() <= 1.2 + 1e-9
    assert np.mean(np.abs(chord - speeds) < 1e-6) > 0.9
    assert chord.min() > 0.0  # nobody stands still


def test_a_crowd_is_a_function_of_time(world0: World):
    a, b = Crowd(world0, seed=5), Crowd(world0, seed=5)
    late = b.people_at(200.0)  # b asked out of order
    assert a.people_at(3.0) == b.people_at(3.0)
    assert a.people_at(200.0) == late
    assert Crowd(world0, seed=6).people_at(3.0) != a.people_at(3.0)


def wall_world() -> World:
    """A wall 6 m ahead (x = 6) with a grid of edges on it, and its face."""
    segs = [[[6.0, y, 0.0], [6.0, y, 2.5]] for y in np.arange(-3.0, 3.01, 0.25)]
    segs += [[[6.0, -3.0, z], [6.0, 3.0, z]] for z in np.arange(0.2, 2.5, 0.3)]
    face = [[[6.0, -3.0, 0.0], [6.0, 3.0, 0.0], [6.0, 3.0, 2.5], [6.0, -3.0, 2.5]]]
    return World.from_arrays(np.array(segs), np.array(face), np.array([[-1.0, 0.0, 0.0]]))


def test_a_person_hides_the_wall_behind_and_adds_edges():
    world = wall_world()
    rig = StereoRig()
    cam = camera_pose(Pose2D(0.0, 0.0, 0.0), rig)
    empty = render_view(world, rig, cam)
    person = place(PERSON, [Pose2D(2.0, 0.0, 0.0)])  # walking away, 0.5 m wide
    seen = render_view(with_obstacles(world, person), rig, cam)
    mine = seen.source_index >= len(world.segments)
    # its back: two sides, the top, waist and shoulder rings, the leg split (the bottom edge
    # is below the image)
    assert mine.sum() == 6
    # the person spans about u in 320 +- 500 * 0.25 / 2: nothing of the wall shows there
    # (clipped to 5 px inside, so pieces ending on the silhouette do not count)
    wall = seen.lines_px[~mine]
    mid_u = (wall[:, 0] + wall[:, 2]) / 2
    behind = np.abs(mid_u - 320.0) < 500 * 0.25 / 2.0 - 5.0
    mid_v = (wall[:, 1] + wall[:, 3]) / 2
    low = mid_v > 240.0 - 500 * 0.5 / 2.0 + 5.0  # below the person's head
    assert not np.any(behind & low)
    assert np.any(np.abs((empty.lines_px[:, 0] + empty.lines_px[:, 2]) / 2 - 320.0) < 50.0)
    assert len(seen) != len(empty)
    # with nobody there the world is the world
    assert with_obstacles(world, merge()) is world


def test_other_robots_appear_at_their_true_poses():
    world = wall_world()
    others = [Pose2D(2.5, 0.0, 0.3)]
    robot = SimulatedRobot(world, Pose2D(0.0, 0.0, 0.0), perturbation_profile("none"),
                           np.random.default_rng(0), others=lambda: others)
    with_robot = robot.scene_world()
    assert len(with_robot.segments) == len(world.segments) + len(ROBOT.segments)
    box = with_robot.segments[len(world.segments):]
    assert np.allclose(box[..., :2].reshape(-1, 2).mean(0), [2.5, 0.0], atol=1e-9)
    assert box[..., 2].max() == pytest.approx(0.6)
    lines = robot.capture()
    assert len(lines) > 0
    # the box is below the camera (0.6 m vs 1.2 m): its top edges show below the horizon
    cam = camera_pose(Pose2D(0.0, 0.0, 0.0), robot.rig)
    seen = render_view(with_robot, robot.rig, cam)
    mine = seen.lines_px[seen.source_index >= len(world.segments)]
    assert len(mine) >= 4 and np.all(mine[:, [1, 3]] > 240.0)


def test_the_crowded_scene_moves_with_simulated_time(world0: World):
    node_pose = Pose2D(10.0, 7.5, 0.0)
    robot = SimulatedRobot(world0, node_pose, perturbation_profile("paper"),
                           np.random.default_rng(1), crowd=Crowd(world0, seed=1))
    first = robot.scene_world().segments[len(world0.segments):].copy()
    for _ in range(10):  # one second
        robot.command(0.0, 0.0, 0.0)
    later = robot.scene_world().segments[len(world0.segments):]
    assert first.shape == later.shape == (6 * len(PERSON.segments), 2, 3)
    step = np.linalg.norm(later.mean(1)[:, :2] - first.mean(1)[:, :2], axis=1)
    assert 0.4 < float(np.median(step)) < 1.3  # a second of walking


def test_profile_crowded_is_paper_with_people_and_robots():
    crowded, paper = sim_profile("crowded"), sim_profile("paper")
    assert crowded.perturbation == paper.perturbation and crowded.map_profile == "paper"
    assert (crowded.people, crowded.robots_visible) == (6, True)
    assert (paper.people, paper.robots_visible) == (0, False)
    assert sim_profile("double").base_params().heading_drift_radps == pytest.approx(0.004)
    with pytest.raises(ValueError):
        sim_profile("busy")
