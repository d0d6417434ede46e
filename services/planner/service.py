"""The planner service: the map from ``shared.sim.mapbuild.load_or_build``, served over the bus.

The map is loaded (or built and cached, ~10 s the first time) before the Zenoh session is
opened: the build forks worker processes, which must not inherit a live session. A map file
that does not parse stops the service at start with the MapFormatError message.

Stored maps (``services.planner.library``): a map taught through the system is uploaded here
and kept under the state directory; ``PLANNER_MAP_ACTIVATE`` switches to one (and a planner
started without an explicit map file serves the one activated last).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from services.common import (
    QueryServer,
    ServiceError,
    ServiceSettings,
    StartupError,
    serving,
)
from services.planner.library import MapLibrary
from shared.bus import keys
from shared.bus.map_schemas import MapActivateRequest, MapChunk, StoredMap, StoredMapList
from shared.bus.schemas import (
    ErrorCode,
    FloorPlan,
    MapNodes,
    MapSummary,
    NodeInfo,
    Plan,
    PlanRequest,
    StereoModel,
)
from shared.bus.session import open_session
from shared.method.astar import NoPathError
from shared.method.topomap import MapFormatError, Node, TopologicalMap
from shared.sim.floorplan import floor_plan
from shared.sim.mapbuild import check_world, load_or_build
from shared.sim.world import generate_world

log = logging.getLogger(__name__)

K = TypeVar("K")  #: what a key names: a node id, or a (node id, view)

MAP_ROBOT_ID = "map"
"""``robot_id`` of the models the planner serves (a map file does not name its explorer)."""


class Planner:
    """The map's answers, as bus messages (free of Zenoh)."""

    def __init__(self, tmap: TopologicalMap, world_seed: int = 0) -> None:
        self.map = tmap
        adjacency = tmap.adjacency()
        self._nodes = {n.id: self._node_info(n, adjacency.get(n.id, [])) for n in tmap.nodes}
        #: the world the map was explored in (a map file without one: the configured world,
        #: which load_or_build has already checked it against)
        self.world_seed = int(tmap.meta.get("world_seed", world_seed))
        self._floorplan: FloorPlan | None = None
        self._floorplan_lock = threading.Lock()

    @staticmethod
    def _node_info(node: Node, neighbours: list[int]) -> NodeInfo:
        return NodeInfo(
            node_id=node.id, x_m=node.pose.x_m, y_m=node.pose.y_m,
            theta_rad=node.pose.theta_rad,
            view_pans_rad=tuple(m.pan_rad for m in node.models),
            neighbours=tuple(sorted(neighbours)),
        )

    def _find(self, node_id: int) -> Node:
        try:
            return self.map.node(node_id)
        except KeyError:
            last = len(self.map.nodes) - 1
            raise ServiceError(
                ErrorCode.NOT_FOUND, f"no node {node_id}: the map has nodes 0..{last}"
            ) from None

    def summary(self) -> MapSummary:
        s = self.map.summary()
        return MapSummary(
            n_nodes=s["nodes"], n_edges=s["edges"], models_per_node=s["models_per_node"],
            model_segments_total=s["model_segments_total"], world_segments=s["segments"],
            bounds_m=tuple(s["bounds_m"]), world_seed=s["world_seed"], profile=s["profile"],
            format_version=s["format_version"],
        )

    def nodes(self) -> MapNodes:
        return MapNodes(nodes=tuple(self._nodes.values()), edges=self.map.edges)

    def node(self, node_id: int) -> NodeInfo:
        return self._nodes[self._find(node_id).id]

    def model(self, node_id: int, view: int) -> StereoModel:
        node = self._find(node_id)
        if not 0 <= view < len(node.models):
            last = len(node.models) - 1
            raise ServiceError(
                ErrorCode.NOT_FOUND, f"node {node_id} has views 0..{last}, not {view}"
            )
        m = node.models[view]
        return StereoModel(
            robot_id=MAP_ROBOT_ID, stamp_s=0.0, pan_rad=m.pan_rad,
            segments_cam_m=m.segments_cam_m,
            node_id=node_id, view=view,
        )

    def floorplan(self) -> FloorPlan:
        """The map's world from above; generated once (~1.5 s), then kept."""
        if self.world_seed < 0:
            raise ServiceError(ErrorCode.NOT_FOUND,
                               "the map was not explored in a generated world: no floor plan")
        with self._floorplan_lock:
            if self._floorplan is None:
                fp = floor_plan(generate_world(self.world_seed))
                self._floorplan = FloorPlan(world_seed=fp.world_seed, bounds_m=fp.bounds_m,
                                            walls_m=fp.walls_m, furniture_m=fp.furniture_m)
            return self._floorplan

    def plan(self, req: PlanRequest) -> Plan:
        for n in (req.start_node, req.target_node):
            self._find(n)
        edges = {tuple(sorted(e)) for e in self.map.edges}
        blocked = [(a, b) for a, b in req.blocked_edges]  # pairs: PlanRequest checked them
        for a, b in blocked:
            if tuple(sorted((a, b))) not in edges:
                raise ServiceError(ErrorCode.BAD_REQUEST,
                                   f"blocked edge ({a}, {b}) is not an edge of the map")
        try:
            path = self.map.plan(req.start_node, req.target_node, blocked)
        except NoPathError as e:
            raise ServiceError(ErrorCode.UNREACHABLE, str(e)) from None
        return Plan(start_node=req.start_node, target_node=req.target_node,
                    path_nodes=tuple(path))


def _key_index(parse: Callable[[str], K], key: str) -> K:
    try:
        return parse(key)
    except keys.InvalidIdError as e:
        raise ServiceError(ErrorCode.BAD_REQUEST, str(e)) from None


class MapSwitch:
    """The planner being served, switched to a stored map on request (`PLANNER_MAP_ACTIVATE`:
    the controller asks once no goal runs); the stored maps (`MapLibrary`)."""

    def __init__(self, planner: Planner, library: MapLibrary, world_seed: int,
                 active: str | None) -> None:
        self.planner, self.library, self.world_seed = planner, library, world_seed
        self.active = active  #: the stored map served (None: the map it started with)
        self._lock = threading.Lock()

    def maps(self) -> StoredMapList:
        return StoredMapList(maps=tuple(self.library.entries(self.active)), active=self.active)

    def activate(self, req: MapActivateRequest) -> StoredMap:
        with self._lock:
            try:
                tmap = self.library.load(req.name)
                check_world(tmap, self.world_seed)
            except MapFormatError as e:  # WorldMismatchError included
                raise ServiceError(ErrorCode.BAD_REQUEST, str(e)) from None
            self.planner = Planner(tmap, self.world_seed)
            self.library.set_active(req.name)
            self.active = req.name
            log.info("serving stored map %s: %s", req.name, tmap.summary())
        return next(m for m in self.library.entries(self.active) if m.name == req.name)


def _initial_map(settings: ServiceSettings, library: MapLibrary) -> tuple[TopologicalMap,
                                                                           str | None]:
    """An explicit map file; else the stored map last activated; else the default map."""
    active = None if settings.map_path else library.active_name()
    if active is not None:
        try:
            tmap = library.load(active)
            check_world(tmap, settings.world_seed)
            log.info("serving the stored map %s (activated last)", active)
            return tmap, active
        except (MapFormatError, ServiceError) as e:
            log.error("the stored map %s activated last cannot be served (%s): serving the "
                      "default map", active, e)
    log.info("loading the map (%s)", settings.map_path or
             f"default: world {settings.world_seed}, profile {settings.profile}")
    try:
        return load_or_build(settings.world_seed, settings.profile,
                             map_path=settings.map_path, base_noise=settings.base_noise), None
    except MapFormatError as e:
        raise StartupError(str(e)) from None


def run(settings: ServiceSettings, stop_event: threading.Event) -> None:
    """Load the map, then serve it until ``stop_event`` is set."""
    library = MapLibrary(None if settings.state_dir is None
                         else Path(settings.state_dir) / "maps")
    tmap, active = _initial_map(settings, library)
    if stop_event.is_set():
        return
    served = MapSwitch(Planner(tmap, settings.world_seed), library, settings.world_seed,
                       active)
    if served.planner.world_seed >= 0:  # made beside the start-up, ready before anyone asks
        # (a query that comes earlier waits for it)
        threading.Thread(target=served.planner.floorplan, name="floorplan",
                         daemon=True).start()
    log.info("map: %s", tmap.summary())
    with open_session(settings.bus) as session:
        server = QueryServer(session)
        server.add(keys.PLANNER_MAP, None, lambda _, key: served.planner.summary())
        server.add(keys.PLANNER_NODES, None, lambda _, key: served.planner.nodes())
        server.add(keys.PLANNER_NODE_ALL, None, lambda _, key: served.planner.node(
            _key_index(keys.parse_planner_node, key)))
        server.add(keys.PLANNER_MODEL_ALL, None, lambda _, key: served.planner.model(
            *_key_index(keys.parse_planner_model, key)))
        server.add(keys.PLANNER_PLAN, PlanRequest, lambda req, key: served.planner.plan(req))
        server.add(keys.PLANNER_FLOORPLAN, None, lambda _, key: served.planner.floorplan())
        server.add(keys.PLANNER_MAPS, None, lambda _, key: served.maps())
        server.add(keys.PLANNER_MAP_STORE, MapChunk, lambda req, key: library.receive(req))
        server.add(keys.PLANNER_MAP_ACTIVATE, MapActivateRequest,
                   lambda req, key: served.activate(req))
        with serving(session, server, "planner", settings.instance):
            server.serve(stop_event)
