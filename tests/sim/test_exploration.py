"""Exploration into a topological map: the path, the nodes, the models and the edges."""

from __future__ import annotations

import math

import numpy as np

from shared.method.teaching import ExplorationParams, resample_polyline
from shared.method.topomap import TopologicalMap
from shared.sim.exploration import exploration_path, explore
from shared.sim.perturbation import profile


def test_path_stays_in_free_space_and_reaches_every_room(world0):
    path = exploration_path(world0)
    dense = resample_polyline(path, 3000)
    assert all(world0.is_free(p, clearance_m=0.25) for p in dense)
    visited = {world0.room_at(p) for p in dense}
    assert visited >= set(range(len(world0.rooms)))  # the corridor and every room


def test_resample_polyline_is_uniform():
    pts = resample_polyline(np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]]), 8)
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    np.testing.assert_allclose(steps[[0, 1, 2, 4, 5, 6]], 1.0)  # the corner chord is shorter
    np.testing.assert_allclose(pts[[0, -1]], [[0, 0], [3, 4]])


def small_map(world, seed=0) -> TopologicalMap:
    return explore(world, exploration_path(world), profile=profile("paper"), seed=seed,
                   params=ExplorationParams(n_nodes=8, views_per_node=3))


def test_exploration_is_deterministic_per_seed(world0):
    a, b, c = small_map(world0, 0), small_map(world0, 0), small_map(world0, 1)
    for na, nb in zip(a.nodes, b.nodes, strict=True):
        assert na.pose == nb.pose and na.true_pose == nb.true_pose
        for ma, mb in zip(na.models, nb.models, strict=True):
            np.testing.assert_array_equal(ma.segments_cam_m, mb.segments_cam_m)
    assert a.edges == b.edges
    # beliefs follow the plan; the truth is where another seed's actuation noise diverges
    assert any(na.true_pose != nc.true_pose for na, nc in zip(a.nodes, c.nodes, strict=True))


def test_the_teach_run_drives_under_the_robots_own_base_and_its_compass(world0):
    """DESIGN §9: the biased base; with the compass holding the heading the hops between
    neighbouring nodes keep to centimetres, where odometry alone drifts decimetres."""
    from shared.experiments.map_check import check_poses

    def check(heading_reference: str):
        tmap = explore(world0, exploration_path(world0), profile=profile("paper"),
                       params=ExplorationParams(n_nodes=24, views_per_node=1,
                                                heading_reference=heading_reference))
        assert tmap.meta["base_noise"] == "biased"
        assert tmap.meta["teach"]["heading_reference"] == heading_reference
        return check_poses([n.pose for n in tmap.nodes], [n.true_pose for n in tmap.nodes],
                           tmap.edges)

    # 24 nodes, hops of ~3 m: world 0 measured p95 6.9 cm / node max 0.13 m with the
    # compass, 27.7 cm / 3.2 m on odometry alone
    compass, odometry = check("compass"), check("odometry")
    assert compass.hop_error_cm.p95 < 10.0 < odometry.hop_error_cm.p95, (compass, odometry)
    assert compass.node_error_m.max < 0.3 < odometry.node_error_m.max, (compass, odometry)


def test_default_map_shape_and_beliefs(map0, world0):
    s = map0.summary()
    assert s["nodes"] == 72 and s["models_per_node"] == 12
    assert s["segments"] >= 7000 and s["bounds_m"] == [20.0, 15.0, 2.5]
    pans = [m.pan_rad for m in map0.nodes[0].models]
    np.testing.assert_allclose(np.degrees(pans), np.arange(12) * 30.0)
    # node poses are odometry beliefs: close to the truth but drifting from it
    err = np.array([math.hypot(n.pose.x_m - n.true_pose.x_m, n.pose.y_m - n.true_pose.y_m)
                    for n in map0.nodes])
    assert err[0] == 0.0 and 0.005 < err.max() < 0.5
    # most models hold a useful number of 3D segments
    counts = np.array([m.n_segments for n in map0.nodes for m in n.models])
    assert np.median(counts) > 80


def test_edges_consecutive_and_short_with_line_of_sight(map0, world0):
    edges = set(map0.edges)
    assert all((k, k + 1) in edges for k in range(71))
    for a, b in edges:
        if b == a + 1:
            continue
        na, nb = map0.node(a), map0.node(b)
        assert math.hypot(na.pose.x_m - nb.pose.x_m, na.pose.y_m - nb.pose.y_m) < 1.6
        assert world0.line_of_sight((na.true_pose.x_m, na.true_pose.y_m),
                                    (nb.true_pose.x_m, nb.true_pose.y_m))


def test_models_are_metric_reconstructions(map0, world0):
    """Noise aside, a model's 3D segments lie in front of the camera at plausible depths."""
    model = map0.node(10).models[0]
    z = model.segments_cam_m[..., 2]
    assert np.all(z > 0.3) and np.median(z) < 12.0
