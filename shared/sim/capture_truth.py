"""The true capture poses of a map's nodes: the simulator's, never the map's (DESIGN §9).

A robot knows where it believed it was at each node, not where it truly was; the map file
holds only that belief. The simulator knows the truth, and the evaluation needs it (Table 1's
residuals, relocalisation's "within 10 cm", `stereonav map check`). It is kept beside the map
in a sidecar, `<map file>.truth.json`, written by the simulator's map building and read only
by the simulator and the experiments. A map loaded without its sidecar loads and navigates;
it just has no residuals.

Version 1 map files held the true poses themselves: :func:`load_truth` reads them from such a
file when it has no sidecar (the method's loader ignores them).
"""

from __future__ import annotations

import dataclasses
import io
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from shared.method.geometry import Pose2D, relative_pose
from shared.method.ports import Residuals
from shared.method.topomap import Node, TopologicalMap, write_atomic

FORMAT_NAME = "stereonav-capture-truth"
FORMAT_VERSION = 1


class TruthFormatError(ValueError):
    """A truth sidecar that does not parse, or does not match its map."""


def truth_path(map_path: str | Path) -> Path:
    """Where the sidecar of the map file `map_path` lives."""
    p = Path(map_path)
    return p.with_name(p.name + ".truth.json")


def true_pose_of(node: Node) -> Pose2D:
    """The node's true capture pose; raises LookupError on a map loaded without its truth."""
    if node.true_pose is None:
        raise LookupError(f"node {node.id} has no true capture pose (the map was loaded "
                          "without its truth sidecar)")
    return node.true_pose


def has_truth(tmap: TopologicalMap) -> bool:
    return bool(tmap.nodes) and all(n.true_pose is not None for n in tmap.nodes)


def true_view_pose(node: Node, view: int) -> Pose2D:
    """The true capture position with the true heading of model `view`'s optical axis."""
    t = true_pose_of(node)
    return Pose2D(t.x_m, t.y_m, t.theta_rad + node.models[view].pan_rad)


def residual(tmap: TopologicalMap, true_pose: Pose2D, node_id: int,
             view: int) -> tuple[float, float, float]:
    """Table 1's residual (DESIGN §4): the robot's true pose against the node's true capture
    pose, the heading being the reference model's true view direction. (dx_m, dy_m,
    dtheta_rad), dx along that heading."""
    rel = relative_pose(true_view_pose(tmap.node(node_id), view), true_pose)
    return rel.x_m, rel.y_m, rel.theta_rad


def residual_probe(tmap: TopologicalMap, robot_truth: Callable[[], Pose2D]) -> Residuals | None:
    """The method's residual port for `tmap` and the robot's true pose; None when the map
    has no truth (no residuals, the mission still runs)."""
    if not has_truth(tmap):
        return None

    def probe(node_id: int, view: int) -> tuple[float, float, float]:
        return residual(tmap, robot_truth(), node_id, view)
    return probe


def attach_truth(tmap: TopologicalMap, poses: Sequence[Pose2D] | None) -> TopologicalMap:
    """`tmap` with the true capture poses on its nodes (unchanged with None)."""
    if poses is None:
        return tmap
    if len(poses) != len(tmap.nodes):
        raise TruthFormatError(f"the truth holds {len(poses)} nodes, the map "
                               f"{len(tmap.nodes)}")
    nodes = tuple(dataclasses.replace(n, true_pose=p) for n, p in zip(tmap.nodes, poses,
                                                                       strict=True))
    return dataclasses.replace(tmap, nodes=nodes, meta=dict(tmap.meta))


def truth_to_bytes(tmap: TopologicalMap) -> bytes:
    poses = [list(true_pose_of(n).as_array()) for n in tmap.nodes]
    body = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "nodes": len(poses),
            "true_pose": poses}
    return json.dumps(body).encode()


def save_truth(tmap: TopologicalMap, map_path: str | Path) -> None:
    """The sidecar of the map file `map_path` (atomically); when `tmap` has no truth, none
    (an old sidecar there would belong to another map)."""
    if has_truth(tmap):
        write_atomic(truth_path(map_path), truth_to_bytes(tmap))
    else:
        truth_path(map_path).unlink(missing_ok=True)


def truth_from_bytes(raw: bytes, what: str = "the truth sidecar") -> tuple[Pose2D, ...]:
    try:
        body = json.loads(raw.decode())
        if not isinstance(body, dict) or body.get("format") != FORMAT_NAME:
            raise TruthFormatError(f"{what} is not a stereonav capture truth")
        if body.get("version") != FORMAT_VERSION:
            raise TruthFormatError(f"{what} is version {body.get('version')}, this stereonav "
                                   f"reads version {FORMAT_VERSION}")
        arr = np.asarray(body["true_pose"], np.float64).reshape(-1, 3)
        if len(arr) != int(body["nodes"]) or not np.all(np.isfinite(arr)):
            raise TruthFormatError(f"{what} is inconsistent")
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        if isinstance(e, TruthFormatError):
            raise
        raise TruthFormatError(f"{what} does not parse: {e}") from None
    return tuple(Pose2D.from_array(p) for p in arr)


def load_truth(map_path: str | Path) -> tuple[Pose2D, ...] | None:
    """The true capture poses of the map file `map_path`: its sidecar, or the poses a
    version 1 map file held itself; None when there are none. Raises TruthFormatError on a
    sidecar that does not parse."""
    side = truth_path(map_path)
    if side.exists():
        return truth_from_bytes(side.read_bytes(), str(side))
    return _version1_truth(Path(map_path))


def _version1_truth(path: Path) -> tuple[Pose2D, ...] | None:
    try:
        with np.load(io.BytesIO(path.read_bytes()), allow_pickle=False) as z:
            if "node_true_pose" not in z.files:
                return None
            arr = np.asarray(z["node_true_pose"], np.float64).reshape(-1, 3)
    except Exception:  # the map's own loader reports a corrupt file; no truth here
        return None
    if not np.all(np.isfinite(arr)):
        return None
    return tuple(Pose2D.from_array(p) for p in arr)

