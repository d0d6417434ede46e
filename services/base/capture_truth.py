"""The simulator's true capture poses of the map it simulates (DESIGN §9), for evaluation.

The map a robot carries holds only its believed node poses; the truth sidecar beside the map
file (``shared.sim.capture_truth``) is the simulator's. The simulated base reads it (the map
in ``map_path``, else the cached default map the planner serves) to place a robot on its
start node and to serve the controller's residuals on ``keys.SIM_CAPTURE_TRUTH``. It is read
lazily, when first asked: the planner may still be building the default map when the base
starts. A map without a sidecar (one taught through the running system) has no residuals.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

from services.common import ServiceError, ServiceSettings
from shared.bus.schemas import CaptureTruths, ErrorCode
from shared.method.geometry import Pose2D
from shared.method.topomap import MapFormatError, load_map, map_fingerprint
from shared.sim.capture_truth import TruthFormatError, attach_truth, load_truth
from shared.sim.mapbuild import cached_map_path

log = logging.getLogger(__name__)


class CaptureTruthSource:
    """The capture truth of the configured map, read once it exists."""

    def __init__(self, settings: ServiceSettings) -> None:
        self._path = (Path(settings.map_path) if settings.map_path else
                      cached_map_path(settings.world_seed, settings.profile,
                                      settings.base_noise))
        self._truths: CaptureTruths | None = None
        self._lock = threading.Lock()

    def get(self) -> CaptureTruths | None:
        """The truth, or None while (or where) the map has none."""
        with self._lock:
            if self._truths is None and self._path.exists():
                try:
                    tmap = load_map(self._path)
                    poses = load_truth(self._path)
                    if poses is not None:
                        tmap = attach_truth(tmap, poses)
                        self._truths = CaptureTruths(
                            x_m=tuple(p.x_m for p in poses), y_m=tuple(p.y_m for p in poses),
                            theta_rad=tuple(p.theta_rad for p in poses),
                            map_fingerprint=map_fingerprint(tmap))
                except (MapFormatError, TruthFormatError, OSError) as e:
                    log.warning("no capture truth for %s: %s", self._path, e)
            return self._truths

    def pose(self, node_id: int) -> Pose2D | None:
        t = self.get()
        if t is None or not 0 <= node_id < len(t.x_m):
            return None
        return Pose2D(t.x_m[node_id], t.y_m[node_id], t.theta_rad[node_id])

    def reply(self, _: None, key: str) -> CaptureTruths:
        """The queryable's answer; not_found while the map has no truth."""
        t = self.get()
        if t is None:
            raise ServiceError(ErrorCode.NOT_FOUND,
                               f"the simulated map {self._path.name} has no capture truth")
        return t
