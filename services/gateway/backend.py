"""What the gateway needs from the rest of the system, and an in-process implementation of it.

The routes only see `GatewayBackend`. `InProcessBackend` serves it from a GoalStore, a map
and a robot registry living in the same process (tests, single-process demos); a bus-backed
implementation (Zenoh queries to the planner and controller) plugs in beside it.

The operator console (events, metrics, floor plan) adds three calls: ``watch_goals`` (a
listener called with every new revision of any goal), ``floorplan`` and ``telemetry`` (the
services' latest MetricsReports and the live worker count).

Errors a backend raises: `NotFound` (unknown robot, node or goal → 404), `Conflict` (goal already
final, or an idempotency key reused for another request → 409), `BackendUnavailable` (a service
did not answer in time → 503). Lookups that simply find nothing (`robot`, `goal`) return None
instead.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from services.controller.store import GoalPage, GoalStore, IdempotencyConflict
from shared.bus.map_schemas import StoredMap, StoredMapList, TeachRequest, TeachStatus
from shared.bus.schemas import ErrorCode, MetricsReport
from shared.geometry import Pose2D
from shared.missions import Goal, GoalNotFound, GoalState, InvalidTransition

#: services the system view (`/api/v1/system`) waits for (one instance each unless told
#: more); "recognition" counts the live recognition workers.
REQUIRED_SERVICES: tuple[str, ...] = ("planner", "controller", "sensor", "base", "recognition")


class BackendError(Exception):
    """Base of the errors a backend may raise; ``code``: the bus's ErrorCode behind it (the
    problem details' ``code``)."""

    code: str = ErrorCode.INTERNAL

    def __init__(self, message: str = "", code: str | None = None) -> None:
        super().__init__(message)
        if code is not None:
            self.code = code


class BackendUnavailable(BackendError):
    """A service behind the gateway is unreachable or timed out."""

    code = ErrorCode.UNAVAILABLE


class NotFound(BackendError):
    """An unknown robot, node or goal was named."""

    code = ErrorCode.NOT_FOUND


class Conflict(BackendError):
    """The request is valid but the resource's state forbids it (e.g. cancel a final goal)."""

    code = ErrorCode.CONFLICT


class BadRequest(BackendError):
    """A service refused the request as unusable (e.g. activate a stored map that does not
    parse)."""

    code = ErrorCode.BAD_REQUEST


@dataclass(frozen=True)
class LocalisationInfo:
    """A robot's latest relocalisation: state "localizing" | "localized" | "lost"."""

    state: str
    node: int | None = None
    view: int | None = None
    confidence: float = 0.0
    error: str | None = None
    updated_at_s: float = 0.0


@dataclass(frozen=True)
class RobotInfo:
    robot_id: str
    state: str  #: "idle" | "navigating" | "offline" | "localizing" | "lost"
    current_node: int | None
    pose: Pose2D | None  #: None when the robot's pose is not known (offline)
    localisation: LocalisationInfo | None = None


def robot_state(alive: bool, navigating: bool, localisation: LocalisationInfo | None) -> str:
    """A robot's state from its base's presence, its goals and its relocalisation: a goal
    being driven wins, then a relocalisation running or lost."""
    if not alive:
        return "offline"
    if navigating:
        return "navigating"
    if localisation is not None and localisation.state in ("localizing", "lost"):
        return localisation.state
    return "idle"


@dataclass(frozen=True)
class MapNode:
    id: int
    x_m: float
    y_m: float


@dataclass(frozen=True)
class MapInfo:
    """The topological map as the gateway shows it: node positions and undirected edges."""

    nodes: tuple[MapNode, ...]
    edges: tuple[tuple[int, int], ...]

    def __post_init__(self) -> None:
        ids = [n.id for n in self.nodes]
        if len(set(ids)) != len(ids):
            raise ValueError("duplicate node ids in map")
        known = set(ids)
        bad = [e for e in self.edges if e[0] not in known or e[1] not in known]
        if bad:
            raise ValueError(f"edges name unknown nodes: {bad[:5]}")

    @staticmethod
    def build(
        nodes: Iterable[tuple[int, float, float] | MapNode], edges: Iterable[tuple[int, int]]
    ) -> MapInfo:
        """From `(id, x_m, y_m)` triples (or MapNodes) and `(a, b)` pairs."""
        ns = tuple(
            n if isinstance(n, MapNode) else MapNode(int(n[0]), float(n[1]), float(n[2]))
            for n in nodes
        )
        return MapInfo(ns, tuple((int(a), int(b)) for a, b in edges))


@dataclass(frozen=True, eq=False)
class FloorPlanInfo:
    """The map's world from above (shared.floorplan): (K, 2, 2) segments in metres."""

    world_seed: int
    bounds_m: tuple[float, ...]
    walls_m: np.ndarray
    furniture_m: np.ndarray


@dataclass(frozen=True)
class Telemetry:
    """What the services report on the bus, for /metrics."""

    reports: tuple[MetricsReport, ...] = ()  #: the latest of each (service, instance)
    recognition_workers: int = 0  #: live worker tokens
    received_messages: int = 0  #: by the gateway itself (odometry, status, reports)
    rejected_messages: int = 0


#: called with each new revision of a goal, from whatever thread the backend learns it on
GoalListener = Callable[[Goal], None]


class GatewayBackend(Protocol):
    def robots(self) -> list[RobotInfo]: ...

    def robot(self, robot_id: str) -> RobotInfo | None: ...

    def map(self) -> MapInfo: ...

    def submit_goal(self, robot_id: str, target_node: int | None,
                    idempotency_key: str | None = None, waypoints: tuple[int, ...] = ()) -> Goal:
        """With ``waypoints`` (then ``target_node`` is None) the goal visits them in order.
        Queue a goal, or return the one ``idempotency_key`` created for the same request;
        raises NotFound for an unknown robot or node, Conflict for a key reused otherwise."""
        ...

    def goals(self, state: GoalState | None = None, robot_id: str | None = None, *,
              limit: int = 100, cursor: str | None = None, order: str = "newest") -> GoalPage:
        """One page of the goals matching the filters (see `GoalStore.page`)."""
        ...

    def goal(self, goal_id: str) -> Goal | None: ...

    def cancel_goal(self, goal_id: str) -> Goal:
        """Cancel a queued, active or paused goal; NotFound if unknown, Conflict if already
        final."""
        ...

    def localize(self, robot_id: str) -> RobotInfo:
        """Relocalise the robot (it turns on the spot and approaches the node it names);
        NotFound for an unknown robot, Conflict while it drives a goal."""
        ...

    def pause_goal(self, goal_id: str) -> Goal:
        """Stop an active goal's robot, the goal paused; NotFound if unknown, Conflict if it
        is not active (queued, paused or final)."""
        ...

    def resume_goal(self, goal_id: str) -> Goal:
        """Make a paused goal active again; NotFound if unknown, Conflict if not paused."""
        ...

    def readiness(self) -> dict[str, int]:
        """Live instances of each service in REQUIRED_SERVICES (extra keys are shown, not
        required)."""
        ...

    def gone_instances(self) -> dict[str, list[str]]:
        """Instance ids of each service seen live while the gateway listened and gone since
        (not back): what the system view names as dead."""
        ...

    def watch_goals(self, listener: GoalListener) -> Callable[[], None]:
        """Call ``listener`` on every change of any goal; returns the unsubscribe call."""
        ...

    def floorplan(self) -> FloorPlanInfo:
        """The floor plan of the map's world; NotFound if the map has none."""
        ...

    def telemetry(self) -> Telemetry: ...

    # stored maps (the messages of shared.bus.map_schemas)
    def teach_map(self, request: TeachRequest) -> TeachStatus:
        """Start teaching a map; NotFound (robot), Conflict (it has goals or teaches)."""
        ...

    def teach_job(self, job_id: str) -> TeachStatus:
        """A teach job's progress; NotFound if unknown."""
        ...

    def cancel_teach(self, job_id: str) -> TeachStatus:
        """Cancel a running teach job; NotFound if unknown, Conflict if it ended."""
        ...

    def stored_maps(self) -> StoredMapList: ...

    def activate_map(self, name: str) -> StoredMap:
        """Serve stored map ``name``; NotFound, Conflict (goals or a teach job running),
        BadRequest (the file does not parse, or is of another world)."""
        ...


class StoredMaps(Protocol):
    """The stored-map part of a backend, for an InProcessBackend to delegate to."""

    def teach_map(self, request: TeachRequest) -> TeachStatus: ...
    def teach_job(self, job_id: str) -> TeachStatus: ...
    def cancel_teach(self, job_id: str) -> TeachStatus: ...
    def stored_maps(self) -> StoredMapList: ...
    def activate_map(self, name: str) -> StoredMap: ...


@dataclass(frozen=True)
class RobotSnapshot:
    """What a robot provider reports: where the robot is now."""

    pose: Pose2D
    current_node: int | None = None


#: returns the robot's latest snapshot; may raise BackendUnavailable.
RobotProvider = Callable[[], RobotSnapshot]


class InProcessBackend:
    """GatewayBackend over components in this process.

    robots: robot_id → provider of its pose and node. readiness: a mapping, or a callable
    returning one, of service → live instances (a bool counts as 0 or 1; default: one of every
    required service, as they all live in this process).
    """

    def __init__(
        self,
        store: GoalStore,
        map_info: MapInfo,
        robots: Mapping[str, RobotProvider],
        readiness: Mapping[str, int] | Callable[[], Mapping[str, int]] | None = None,
        floorplan: FloorPlanInfo | None = None,
        telemetry: Callable[[], Telemetry] | None = None,
        maps: StoredMaps | None = None,
    ) -> None:
        self._store = store
        #: relocalisations asked for, as the goals: kept for whatever runs the robots here
        self.localisations: dict[str, LocalisationInfo] = {}
        self._maps = maps
        self._floorplan = floorplan
        self._telemetry = telemetry
        self._map = map_info
        self._node_ids = frozenset(n.id for n in map_info.nodes)
        self._robots = dict(robots)
        self._readiness = readiness

    def _info(self, robot_id: str, provider: RobotProvider) -> RobotInfo:
        snap = provider()
        loc = self.localisations.get(robot_id)
        state = robot_state(True, self._store.active(robot_id) is not None, loc)
        return RobotInfo(robot_id, state, snap.current_node, snap.pose, loc)

    def robots(self) -> list[RobotInfo]:
        return [self._info(rid, p) for rid, p in self._robots.items()]

    def robot(self, robot_id: str) -> RobotInfo | None:
        provider = self._robots.get(robot_id)
        return None if provider is None else self._info(robot_id, provider)

    def map(self) -> MapInfo:
        return self._map

    def submit_goal(self, robot_id: str, target_node: int | None,
                    idempotency_key: str | None = None, waypoints: tuple[int, ...] = ()) -> Goal:
        if robot_id not in self._robots:
            raise NotFound(f"unknown robot {robot_id!r}")
        route: list[int] = []  # its nodes in order, each checked
        for node in waypoints or (target_node,):
            if node is None or node not in self._node_ids:
                raise NotFound(f"unknown node {node}")
            route.append(node)
        try:
            return self._store.submit_once(idempotency_key, robot_id, route[-1], waypoints)[0]
        except IdempotencyConflict as e:
            raise Conflict(str(e)) from e

    def goals(self, state: GoalState | None = None, robot_id: str | None = None, *,
              limit: int = 100, cursor: str | None = None, order: str = "newest") -> GoalPage:
        return self._store.page(state=state, robot_id=robot_id, limit=limit, cursor=cursor,
                                order=order)

    def goal(self, goal_id: str) -> Goal | None:
        return self._store.find(goal_id)

    def cancel_goal(self, goal_id: str) -> Goal:
        return self._change(self._store.cancel, goal_id)

    def localize(self, robot_id: str) -> RobotInfo:
        provider = self._robots.get(robot_id)
        if provider is None:
            raise NotFound(f"unknown robot {robot_id!r}")
        if self._store.active(robot_id) is not None:
            raise Conflict(f"robot {robot_id!r} is navigating a goal: cancel or pause it first")
        self.localisations[robot_id] = LocalisationInfo("localizing")
        return self._info(robot_id, provider)

    def pause_goal(self, goal_id: str) -> Goal:
        return self._change(self._store.pause, goal_id)

    def resume_goal(self, goal_id: str) -> Goal:
        return self._change(self._store.resume, goal_id)

    @staticmethod
    def _change(change: Callable[[str], Goal], goal_id: str) -> Goal:
        try:
            return change(goal_id)
        except GoalNotFound as e:
            raise NotFound(str(e)) from e
        except InvalidTransition as e:  # GoalFinalError included
            raise Conflict(str(e)) from e

    def readiness(self) -> dict[str, int]:
        r = self._readiness
        if r is None:
            return dict.fromkeys(REQUIRED_SERVICES, 1)
        return {k: int(v) for k, v in (r() if callable(r) else r).items()}  # a bool: 0 or 1

    def gone_instances(self) -> dict[str, list[str]]:
        return {}  # everything lives in this process: nothing can be gone on its own

    def watch_goals(self, listener: GoalListener) -> Callable[[], None]:
        return self._store.subscribe(listener)

    def floorplan(self) -> FloorPlanInfo:
        if self._floorplan is None:
            raise NotFound("this map has no floor plan")
        return self._floorplan

    def telemetry(self) -> Telemetry:
        return Telemetry() if self._telemetry is None else self._telemetry()

    # stored maps: taught by the running system's controller and planner (``maps``: what
    # stands in for them; none: a system without them)
    def _stored(self) -> StoredMaps:
        if self._maps is None:
            raise BackendUnavailable("stored maps and teaching need the running system "
                                     "(its controller and planner)")
        return self._maps

    def teach_map(self, request: TeachRequest) -> TeachStatus:
        return self._stored().teach_map(request)

    def teach_job(self, job_id: str) -> TeachStatus:
        return self._stored().teach_job(job_id)

    def cancel_teach(self, job_id: str) -> TeachStatus:
        return self._stored().cancel_teach(job_id)

    def stored_maps(self) -> StoredMapList:
        return self._stored().stored_maps()

    def activate_map(self, name: str) -> StoredMap:
        return self._stored().activate_map(name)
