"""The controller service (DESIGN §5, §8): goals in, missions run node by node, status out.

Keys it serves (``shared.bus.keys``):

  CONTROLLER_GOAL_SUBMIT   GoalRequest -> GoalStatus (queued, or the goal its idempotency key
                           created) | ErrorReply not_found (robot never announced by a base,
                           or a target or waypoint node not in the map) | conflict (key reused for another request)
  CONTROLLER_GOAL_CANCEL   CancelRequest -> GoalStatus (canceled) | ErrorReply not_found |
                           conflict (the goal already ended)
  CONTROLLER_GOAL_PAUSE    PauseRequest -> GoalStatus (paused: the mission stops, the robot's
                           queue waits) | ErrorReply not_found | conflict (ended, not active)
  CONTROLLER_GOAL_RESUME   ResumeRequest -> GoalStatus (active: the mission goes on from the
                           node last reached) | ErrorReply not_found | conflict (not paused)
  CONTROLLER_GOAL_LIST     GoalListRequest -> GoalStatusList (a page, newest first by default)
  CONTROLLER_GOAL_GET      GoalGetRequest -> GoalStatus | ErrorReply not_found
  CONTROLLER_ROBOT_LOCALIZE  LocalizeRequest -> LocalisationStatus (localizing: the robot
                           relocalises before its next goal) | ErrorReply not_found |
                           conflict (it is navigating a goal)
  CONTROLLER_ROBOT_LOCALISATIONS  -> LocalisationList (every robot's relocalisation state)
  CONTROLLER_TRAFFIC              -> TrafficState (the fleet's reservations, issue #26)
  controller_status(id)    publishes GoalStatus on every change of that goal, once committed
  CONTROLLER_TEACH_START   TeachRequest -> TeachStatus (a teach job: ``teach``) | ErrorReply
                           not_found (robot) | conflict (it has goals, or teaches already)
  CONTROLLER_TEACH_GET / _CANCEL   TeachGetRequest / TeachCancelRequest -> TeachStatus
  CONTROLLER_MAP_ACTIVATE  MapActivateRequest -> StoredMap (the planner serves it, and so does
                           the controller) | ErrorReply conflict (a goal active, paused or
                           queued; a map being taught) | not_found | bad_request
  service_alive("controller", instance)   declared once the map is in and the above are up

A payload that does not decode is answered ``ErrorReply(bad_request)``, logged and counted
(``Controller.counters``); nothing a peer sends stops the service.

The parts: `store` (the goals on disk), `tracker` (which robots are alive), `mission` (one
mission thread per robot, resuming what a restart left), `feedback` (a mission's progress into
the store), `maps` (the planner's map and models), `adapters` (the bus ports of a mission),
`teach` (teach jobs: a map taught through the running system).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path

import zenoh

from services.common import (
    MessageCounters,
    QueryServer,
    ServiceError,
    ServiceSettings,
    StartupError,
    declare_service_token,
    request,
)
from services.common.goals.model import Goal, GoalNotFound, InvalidTransition
from services.common.goals.store import (
    STATE_FILE,
    GoalStore,
    IdempotencyConflict,
    StateError,
    open_store,
)
from services.common.goals.wire import goal_to_wire
from services.common.telemetry import (
    CONTROL_STEP_BOUNDS_S,
    DurationHistogram,
    MetricsPublisher,
    message_counts,
)
from services.controller.adapters import (
    BadReply,
    BusCounters,
    ServiceMissing,
    planner_model_fetcher,
)
from services.controller.maps import ModelCache, fetch_map, wait_for_map
from services.controller.mission import MissionRunner
from services.controller.params import ControllerParams
from services.controller.teach import Teacher
from services.controller.tracker import RobotTracker
from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.map_schemas import (
    MapActivateRequest,
    StoredMap,
    TeachCancelRequest,
    TeachGetRequest,
    TeachRequest,
    TeachStatus,
)
from shared.bus.pool import WorkerPool
from shared.bus.schemas import (
    CancelRequest,
    ErrorCode,
    GoalGetRequest,
    GoalListRequest,
    GoalRequest,
    GoalStatus,
    GoalStatusList,
    LocalisationList,
    LocalisationStatus,
    LocalizeRequest,
    PauseRequest,
    ResumeRequest,
    TrafficState,
)
from shared.bus.session import open_session
from shared.method.topomap import TopologicalMap
from shared.sim.profiles import sim_profile

log = logging.getLogger(__name__)


class Controller:
    """Serves goals from its store and runs the missions. ``start``, ``serve``, ``close``."""

    def __init__(
        self,
        session: zenoh.Session,
        settings: ServiceSettings,
        tmap: TopologicalMap,
        params: ControllerParams | None = None,
        store: GoalStore | None = None,
    ) -> None:
        self.session, self.settings, self.map = session, settings, tmap
        self.params = params or ControllerParams()
        self.store = store if store is not None else GoalStore(
            keep_finished=self.params.keep_finished,
            idempotency_ttl_s=self.params.idempotency_ttl_s)
        self.counters = MessageCounters()
        self.bus = BusCounters()
        self._node_ids = frozenset(n.id for n in tmap.nodes)
        self._unsubscribe = self.store.subscribe(self._publish)
        self.pool = WorkerPool(session, grace_s=self.params.worker_grace_s)
        self.robots = RobotTracker(session)
        models = ModelCache(tmap, planner_model_fetcher(session,
                                                        timeout_s=self.params.model_timeout_s))
        self.step_times = DurationHistogram("control_step", CONTROL_STEP_BOUNDS_S)
        self.missions = MissionRunner(session, self.store, tmap, models, self.pool, self.robots,
                                      self.params, realtime=settings.clock == "realtime",
                                      counters=self.bus, step_times=self.step_times,
                                      relocalisation_cache=relocalisation_cache(settings))
        self.metrics = MetricsPublisher(session, "controller", settings.instance,
                                        counts=[message_counts(self.counters)],
                                        histograms=[self.step_times,
                                                    self.missions.traffic_waits])
        self.server = QueryServer(session, counters=self.counters)
        self._token = None
        self.published = 0
        p = self.params.for_clock(settings.clock == "realtime")
        self.teacher = Teacher(session, world_seed=settings.world_seed,
                               profile=sim_profile(settings.profile).map_profile,
                               realtime=settings.clock == "realtime", period_s=p.period_s,
                               timeout_s=p.sensor_timeout_s, counters=self.bus,
                               stop=self.missions.stop_event,
                               on_taught=self.store.set_anchor, store=self.store)
        #: held by a submit and a map activation: no goal comes in while the map changes
        self._map_lock = threading.Lock()

    # lifetime ------------------------------------------------------------------------------

    def start(self) -> None:
        """Resume the stored missions, declare the queryables, then the readiness token."""
        self.missions.start()
        self.server.add(keys.CONTROLLER_GOAL_SUBMIT, GoalRequest, self._on_submit)
        self.server.add(keys.CONTROLLER_GOAL_CANCEL, CancelRequest, self._on_cancel)
        self.server.add(keys.CONTROLLER_GOAL_PAUSE, PauseRequest, self._on_pause)
        self.server.add(keys.CONTROLLER_GOAL_RESUME, ResumeRequest, self._on_resume)
        self.server.add(keys.CONTROLLER_GOAL_LIST, GoalListRequest, self._on_list)
        self.server.add(keys.CONTROLLER_GOAL_GET, GoalGetRequest, self._on_get)
        self.server.add(keys.CONTROLLER_ROBOT_LOCALIZE, LocalizeRequest, self._on_localize)
        self.server.add(keys.CONTROLLER_ROBOT_LOCALISATIONS, None, self._on_localisations)
        self.server.add(keys.CONTROLLER_TRAFFIC, None, self._on_traffic)
        self.server.add(keys.CONTROLLER_TEACH_START, TeachRequest, self._on_teach)
        self.server.add(keys.CONTROLLER_TEACH_GET, TeachGetRequest,
                        lambda req, key: self.teacher.get(req.job_id))
        self.server.add(keys.CONTROLLER_TEACH_CANCEL, TeachCancelRequest,
                        lambda req, key: self.teacher.cancel(req.job_id))
        self.server.add(keys.CONTROLLER_MAP_ACTIVATE, MapActivateRequest, self._on_activate)
        self._token = declare_service_token(self.session, "controller", self.settings.instance)
        self.metrics.start()

    def serve(self, stop_event: threading.Event) -> None:
        """Serve goal queries until ``stop_event`` is set."""
        self.server.serve(stop_event)

    def close(self, join_timeout_s: float = 10.0) -> None:
        self.missions.close(join_timeout_s)
        self.teacher.close(join_timeout_s)
        if self._token is not None:
            self._token.undeclare()
        self.metrics.close()
        self.server.close()
        self.robots.close()
        self.pool.close()
        self._unsubscribe()

    # status --------------------------------------------------------------------------------

    def _publish(self, goal: Goal) -> None:
        self.session.put(keys.controller_status(goal.goal_id), encode(goal_to_wire(goal)))
        self.published += 1

    # queries -------------------------------------------------------------------------------

    def _on_submit(self, req: GoalRequest, key: str) -> GoalStatus:
        with self._map_lock:
            return self._submit(req)

    def _submit(self, req: GoalRequest) -> GoalStatus:
        teaching = self.teacher.running(req.robot_id)
        if teaching is not None:
            raise ServiceError(ErrorCode.CONFLICT, f"robot {req.robot_id!r} is teaching map "
                               f"{teaching.name!r} (job {teaching.job_id})")
        route: list[int] = []  # its nodes in order, each checked
        for node in req.waypoints or (req.target_node,):
            if node is None or node not in self._node_ids:
                raise ServiceError(ErrorCode.NOT_FOUND, f"unknown node {node}: the map has "
                                   f"nodes 0..{len(self._node_ids) - 1}")
            route.append(node)
        if not self.robots.known(req.robot_id):
            raise ServiceError(ErrorCode.NOT_FOUND, f"unknown robot {req.robot_id!r}: no base "
                               "service has announced it")
        try:
            goal, created = self.store.submit_once(req.idempotency_key, req.robot_id,
                                                   route[-1], req.waypoints)
        except IdempotencyConflict as e:
            raise ServiceError(ErrorCode.CONFLICT, str(e)) from None
        if created:
            log.info("goal %s queued: robot %s to node %d", goal.goal_id, goal.robot_id,
                     goal.target_node)
            self.missions.ensure(req.robot_id)
        return goal_to_wire(goal)

    # maps ----------------------------------------------------------------------------------

    def _on_teach(self, req: TeachRequest, key: str) -> TeachStatus:
        with self._map_lock:
            if not self.robots.known(req.robot_id):
                raise ServiceError(ErrorCode.NOT_FOUND, f"unknown robot {req.robot_id!r}: no "
                                   "base service has announced it")
            if req.robot_id in self.store.robots_with_work():
                raise ServiceError(ErrorCode.CONFLICT, f"robot {req.robot_id!r} has goals: "
                                   "a map is taught by a robot with none")
            return self.teacher.start(req)

    def _on_activate(self, req: MapActivateRequest, key: str) -> StoredMap:
        """Switch the planner to stored map ``req.name``, then take its map: refused while a
        goal is active, paused or queued, or a map is being taught."""
        with self._map_lock:
            busy = self.store.robots_with_work()
            if busy:
                raise ServiceError(ErrorCode.CONFLICT, f"robots {busy} have goals: a map is "
                                   "activated while no goal is active, paused or queued")
            teaching = self.teacher.running()
            if teaching is not None:
                raise ServiceError(ErrorCode.CONFLICT, f"map {teaching.name!r} is being "
                                   f"taught (job {teaching.job_id})")
            stored = request(self.session, keys.PLANNER_MAP_ACTIVATE, req, StoredMap,
                             timeout_s=self.params.map_timeout_s * 4)
            try:
                tmap = fetch_map(self.session, self.params.map_timeout_s)
            except (ServiceMissing, BadReply) as e:
                raise ServiceError(ErrorCode.UNAVAILABLE,
                                   f"map {req.name!r} activated, but the planner's map did "
                                   f"not come: {e}") from None
            self._use_map(tmap)
            log.info("map %s active: %d nodes, %d edges", req.name, len(tmap.nodes),
                     len(tmap.edges))
            return stored

    def _use_map(self, tmap: TopologicalMap) -> None:
        self.map = tmap
        self._node_ids = frozenset(n.id for n in tmap.nodes)
        self.missions.use_map(tmap, ModelCache(tmap, planner_model_fetcher(
            self.session, timeout_s=self.params.model_timeout_s)))

    def _on_cancel(self, req: CancelRequest, key: str) -> GoalStatus:
        return goal_to_wire(self._change(req.goal_id, self.store.cancel, "canceled"))

    def _on_pause(self, req: PauseRequest, key: str) -> GoalStatus:
        return goal_to_wire(self._change(req.goal_id, self.store.pause, "paused"))

    def _on_resume(self, req: ResumeRequest, key: str) -> GoalStatus:
        goal = self._change(req.goal_id, self.store.resume, "resumed")
        self.missions.ensure(goal.robot_id)
        return goal_to_wire(goal)

    def _change(self, goal_id: str, change: Callable[[str], Goal], done: str) -> Goal:
        """A store transition; not_found for an unknown goal, conflict for one whose state
        does not allow it (GoalFinalError included)."""
        try:
            goal = change(goal_id)
        except GoalNotFound as e:
            raise ServiceError(ErrorCode.NOT_FOUND, str(e)) from None
        except InvalidTransition as e:
            raise ServiceError(ErrorCode.CONFLICT, str(e)) from None
        log.info("goal %s %s", goal.goal_id, done)
        return goal

    def _on_list(self, req: GoalListRequest, key: str) -> GoalStatusList:
        try:
            page = self.store.page(state=req.state, robot_id=req.robot_id, limit=req.limit,
                                   cursor=req.cursor, order=req.order)
        except ValueError as e:
            raise ServiceError(ErrorCode.BAD_REQUEST, str(e)) from None
        return GoalStatusList(goals=tuple(goal_to_wire(g) for g in page.goals),
                              total=page.total, next_cursor=page.next_cursor)

    def _on_localize(self, req: LocalizeRequest, key: str) -> LocalisationStatus:
        if not self.robots.known(req.robot_id):
            raise ServiceError(ErrorCode.NOT_FOUND, f"unknown robot {req.robot_id!r}: no base "
                               "service has announced it")
        active = self.store.active(req.robot_id)
        if active is not None:
            raise ServiceError(ErrorCode.CONFLICT, f"robot {req.robot_id!r} is navigating goal "
                               f"{active.goal_id}: cancel or pause it first")
        log.info("robot %s: relocalisation asked for", req.robot_id)
        return self.missions.request_localize(req.robot_id).to_wire()

    def _on_localisations(self, _: None, key: str) -> LocalisationList:
        return LocalisationList(robots=tuple(r.to_wire()
                                             for r in self.missions.localizer.states.all()))

    def _on_traffic(self, _: None, key: str) -> TrafficState:
        traffic = self.missions.traffic
        return TrafficState(enabled=False) if traffic is None else traffic.to_wire()

    def _on_get(self, req: GoalGetRequest, key: str) -> GoalStatus:
        goal = self.store.find(req.goal_id)
        if goal is None:
            raise ServiceError(ErrorCode.NOT_FOUND, f"unknown goal {req.goal_id!r}")
        return goal_to_wire(goal)


def relocalisation_cache(settings: ServiceSettings) -> Path | None:
    """Where the relocalisation index of a map is cached (None: built in memory only)."""
    return None if settings.state_dir is None else Path(settings.state_dir) / "relocalisation"


def state_file(settings: ServiceSettings) -> Path | None:
    """The goal store's file under ``settings.state_dir`` (None: goals kept in memory)."""
    return None if settings.state_dir is None else Path(settings.state_dir) / STATE_FILE


def open_goal_store(settings: ServiceSettings, params: ControllerParams,
                    reset_state: bool = False) -> GoalStore:
    """The store ``run`` uses; raises StartupError naming the file it cannot use."""
    path = state_file(settings)
    keep, ttl_s = params.keep_finished, params.idempotency_ttl_s
    if path is None:
        return GoalStore(keep_finished=keep, idempotency_ttl_s=ttl_s)
    try:
        store = open_store(path, reset_corrupt=reset_state, keep_finished=keep,
                           idempotency_ttl_s=ttl_s)
    except StateError as e:
        raise StartupError(str(e)) from None
    log.info("goals in %s: %d kept, %d robots with work", path, len(store.goals()),
             len(store.robots_with_work()))
    return store


def run(
    settings: ServiceSettings,
    stop_event: threading.Event,
    params: ControllerParams | None = None,
    *,
    on_ready: Callable[[Controller], None] | None = None,
    reset_state: bool = False,
) -> None:
    """The controller until ``stop_event`` is set (``on_ready`` sees it once it serves).

    ``reset_state``: a corrupt state file is moved aside instead of stopping the start.
    """
    params = params or ControllerParams()
    store = open_goal_store(settings, params, reset_state)  # refuse a bad file before the bus
    try:
        with open_session(settings.bus) as session:
            tmap = wait_for_map(session, stop_event, retry_s=params.map_retry_s,
                                timeout_s=params.map_timeout_s)
            if tmap is None:
                return
            controller = Controller(session, settings, tmap, params, store)
            try:
                controller.start()
                if on_ready is not None:
                    on_ready(controller)
                controller.serve(stop_event)
            finally:
                controller.close()
    finally:
        store.close()
