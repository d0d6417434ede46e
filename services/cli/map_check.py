"""`stereonav map check`: a taught map against the simulator's truth (DESIGN §9)."""

from __future__ import annotations

import json
from pathlib import Path

from shared.experiments.map_check import MapCheck, check_poses
from shared.method.topomap import TopologicalMap
from shared.sim.capture_truth import true_pose_of


def check_map(tmap: TopologicalMap) -> MapCheck:
    """The map's believed node poses against the true capture poses, over its edges."""
    return check_poses([n.pose for n in tmap.nodes], [true_pose_of(n) for n in tmap.nodes],
                       tmap.edges)


def report(check: MapCheck, tmap: TopologicalMap, command_line: str) -> dict:
    """The JSON document: the two figures, the map's provenance and the command."""
    meta = {k: tmap.meta.get(k) for k in ("world_seed", "profile", "base_noise", "teach")
            if k in tmap.meta}
    return {**check.as_dict(), "map": meta, "command": command_line}


def write_json(path: Path, doc: dict) -> None:
    path.write_text(json.dumps(doc, indent=2) + "\n")
