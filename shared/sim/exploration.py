"""Exploring a simulated world (paper §3.1): the teaching of `shared.method.teaching` run
on the simulated base and stereo head, and the predefined path through the world's rooms.

The robot follows a predefined path that covers most of the free space, stopping at
`n_nodes` points spaced uniformly along it. It teaches under its own base (DESIGN §9: the
biased drift, speed scale error and distorted compass it navigates with, doubled under
`double`) and drives by dead reckoning whose heading the compass holds
(`shared.method.compass_dead_reckoning`), so the node poses it stores are its *beliefs*,
drifting from the truth as the base's errors add up; the true capture poses are kept beside
them for evaluation. At each node the head pans through 12 directions and a 3D stereo edge
model is triangulated per direction (sources 1–8).

Edges join consecutive path nodes and nodes within `edge_radius_m` that see each other (the
world's line of sight is the map builder's edge check).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict

import numpy as np

from shared.method.camera import StereoRig, pan_angles_rad
from shared.method.compass_dead_reckoning import CompassDeadReckoning
from shared.method.geometry import Pose2D
from shared.method.ports import DrivenBase
from shared.method.teaching import ExplorationParams, drive_to, map_edges, resample_polyline
from shared.method.topomap import Node, StereoModel, TopologicalMap
from shared.sim.base import BaseParams, HolonomicBase
from shared.sim.capture_truth import true_pose_of
from shared.sim.image_head import capture_model_images, check_sensor
from shared.sim.perturbation import PerturbationProfile, true_rig
from shared.sim.perturbation import profile as perturbation_profile
from shared.sim.stereo_head import capture_model
from shared.sim.world import World


def explore(
    world: World,
    path_m: np.ndarray,
    *,
    profile: PerturbationProfile | None = None,
    nominal_rig: StereoRig | None = None,
    params: ExplorationParams | None = None,
    base_params: BaseParams | None = None,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
    map_nodes: Callable[..., list] | None = None,
    sensor: str = "lines",
) -> TopologicalMap:
    """Build the topological map of `world` by driving `path_m` (P, 2).

    `base_params`: the robot's base (default: the profile's, DESIGN §3's biased model).
    `map_nodes(fn, args_list)` may run the per-node model capture in parallel (it must
    return results in order); by default it runs serially. `progress(done, total)` is
    called after each node's models are captured. `sensor`: the head's mode (``images``:
    models from rendered pairs through the front end, :mod:`shared.sim.image_head`).
    """
    params = params or ExplorationParams()
    profile = profile or perturbation_profile("paper")
    nominal_rig = nominal_rig or StereoRig()
    rig = true_rig(nominal_rig, profile)
    stops = resample_polyline(path_m, params.n_nodes)

    # step 1: drive the path by dead reckoning; note belief and truth at every stop
    start_heading = math.atan2(*(stops[1] - stops[0])[::-1])
    base = HolonomicBase(np.random.default_rng([seed, 1]),
                         base_params or BaseParams.for_profile(profile.name),
                         Pose2D(float(stops[0, 0]), float(stops[0, 1]), start_heading),
                         world_seed=int(world.seed))
    compass = (CompassDeadReckoning(base, base.odometry)
               if params.heading_reference == "compass" else None)
    driver: DrivenBase = compass or base

    def settle() -> Pose2D:  # at a stop: the belief the node is stored with
        return compass.settle() if compass is not None else base.odometry

    believed, truth = [settle()], [base.true_pose]
    for k in range(1, len(stops)):
        here = driver.odometry
        heading = math.atan2(*(stops[k] - np.array([here.x_m, here.y_m]))[::-1])
        drive_to(driver, stops[k], heading, params.arrive_tol_m)
        believed.append(settle())
        truth.append(base.true_pose)

    # step 2: 12 stereo models per node, each node with its own random stream
    pans = pan_angles_rad(params.views_per_node)
    jobs = [(world, rig, nominal_rig, truth[k], pans, profile, (seed, 2, k), check_sensor(sensor))
            for k in range(len(stops))]
    run = map_nodes or (lambda fn, args: [fn(*a) for a in args])
    models: list[tuple[StereoModel, ...]] = []
    for done, result in enumerate(run(_capture_node, jobs), start=1):
        models.append(result)
        if progress:
            progress(done, len(jobs))

    tmap = assemble_map(world, believed, truth, models, profile_name=profile.name,
                        edge_radius_m=params.edge_radius_m, seed=seed)
    tmap.meta.update(teach_meta(base.params, params))
    tmap.meta["sensor"] = sensor
    return tmap


def teach_meta(base_params: BaseParams, params: ExplorationParams) -> dict:
    """What a map records of how it was taught: the base model and the exploration's
    settings (the map cache's key names them too)."""
    return {"base_noise": base_params.noise_model, "teach": asdict(params)}


def assemble_map(world: World, believed: Sequence[Pose2D], truth: Sequence[Pose2D],
                 models: Sequence[tuple[StereoModel, ...]], *, profile_name: str,
                 edge_radius_m: float, seed: int) -> TopologicalMap:
    """The map of the simulator's exploration: node k believed at `believed[k]` (the robot's
    belief), truly at `truth[k]` (kept on the nodes for the truth sidecar), with `models[k]`;
    edges and provenance as :func:`explore` gives them."""
    nodes = tuple(Node(k, believed[k], truth[k], tuple(models[k])) for k in range(len(believed)))
    # the simulator knows where the nodes truly are: a line of sight between them
    edges = map_edges(nodes, edge_radius_m, lambda a, b: world.line_of_sight(
        (true_pose_of(a).x_m, true_pose_of(a).y_m), (true_pose_of(b).x_m, true_pose_of(b).y_m)))
    meta = {
        "world_seed": int(world.seed),
        "profile": profile_name,
        "world_segments": int(len(world.segments)),
        "bounds_m": [float(v) for v in world.bounds_m],
        "explore_seed": int(seed),
    }
    return TopologicalMap(nodes, edges, meta)


def _capture_node(world, rig, nominal_rig, pose, pans, profile, seed_key, sensor="lines"):
    rng = np.random.default_rng(list(seed_key))
    if sensor == "images":
        return tuple(capture_model_images(world, rig, nominal_rig, pose, float(p), rng)
                     for p in pans)
    return tuple(capture_model(world, rig, nominal_rig, pose, float(p), profile, rng)
                 for p in pans)


def exploration_path(world: World, door_offset_m: float = 1.5, before_door_m: float = 0.5,
                     inside_m: float = 0.8) -> np.ndarray:
    """The predefined path (P, 2): east along the corridor, into every room and back.

    The robot starts at the corridor's west end and walks its centre line. At each doorway
    (west to east) it leaves the centre line `door_offset_m` before the door for a point
    `before_door_m` in front of it, passes the doorway's centre, stops `inside_m` inside the
    room and walks to the room's centre; it returns the same way and rejoins the centre line
    `door_offset_m` past the door. Entering and leaving the corridor on a diagonal keeps
    depth ahead of the camera (a node whose forward model faces a wall 1 m away is hard to
    approach by its scale). Doors between two rooms are left to the graph's short edges.
    """
    corridor = world.rooms[0]
    yc = float(corridor.centre_m[1])
    x0, x1 = corridor.x_min_m + 0.8, corridor.x_max_m - 0.8
    points: list[tuple[float, float]] = [(x0, yc)]
    doors = sorted((d for d in world.doors if 0 in d.rooms), key=lambda d: d.x_m)
    for door in doors:
        room = world.rooms[door.rooms[0] if door.rooms[1] == 0 else door.rooms[1]]
        # unit vector across the wall from the corridor into the room
        into = np.array([math.cos(door.normal_rad), math.sin(door.normal_rad)])
        if door.rooms[1] == 0:
            into = -into
        centre = np.array([door.x_m, door.y_m])
        enter = (max(x0, door.x_m - door_offset_m), yc)
        leave = (min(x1, door.x_m + door_offset_m), yc)
        before = tuple(centre - before_door_m * into)
        inside = tuple(centre + inside_m * into)
        points += [enter, before, tuple(centre), inside, tuple(room.centre_m), inside,
                   tuple(centre), before, leave]
    points.append((x1, yc))
    return np.array(points, dtype=np.float64)
