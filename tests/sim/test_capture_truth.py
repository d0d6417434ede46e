"""The true capture poses live in the simulator's sidecar, not in the map (DESIGN §9)."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from shared.method.geometry import Pose2D
from shared.method.topomap import load_map, map_to_bytes
from shared.sim.capture_truth import (
    TruthFormatError,
    load_truth,
    residual,
    true_pose_of,
    truth_path,
)
from shared.sim.mapbuild import load_or_build, save_built
from tests.method.test_topomap import small_map


def test_a_built_map_keeps_its_truth_beside_it_and_the_simulator_reattaches_it(tmp_path):
    tmap = small_map()
    save_built(tmap, tmp_path / "m.snmap")
    assert truth_path(tmp_path / "m.snmap").name == "m.snmap.truth.json"
    robot_view = load_map(tmp_path / "m.snmap")  # the map a robot loads: beliefs only
    assert all(n.true_pose is None for n in robot_view.nodes)
    sim_view = load_or_build(0, map_path=str(tmp_path / "m.snmap"))
    assert [n.true_pose for n in sim_view.nodes] == [n.true_pose for n in tmap.nodes]
    assert [n.pose for n in sim_view.nodes] == [n.pose for n in tmap.nodes]


def test_a_map_without_its_sidecar_loads_without_truth(tmp_path):
    tmap = small_map()
    save_built(tmap, tmp_path / "m.snmap")
    truth_path(tmp_path / "m.snmap").unlink()
    back = load_or_build(0, map_path=str(tmp_path / "m.snmap"))
    assert all(n.true_pose is None for n in back.nodes)
    with pytest.raises(LookupError, match="no true capture pose"):
        true_pose_of(back.node(0))
    # saving a map without truth removes a stale sidecar that would belong to another map
    save_built(tmap, tmp_path / "m.snmap")
    save_built(back, tmp_path / "m.snmap")
    assert not truth_path(tmp_path / "m.snmap").exists()


def _version1_file(tmap) -> bytes:
    """A map file as format version 1 wrote it: the true poses inside."""
    with np.load(io.BytesIO(map_to_bytes(tmap)), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(arrays["header"].tobytes().decode())
    header["version"] = 1
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    arrays["node_true_pose"] = np.array([n.true_pose.as_array() for n in tmap.nodes])
    out = io.BytesIO()
    np.savez_compressed(out, **arrays)
    return out.getvalue()


def test_a_version_1_map_loads_and_its_truth_migrates_to_the_simulator(tmp_path):
    tmap = small_map()
    (tmp_path / "old.snmap").write_bytes(_version1_file(tmap))
    robot_view = load_map(tmp_path / "old.snmap")  # the method ignores the old truth
    assert all(n.true_pose is None for n in robot_view.nodes)
    assert [n.pose for n in robot_view.nodes] == [n.pose for n in tmap.nodes]
    assert load_truth(tmp_path / "old.snmap") == tuple(n.true_pose for n in tmap.nodes)
    sim_view = load_or_build(0, map_path=str(tmp_path / "old.snmap"))
    assert [n.true_pose for n in sim_view.nodes] == [n.true_pose for n in tmap.nodes]


@pytest.mark.parametrize("body", [b"not json", b'{"format": "other"}', b'[1, 2]',
                                  b'{"format": "stereonav-capture-truth", "version": 1, '
                                  b'"nodes": 3, "true_pose": [[0, 0, 0]]}',
                                  b'{"format": "stereonav-capture-truth", "version": 9}'])
def test_a_sidecar_that_does_not_parse_is_a_clear_error(tmp_path, body):
    save_built(small_map(), tmp_path / "m.snmap")
    truth_path(tmp_path / "m.snmap").write_bytes(body)
    with pytest.raises(TruthFormatError, match="truth"):
        load_truth(tmp_path / "m.snmap")
    assert load_map(tmp_path / "m.snmap").nodes  # the map itself is intact


def test_residual_is_read_along_the_true_view_direction():
    tmap = small_map()  # node 2: true pose (2.41, 0.18), heading 0.101 rad
    t = tmap.node(2).true_pose
    heading = t.theta_rad + tmap.node(2).models[3].pan_rad
    ahead = np.array([np.cos(heading), np.sin(heading)])
    p = np.array([t.x_m, t.y_m]) + 0.04 * ahead + 0.01 * np.array([-ahead[1], ahead[0]])
    dx, dy, dth = residual(tmap, Pose2D(p[0], p[1], heading - 0.02), 2, 3)
    assert (dx, dy, dth) == pytest.approx((0.04, 0.01, -0.02))
