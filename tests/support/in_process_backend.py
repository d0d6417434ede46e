"""The gateway's backend served in process, for tests: goals from a real GoalStore, a fixed
map, robots from providers; the routes see it as any `GatewayBackend`
(`services.gateway.backend`). The running system serves the gateway over the bus
(`services.gateway.zenoh_backend`)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

from services.common.goals.model import Goal, GoalNotFound, GoalState, InvalidTransition
from services.common.goals.store import GoalPage, GoalStore, IdempotencyConflict
from services.gateway.backend import (
    REQUIRED_SERVICES,
    BackendUnavailable,
    CameraPicture,
    Conflict,
    FloorPlanInfo,
    GoalListener,
    LocalisationInfo,
    MapInfo,
    NotFound,
    RobotInfo,
    Telemetry,
    robot_state,
)
from shared.bus.map_schemas import StoredMap, StoredMapList, TeachRequest, TeachStatus
from shared.bus.schemas import StereoView, TrafficState
from shared.method.geometry import Pose2D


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
        traffic: Callable[[], TrafficState] | None = None,
    ) -> None:
        self._store = store
        self._traffic = traffic
        #: relocalisations asked for, as the goals: kept for whatever runs the robots here
        self.localisations: dict[str, LocalisationInfo] = {}
        #: the camera views a front end would serve, by robot (tests set them)
        self.views: dict[str, StereoView] = {}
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

    def traffic(self) -> TrafficState:
        """``traffic``'s table; none given: traffic control is off here."""
        return TrafficState(enabled=False) if self._traffic is None else self._traffic()

    def telemetry(self) -> Telemetry:
        return Telemetry() if self._telemetry is None else self._telemetry()

    def camera_view(self, robot_id: str) -> CameraPicture:
        """``views[robot_id]``: what a front end last saw (none here unless a test sets it);
        no model: nothing recognises here."""
        view = self.views.get(robot_id)
        if view is None:
            raise NotFound(f"no camera view of {robot_id}")
        return CameraPicture(view)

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
