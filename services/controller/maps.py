"""The map as the controller sees it: the planner's nodes and edges, and the stored models of
the nodes a mission drives to (fetched from the planner once, shared by every robot)."""

from __future__ import annotations

import dataclasses
import logging
import math
import threading

import numpy as np
import zenoh

from services.controller.adapters import BadReply, ModelFetcher, ServiceMissing, ask
from shared.bus import keys
from shared.bus.retry import Backoff, Retry
from shared.bus.schemas import MapNodes
from shared.method.geometry import Pose2D
from shared.method.topomap import Node, StereoModel, TopologicalMap

log = logging.getLogger(__name__)

_NO_SEGMENTS = np.zeros((0, 2, 3), np.float32)


def map_from_nodes(msg: MapNodes) -> TopologicalMap:
    """The planner's nodes and edges as a TopologicalMap (models hold only their pan; the
    segments stay with the planner and the workers). Raises BadReply when unusable."""
    infos = sorted(msg.nodes, key=lambda n: n.node_id)
    if [n.node_id for n in infos] != list(range(len(infos))):
        raise BadReply("the planner's node ids are not 0..n-1")
    if not infos or any(not n.view_pans_rad for n in infos):
        raise BadReply("the planner's map has no nodes, or nodes without views")
    nodes = tuple(
        Node(
            n.node_id,
            Pose2D(n.x_m, n.y_m, n.theta_rad),
            None,  # the true capture pose is the simulator's, never the map's (DESIGN §9)
            tuple(StereoModel(_NO_SEGMENTS, float(p)) for p in n.view_pans_rad),
        )
        for n in infos
    )
    return TopologicalMap(nodes, tuple((int(e[0]), int(e[1])) for e in msg.edges))


def fetch_map(session: zenoh.Session, timeout_s: float = 5.0) -> TopologicalMap:
    """The map from the planner; raises ServiceMissing or BadReply."""
    return map_from_nodes(ask(session, "the planner", keys.PLANNER_NODES, None, MapNodes,
                              timeout_s))


def wait_for_map(
    session: zenoh.Session, stop_event: threading.Event, *, retry_s: float, timeout_s: float
) -> TopologicalMap | None:
    """Ask the planner until it serves its map; None if ``stop_event`` is set first. The waits
    between asks back off, jittered, up to ``retry_s``."""
    retry = Retry(stop_event, backoff=Backoff(first_s=min(0.25, retry_s), max_s=retry_s))
    attempt = 0
    while not stop_event.is_set():
        try:
            tmap = fetch_map(session, timeout_s)
        except (ServiceMissing, BadReply) as e:
            attempt += 1
            if attempt == 1 or attempt % 30 == 0:
                log.warning("no map yet, retrying, at most every %.1f s (attempt %d): %s",
                            retry_s, attempt, e)
            retry.wait()
            continue
        log.info("map from the planner: %d nodes, %d edges", len(tmap.nodes), len(tmap.edges))
        return tmap
    return None


def path_length_m(tmap: TopologicalMap, path: list[int] | tuple[int, ...]) -> float:
    """Length of a node path over the map's (believed) node positions [m]."""
    pos = [(tmap.node(n).pose.x_m, tmap.node(n).pose.y_m) for n in path]
    return float(sum(math.hypot(b[0] - a[0], b[1] - a[1])
                     for a, b in zip(pos, pos[1:], strict=False)))


def nearest_node(tmap: TopologicalMap, pose: Pose2D) -> int:
    xy = np.array([[n.pose.x_m, n.pose.y_m] for n in tmap.nodes])
    return int(np.argmin(np.hypot(xy[:, 0] - pose.x_m, xy[:, 1] - pose.y_m)))


class ModelCache:
    """The planner's stored models, fetched once each; thread-safe (robots share it)."""

    def __init__(self, tmap: TopologicalMap, fetch: ModelFetcher) -> None:
        self.map = tmap
        self._fetch = fetch
        self._models: dict[tuple[int, int], np.ndarray] = {}
        self._full_nodes: dict[int, Node] = {}
        self._lock = threading.Lock()

    def model(self, node_id: int, view: int) -> np.ndarray:
        """One model's segments (N, 2, 3) m; raises ServiceMissing / BadReply."""
        key = (node_id, view)
        model = self._models.get(key)
        if model is None:
            model = self._models[key] = self._fetch(node_id, view)
        return model

    def map_along(self, path: list[int]) -> TopologicalMap:
        """The map whose nodes along ``path`` carry their stored models: run_mission chooses
        each reference among the models rich and deep enough to servo on, exactly as in
        process. Raises ServiceMissing / BadReply."""
        with self._lock:
            for node_id in path[1:]:
                if node_id in self._full_nodes:
                    continue
                node = self.map.node(node_id)
                models = tuple(StereoModel(self.model(node_id, v), m.pan_rad)
                               for v, m in enumerate(node.models))
                self._full_nodes[node_id] = dataclasses.replace(node, models=models)
            nodes = tuple(self._full_nodes.get(n.id, n) for n in self.map.nodes)
        return TopologicalMap(nodes, self.map.edges, self.map.meta)
