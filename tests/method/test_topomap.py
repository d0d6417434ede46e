"""The map file format: round trip, and a clear MapFormatError for everything else."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest

from shared.method.astar import NoPathError
from shared.method.geometry import Pose2D
from shared.method.topomap import (
    FORMAT_VERSION,
    MapFormatError,
    Node,
    StereoModel,
    TopologicalMap,
    load_map,
    save_map,
)


def small_map(n_nodes=5, views=12, seed=3):
    rng = np.random.default_rng(seed)
    nodes = []
    for k in range(n_nodes):
        models = tuple(
            StereoModel(rng.normal(size=(int(rng.integers(0, 30)), 2, 3)).astype(np.float32),
                        float(v * np.pi / 6))
            for v in range(views)
        )
        nodes.append(Node(k, Pose2D(k * 1.2, 0.1 * k, 0.05 * k),
                          Pose2D(k * 1.2 + 0.01, 0.1 * k - 0.02, 0.05 * k + 0.001), models))
    edges = tuple((k, k + 1) for k in range(n_nodes - 1))
    return TopologicalMap(tuple(nodes), edges, {"world_seed": 0, "profile": "paper",
                                                "world_segments": 7100,
                                                "bounds_m": [20.0, 15.0, 2.5]})


def assert_maps_equal(a: TopologicalMap, b: TopologicalMap):
    assert a.edges == b.edges and a.meta == b.meta and len(a.nodes) == len(b.nodes)
    for na, nb in zip(a.nodes, b.nodes, strict=True):
        assert na.id == nb.id and na.pose == nb.pose
        for ma, mb in zip(na.models, nb.models, strict=True):
            assert ma.pan_rad == mb.pan_rad
            assert ma.segments_cam_m.dtype == mb.segments_cam_m.dtype
            np.testing.assert_array_equal(ma.segments_cam_m, mb.segments_cam_m)


def test_round_trip_is_identical(tmp_path):
    tmap = small_map()
    save_map(tmap, tmp_path / "m.snmap")
    back = load_map(tmp_path / "m.snmap")
    assert_maps_equal(tmap, back)
    # the file holds what the robot knows: no true pose (the simulator's sidecar has them)
    assert all(n.true_pose is None for n in back.nodes)
    with np.load(tmp_path / "m.snmap") as z:
        assert not any("true" in k for k in z.files)
    save_map(back, tmp_path / "m2.snmap")
    assert_maps_equal(back, load_map(tmp_path / "m2.snmap"))


def test_summary_fields():
    s = small_map().summary()
    assert s["nodes"] == 5 and s["models_per_node"] == 12 and s["edges"] == 4
    assert s["segments"] == 7100 and s["bounds_m"] == [20.0, 15.0, 2.5]


@pytest.mark.parametrize("cut", [0.1, 0.5, 0.9, 0.999])
def test_truncated_file_is_a_clear_error(tmp_path, cut):
    save_map(small_map(), tmp_path / "m.snmap")
    raw = (tmp_path / "m.snmap").read_bytes()
    (tmp_path / "t.snmap").write_bytes(raw[: int(len(raw) * cut)])
    with pytest.raises(MapFormatError, match="not a stereonav map|corrupt|truncated"):
        load_map(tmp_path / "t.snmap")


def test_corrupted_bytes_are_a_clear_error(tmp_path):
    save_map(small_map(), tmp_path / "m.snmap")
    raw = bytearray((tmp_path / "m.snmap").read_bytes())
    rng = np.random.default_rng(0)
    refused = 0
    for _ in range(20):
        bad = bytearray(raw)
        pos = rng.integers(0, len(bad), size=8)
        for p in pos:
            bad[p] ^= 0xFF
        (tmp_path / "c.snmap").write_bytes(bytes(bad))
        try:
            back = load_map(tmp_path / "c.snmap")
        except MapFormatError:
            refused += 1
        else:  # a flip outside the compressed data (zip comment/padding) may load intact
            assert_maps_equal(small_map(), back)
    assert refused >= 15


def test_not_a_map_and_missing_file(tmp_path):
    (tmp_path / "x.snmap").write_text("hello")
    with pytest.raises(MapFormatError):
        load_map(tmp_path / "x.snmap")
    with pytest.raises(MapFormatError, match="cannot read"):
        load_map(tmp_path / "missing.snmap")


def _rewrite_header(path, out, change):
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(arrays["header"].tobytes())
    change(header)
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez_compressed(out, **arrays)


def test_other_version_is_refused_with_advice(tmp_path):
    save_map(small_map(), tmp_path / "m.snmap")
    _rewrite_header(tmp_path / "m.snmap", tmp_path / "v.npz",
                    lambda h: h.update(version=FORMAT_VERSION + 1))
    with pytest.raises(MapFormatError, match="version .* rebuild"):
        load_map(tmp_path / "v.npz")


def test_inconsistent_tables_are_refused(tmp_path):
    save_map(small_map(), tmp_path / "m.snmap")
    _rewrite_header(tmp_path / "m.snmap", tmp_path / "i.npz",
                    lambda h: h.update(models_per_node=7))
    with pytest.raises(MapFormatError, match="inconsistent"):
        load_map(tmp_path / "i.npz")


def test_a_pickle_inside_is_never_loaded(tmp_path):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("header.npy", b"\x93NUMPY\x01\x00v\x00{'descr': '|O', 'fortran_order': False, 'shape': (1,), }" + b" " * 40 + b"\n" + b"cos\nsystem\n")
    (tmp_path / "p.snmap").write_bytes(buf.getvalue())
    with pytest.raises(MapFormatError):
        load_map(tmp_path / "p.snmap")


def test_plan_and_best_aligned_view():
    tmap = small_map()
    assert tmap.plan(0, 4) == [0, 1, 2, 3, 4]
    with pytest.raises(KeyError):
        tmap.plan(0, 99)
    isolated = TopologicalMap(tmap.nodes, ((0, 1),), tmap.meta)
    with pytest.raises(NoPathError):
        isolated.plan(0, 4)
    node = tmap.node(0)  # heading 0, pans every 30°
    assert node.best_aligned_view(np.deg2rad(62)) == 2
    assert node.best_aligned_view(np.deg2rad(-29)) == 11


def test_best_aligned_view_skips_models_too_poor_to_servo_on():
    rng = np.random.default_rng(0)

    def model(n, depth, pan):
        seg = rng.normal(size=(n, 2, 3)).astype(np.float32)
        seg[..., 2] = depth
        return StereoModel(seg, pan)

    pans = [v * np.pi / 6 for v in range(12)]
    models = tuple(model(100, 5.0, p) for p in pans)
    # the model facing west (pan 180°) sees a wall 1 m away, its neighbour has too few lines
    models = models[:6] + (model(100, 1.0, pans[6]), model(10, 5.0, pans[7])) + models[8:]
    node = Node(0, Pose2D(0, 0, 0), Pose2D(0, 0, 0), models)
    west = np.pi
    assert node.best_aligned_view(west) == 6
    assert node.best_aligned_view(west, min_segments=60, min_depth_m=2.0) == 5
    assert not node.usable_view(6, 60, 2.0) and not node.usable_view(7, 60, 2.0)
    poor = Node(1, Pose2D(0, 0, 0), Pose2D(0, 0, 0), tuple(model(5, 1.0, p) for p in pans))
    assert poor.best_aligned_view(west, min_segments=60, min_depth_m=2.0) == 6  # fallback
