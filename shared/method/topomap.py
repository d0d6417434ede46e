"""The topological map (paper §3.1) and its versioned file format.

A map is a graph of nodes at distinct places. Each node holds 12 3D stereo edge models, one
per head pan direction, as segments in the capture camera frame (m). Node poses are what the
robot believed during exploration: what the robot knows. The true capture poses belong to the
simulator (DESIGN §9): the map file never holds them; the simulator keeps them in a sidecar
(`shared.sim.capture_truth`) and attaches them to the nodes it loads, for evaluation only. The
method never reads them.

File format (`.snmap`): a zip archive written by `numpy.savez_compressed` holding a JSON
header (`header`, with `format` and `version`) and plain arrays; loading never unpickles.
Anything that does not parse as this format and version raises :class:`MapFormatError` with a
message a user can act on.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shared.method.geometry import Pose2D

FORMAT_NAME = "stereonav-topological-map"
FORMAT_VERSION = 2
#: versions this code reads: version 1 files also held the true capture poses (ignored here;
#: the simulator reads them as a sidecar would hold them, `shared.sim.capture_truth`)
READABLE_VERSIONS = (1, 2)


class MapFormatError(ValueError):
    """A map file that is missing, truncated, corrupt, or of another format or version."""


@dataclass(frozen=True)
class StereoModel:
    """One 3D stereo edge model: what the head saw in one pan direction at one node."""

    segments_cam_m: np.ndarray  # (N, 2, 3) float32, capture (left) camera frame
    pan_rad: float  # head pan relative to the robot heading at capture

    @property
    def n_segments(self) -> int:
        return int(self.segments_cam_m.shape[0])


@dataclass(frozen=True)
class Node:
    id: int
    pose: Pose2D  # believed (odometry) pose at capture
    #: the true capture pose: None in a map as a robot carries it; the simulator attaches it
    #: from its sidecar for evaluation (`shared.sim.capture_truth`), the method never reads it
    true_pose: Pose2D | None
    models: tuple[StereoModel, ...]

    def view_direction_rad(self, view: int) -> float:
        """World heading (the map's frame) of the optical axis of model `view`."""
        return self.pose.theta_rad + self.models[view].pan_rad

    def usable_view(self, view: int, min_segments: int = 0, min_depth_m: float = 0.0) -> bool:
        """Whether model `view` holds enough, deep enough structure to servo on."""
        m = self.models[view]
        if m.n_segments < max(1, min_segments):
            return False
        return bool(np.median(m.segments_cam_m[..., 2]) >= min_depth_m)

    def best_aligned_view(self, direction_rad: float, *, min_segments: int = 0,
                          min_depth_m: float = 0.0) -> int:
        """The model whose view direction is closest to `direction_rad` (paper §3.3).

        With `min_segments` / `min_depth_m`, only models that pass :meth:`usable_view`
        compete (a model facing a wall a metre away cannot be approached by its scale); if
        none passes, the best-aligned model of all.
        """
        dirs = np.array([self.view_direction_rad(k) for k in range(len(self.models))])
        diff = np.abs(np.angle(np.exp(1j * (dirs - direction_rad))))
        usable = np.array([self.usable_view(k, min_segments, min_depth_m)
                           for k in range(len(self.models))])
        if (min_segments > 0 or min_depth_m > 0.0) and usable.any():
            diff = np.where(usable, diff, np.inf)
        return int(np.argmin(diff))


@dataclass(frozen=True)
class TopologicalMap:
    nodes: tuple[Node, ...]
    edges: tuple[tuple[int, int], ...]
    meta: dict = field(default_factory=dict)  # world_seed, profile, world_segments, bounds_m...

    def node(self, node_id: int) -> Node:
        if not 0 <= node_id < len(self.nodes) or self.nodes[node_id].id != node_id:
            raise KeyError(f"unknown node {node_id}")
        return self.nodes[node_id]

    @property
    def models_per_node(self) -> int:
        return len(self.nodes[0].models) if self.nodes else 0

    def positions_m(self) -> dict[int, tuple[float, float]]:
        return {n.id: (n.pose.x_m, n.pose.y_m) for n in self.nodes}

    def adjacency(self) -> dict[int, list[int]]:
        from shared.method.astar import adjacency

        return adjacency(self.edges, nodes=(n.id for n in self.nodes))

    def plan(self, start: int, goal: int,
             blocked_edges: Iterable[tuple[int, int]] = ()) -> list[int]:
        """A* path with the fewest nodes, around `blocked_edges` (raises KeyError /
        astar.NoPathError)."""
        from shared.method.astar import astar

        return astar(self.adjacency(), start, goal, self.positions_m(), blocked_edges)

    def summary(self) -> dict:
        return {
            "segments": int(self.meta.get("world_segments", 0)),
            "bounds_m": list(self.meta.get("bounds_m", [0.0, 0.0, 0.0])),
            "nodes": len(self.nodes),
            "models_per_node": self.models_per_node,
            "edges": len(self.edges),
            "model_segments_total": sum(m.n_segments for n in self.nodes for m in n.models),
            "world_seed": self.meta.get("world_seed"),
            "profile": self.meta.get("profile"),
            "format_version": FORMAT_VERSION,
        }


def save_map(tmap: TopologicalMap, path: str | Path) -> None:
    """Write `tmap` atomically (a temporary file renamed into place)."""
    write_atomic(Path(path), map_to_bytes(tmap))


def write_atomic(path: Path, data: bytes) -> None:
    """`data` into `path` by a temporary file renamed into place (never half written)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # a temporary name of its own: two processes building the same cached map at once (two
    # evaluations, a planner) must not write into one another's file
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def map_to_bytes(tmap: TopologicalMap) -> bytes:
    """`tmap` in the map file format (what :func:`save_map` writes)."""
    models = [m for n in tmap.nodes for m in n.models]
    counts = np.array([m.n_segments for m in models], dtype=np.int64)
    header = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "meta": tmap.meta,
              "models_per_node": tmap.models_per_node}
    arrays: dict[str, np.ndarray] = {
        "header": np.frombuffer(json.dumps(header).encode(), dtype=np.uint8),
        "node_ids": np.array([n.id for n in tmap.nodes], dtype=np.int64),
        "node_pose": np.array([n.pose.as_array() for n in tmap.nodes]).reshape(-1, 3),
        "model_pan_rad": np.array([m.pan_rad for m in models], dtype=np.float64),
        "model_counts": counts,
        "model_segments": (np.concatenate([m.segments_cam_m for m in models]).astype(np.float32)
                           if models else np.zeros((0, 2, 3), np.float32)),
        "edges": np.array(tmap.edges, dtype=np.int64).reshape(-1, 2),
    }
    out = io.BytesIO()
    np.savez_compressed(out, **arrays)  # type: ignore[arg-type]  # numpy stub: allow_pickle kw
    return out.getvalue()


def load_map(path: str | Path) -> TopologicalMap:
    """Read a map written by :func:`save_map`; raises MapFormatError on anything else."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise MapFormatError(f"cannot read map file {path}: {e.strerror or e}") from None
    return map_from_bytes(raw, str(path))


def map_from_bytes(raw: bytes, path: str = "the map") -> TopologicalMap:
    """Parse the map file format (`path` names it in errors); raises MapFormatError."""
    try:
        with np.load(io.BytesIO(raw), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # zip, zlib, npy-header and pickle refusals alike mean "corrupt"
        raise MapFormatError(
            f"{path} is not a stereonav map file (truncated or corrupt: {e})"
        ) from None
    try:
        header = json.loads(arrays["header"].tobytes().decode())
    except (KeyError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise MapFormatError(f"{path} has no readable map header ({e})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise MapFormatError(f"{path} is not a stereonav map file")
    if header.get("version") not in READABLE_VERSIONS:
        raise MapFormatError(
            f"{path} is map format version {header.get('version')}, this stereonav reads "
            f"version {FORMAT_VERSION}: rebuild it with `stereonav map build`"
        )
    try:
        return _from_arrays(arrays, header)
    except (KeyError, ValueError, TypeError, IndexError) as e:
        raise MapFormatError(f"{path} is inconsistent: {e}") from None


def _from_arrays(a: dict[str, np.ndarray], header: dict) -> TopologicalMap:
    ids, pose = a["node_ids"], a["node_pose"]
    counts, segs, pans = a["model_counts"], a["model_segments"], a["model_pan_rad"]
    per_node = int(header["models_per_node"])
    n_nodes = len(ids)
    if pose.shape != (n_nodes, 3):
        raise ValueError("node pose arrays do not match the node count")
    if len(counts) != n_nodes * per_node or len(pans) != len(counts):
        raise ValueError("model tables do not match nodes × models_per_node")
    if segs.ndim != 3 or segs.shape[1:] != (2, 3) or int(counts.sum()) != segs.shape[0]:
        raise ValueError("model segment table does not match its counts")
    if np.any(counts < 0) or not np.all(np.isfinite(segs)):
        raise ValueError("model segments hold negative counts or non-finite values")
    if list(ids) != list(range(n_nodes)):
        raise ValueError("node ids must be 0..n-1 in order")
    edges = a["edges"]
    if edges.ndim != 2 or edges.shape[1] != 2 or (edges.size and
                                                  (edges.min() < 0 or edges.max() >= n_nodes)):
        raise ValueError("edges name nodes that do not exist")
    starts = np.concatenate([[0], np.cumsum(counts)])
    nodes = []
    for i in range(n_nodes):
        models = tuple(
            StereoModel(segs[starts[k]:starts[k + 1]], float(pans[k]))
            for k in range(i * per_node, (i + 1) * per_node)
        )
        nodes.append(Node(int(ids[i]), Pose2D.from_array(pose[i]), None, models))
    return TopologicalMap(
        tuple(nodes), tuple((int(x), int(y)) for x, y in edges), dict(header.get("meta", {}))
    )


def map_fingerprint(tmap: TopologicalMap) -> str:
    """Names the map by its nodes' believed poses (mm, mrad), view counts and edges: a robot's
    stored node means something only on the map it was reached on."""
    nodes = [(n.id, round(n.pose.x_m, 3), round(n.pose.y_m, 3), round(n.pose.theta_rad, 3),
              len(n.models)) for n in tmap.nodes]
    text = json.dumps({"nodes": nodes, "edges": sorted(map(sorted, tmap.edges))})
    return hashlib.sha256(text.encode()).hexdigest()[:16]
