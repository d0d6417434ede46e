"""The controller service (DESIGN §5): goals in, missions run node by node, status out.

Keys it serves (``shared.bus.keys``):

  CONTROLLER_GOAL_SUBMIT   GoalRequest -> GoalStatus (queued) | ErrorReply not_found (robot
                           never announced by a base, or node not in the map)
  CONTROLLER_GOAL_CANCEL   CancelRequest -> GoalStatus (canceled) | ErrorReply not_found |
                           conflict (the goal already ended)
  CONTROLLER_GOAL_LIST     GoalListRequest -> GoalStatusList (submission order, filtered)
  CONTROLLER_GOAL_GET      GoalGetRequest -> GoalStatus | ErrorReply not_found
  controller_status(id)    publishes GoalStatus on every change of that goal
  service_alive("controller", instance)   declared once the map is in and the above are up

A payload that does not decode is answered ``ErrorReply(bad_request)``, logged and counted
(``Controller.counters``); nothing a peer sends stops the service.

What it uses: PLANNER_NODES at start (retried until the planner answers), planner_model for
each reference model, and per robot robot_capture, robot_cmd, sim_truth (residuals only) and
the recognition worker pool. Robots are those whose base declared
``service_alive("base", robot_id)``.

One mission thread per robot: ``MissionStore.wait_for_work`` → the start node (the map node
nearest to the odometry at the robot's first mission, then the last node it reached) → A* →
``shared.navigation.run_mission`` over the bus ports of :mod:`services.controller.adapters`.
A goal fails with ``unreachable`` (no path), ``node_not_reached`` (step budget spent),
``service_missing`` (base gone, sensor / base / planner / workers not answering) or
``internal``; a cancel (the goal became final in the store) stops the robot with a zero
command.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import zenoh

from services.common import (
    MessageCounters,
    QueryServer,
    ServiceError,
    ServiceSettings,
    declare_service_token,
)
from services.controller.adapters import (
    MISSING_CODES,
    BadReply,
    BusBase,
    BusCounters,
    BusSensor,
    BusTruth,
    PoolLocalNavigator,
    ServiceMissing,
    ask,
    planner_model_fetcher,
)
from services.controller.wire import goal_to_wire
from shared.astar import NoPathError
from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.pool import JobFailedError, JobTimeoutError, NoWorkersError, WorkerPool
from shared.bus.schemas import (
    CancelRequest,
    ErrorCode,
    GoalGetRequest,
    GoalListRequest,
    GoalRequest,
    GoalStatus,
    GoalStatusList,
    MapNodes,
)
from shared.bus.session import open_session
from shared.geometry import Pose2D
from shared.local_navigation import NavigatorParams
from shared.missions import (
    Goal,
    GoalErrorCode,
    GoalFinalError,
    GoalNotFound,
    MissionStore,
    Residual,
)
from shared.navigation import (
    Canceled,
    MissionEvents,
    NavigationParams,
    NodeApproach,
    NodeNotReached,
    residual,
    run_mission,
)
from shared.topomap import Node, StereoModel, TopologicalMap

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ControllerParams:
    """Timeouts and the navigation settings of the controller."""

    map_retry_s: float = 1.0  #: wait between two map queries while the planner is missing
    map_timeout_s: float = 5.0
    sensor_timeout_s: float = 10.0
    base_timeout_s: float = 5.0
    truth_timeout_s: float = 2.0
    model_timeout_s: float = 10.0
    #: one attempt of one recognition job (the first of a model view builds its database)
    job_timeout_s: float = 60.0
    #: how long a step waits for some recognition worker before the goal fails
    worker_grace_s: float = 5.0
    period_s: float = 0.1  #: control period (realtime pacing)
    #: a capture or a command is re-sent while its service is missing, for this long, before
    #: the goal fails with service_missing (rides out a router restart) [s]
    retry_window_s: float = 30.0
    navigation: NavigationParams = field(default_factory=NavigationParams)
    navigator: NavigatorParams = field(default_factory=NavigatorParams)


# --- the map --------------------------------------------------------------------------------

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
            Pose2D(n.true_x_m, n.true_y_m, n.true_theta_rad),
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
    session: zenoh.Session, stop_event: threading.Event, params: ControllerParams
) -> TopologicalMap | None:
    """Ask the planner until it serves its map; None if ``stop_event`` is set first."""
    attempt = 0
    while not stop_event.is_set():
        try:
            tmap = fetch_map(session, params.map_timeout_s)
        except (ServiceMissing, BadReply) as e:
            attempt += 1
            if attempt == 1 or attempt % 30 == 0:
                log.warning("no map yet, retrying every %.1f s (attempt %d): %s",
                            params.map_retry_s, attempt, e)
            stop_event.wait(params.map_retry_s)
            continue
        log.info("map from the planner: %d nodes, %d edges", len(tmap.nodes), len(tmap.edges))
        return tmap
    return None


def path_length_m(tmap: TopologicalMap, path: list[int] | tuple[int, ...]) -> float:
    """Length of a node path over the map's (believed) node positions [m]."""
    pos = [(tmap.node(n).pose.x_m, tmap.node(n).pose.y_m) for n in path]
    return float(sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(pos, pos[1:], strict=False)))


def nearest_node(tmap: TopologicalMap, pose: Pose2D) -> int:
    xy = np.array([[n.pose.x_m, n.pose.y_m] for n in tmap.nodes])
    return int(np.argmin(np.hypot(xy[:, 0] - pose.x_m, xy[:, 1] - pose.y_m)))


# --- robots ---------------------------------------------------------------------------------


class _Unreachable(Exception):
    """No path in the map from the robot's node to the target."""


class RobotTracker:
    """Robots whose base service is alive (liveliness ``service_alive("base", robot_id)``)."""

    def __init__(self, session: zenoh.Session, on_new: Callable[[str], None] | None = None):
        self._lock = threading.Condition()
        self._alive: set[str] = set()
        self._seen: set[str] = set()
        self._on_new = on_new
        self._prefix = keys.service_alive("base", "x")[:-1]
        expr = keys.service_alive_all("base")
        self._sub = session.liveliness().declare_subscriber(expr, self._on_sample, history=True)
        for reply in session.liveliness().get(expr, timeout=1.0):
            if reply.ok is not None:
                self._track(str(reply.ok.key_expr), alive=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self._track(str(sample.key_expr), alive=sample.kind == zenoh.SampleKind.PUT)

    def _track(self, key: str, *, alive: bool) -> None:
        robot = key[len(self._prefix):] if key.startswith(self._prefix) else ""
        try:
            keys.validate_id(robot, "robot id")
        except keys.InvalidIdError:
            log.warning("ignoring base liveliness token %s", key)
            return
        with self._lock:
            new = robot not in self._seen
            if alive:
                self._alive.add(robot)
                self._seen.add(robot)
            else:
                self._alive.discard(robot)
            self._lock.notify_all()
        log.info("base of robot %s is %s", robot, "alive" if alive else "gone")
        if new and alive and self._on_new is not None:
            self._on_new(robot)

    def alive(self, robot_id: str) -> bool:
        with self._lock:
            return robot_id in self._alive

    def wait_until(self, robot_id: str, alive: bool, timeout_s: float) -> bool:
        """Block until the robot's base is (or is no longer) alive; False on timeout."""
        with self._lock:
            return self._lock.wait_for(lambda: (robot_id in self._alive) == alive, timeout_s)

    def known(self, robot_id: str) -> bool:
        """A base announced this robot at some point (it may be gone now)."""
        with self._lock:
            return robot_id in self._seen

    def close(self) -> None:
        self._sub.undeclare()


# --- feedback -------------------------------------------------------------------------------


class _Feedback:
    """MissionEvents that write a mission's progress into the store."""

    def __init__(
        self, store: MissionStore, goal_id: str, tmap: TopologicalMap,
        truth: Callable[[], Pose2D] | None, should_stop: Callable[[], bool],
    ) -> None:
        self._store, self._goal_id, self._map, self._truth = store, goal_id, tmap, truth
        self._should_stop = should_stop
        self.path: list[int] = []
        self.reached = 0
        self.last_node: int | None = None
        #: the model the last node was reached on (the robot then faces its view direction)
        self.last_view: int | None = None
        self.steps = 0
        self._t0 = time.monotonic()
        self._truth_warned = False

    def events(self) -> MissionEvents:
        return MissionEvents(on_plan=self.on_plan, on_node_start=self.on_node_start,
                             on_step=self.on_step,
                             on_node_reached=self.on_node_reached,
                             should_cancel=self.should_cancel)

    def _update(self, **changes) -> None:
        # canceled meanwhile: should_cancel ends the mission at the next step
        with contextlib.suppress(GoalFinalError):
            self._store.update_feedback(self._goal_id, **changes)

    def on_plan(self, path: list[int]) -> None:
        self.path, self.last_node = list(path), path[0]
        self._t0 = time.monotonic()
        self._update(path=path, current_node=path[0],
                     next_node=path[1] if len(path) > 1 else None,
                     nodes_remaining=len(path) - 1,
                     distance_remaining_m=path_length_m(self._map, path), eta_s=None)

    def on_node_start(self, node: int, view: int) -> None:
        log.info("goal %s: approaching node %d on its model %d", self._goal_id, node, view)

    def on_step(self, node: int, step) -> None:
        self.steps += 1
        if log.isEnabledFor(logging.DEBUG):
            log.debug("goal %s: node %d step %d: %s", self._goal_id, node, self.steps,
                      getattr(step, "info", {}))

    def on_node_reached(self, approach: NodeApproach) -> None:
        self.reached += 1
        self.last_node, self.last_view = approach.node, approach.view
        rest = self.path[self.reached:]
        per_node_s = (time.monotonic() - self._t0) / self.reached
        self._update(
            current_node=approach.node,
            next_node=rest[1] if len(rest) > 1 else None,
            nodes_remaining=len(rest) - 1,
            distance_remaining_m=path_length_m(self._map, rest),
            eta_s=per_node_s * (len(rest) - 1),
            residual=self._residual(approach),
        )

    def _residual(self, approach: NodeApproach) -> Residual | None:
        if self._truth is None:
            return None
        try:
            pose = self._truth()
        except (ServiceMissing, BadReply) as e:
            if not self._truth_warned:
                log.warning("goal %s: no residuals, the simulation truth is missing: %s",
                            self._goal_id, e)
                self._truth_warned = True
            return None
        dx, dy, dth = residual(pose, self._map.node(approach.node), approach.view)
        return Residual(approach.node, dx * 100.0, dy * 100.0, math.degrees(dth))

    def should_cancel(self) -> bool:
        if self._should_stop():
            return True
        goal = self._store.find(self._goal_id)
        return goal is None or goal.is_final


# --- the controller -------------------------------------------------------------------------


class Controller:
    """Serves goals and runs one mission thread per robot. ``start``, ``serve``, ``close``."""

    def __init__(
        self,
        session: zenoh.Session,
        settings: ServiceSettings,
        tmap: TopologicalMap,
        params: ControllerParams | None = None,
    ) -> None:
        self.session, self.settings, self.map = session, settings, tmap
        self.params = params or ControllerParams()
        self.store = MissionStore()
        self.counters = MessageCounters()
        self.bus = BusCounters()
        self._node_ids = frozenset(n.id for n in tmap.nodes)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._threads: dict[str, threading.Thread] = {}
        #: per robot: the last node reached and the model it was reached on
        self._last_node: dict[str, tuple[int, int | None]] = {}
        self._models: dict[tuple[int, int], np.ndarray] = {}
        self._full_nodes: dict[int, Node] = {}
        self._models_lock = threading.Lock()  # mission threads of several robots share both
        self._fetch_planner_model = planner_model_fetcher(
            session, timeout_s=self.params.model_timeout_s)
        self._unsubscribe = self.store.subscribe(self._publish)
        self.pool = WorkerPool(session, grace_s=self.params.worker_grace_s)
        self.robots = RobotTracker(session)
        self.server = QueryServer(session, counters=self.counters)
        self._token = None
        self.published = 0

    # lifetime ------------------------------------------------------------------------------

    def start(self) -> None:
        """Declare the queryables, then the readiness token."""
        self.server.add(keys.CONTROLLER_GOAL_SUBMIT, GoalRequest, self._on_submit)
        self.server.add(keys.CONTROLLER_GOAL_CANCEL, CancelRequest, self._on_cancel)
        self.server.add(keys.CONTROLLER_GOAL_LIST, GoalListRequest, self._on_list)
        self.server.add(keys.CONTROLLER_GOAL_GET, GoalGetRequest, self._on_get)
        self._token = declare_service_token(self.session, "controller", self.settings.instance)

    def serve(self, stop_event: threading.Event) -> None:
        """Serve goal queries until ``stop_event`` is set."""
        self.server.serve(stop_event)

    def close(self, join_timeout_s: float = 10.0) -> None:
        self._stop.set()
        with self._lock:
            threads = list(self._threads.values())
        for t in threads:
            t.join(join_timeout_s)
            if t.is_alive():
                log.warning("mission thread %s did not stop in %.0f s", t.name, join_timeout_s)
        if self._token is not None:
            self._token.undeclare()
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
        if req.target_node not in self._node_ids:
            raise ServiceError(ErrorCode.NOT_FOUND, f"unknown node {req.target_node}: the map "
                               f"has nodes 0..{len(self._node_ids) - 1}")
        if not self.robots.known(req.robot_id):
            raise ServiceError(ErrorCode.NOT_FOUND, f"unknown robot {req.robot_id!r}: no base "
                               "service has announced it")
        goal = self.store.submit(req.robot_id, req.target_node)
        log.info("goal %s queued: robot %s to node %d", goal.goal_id, goal.robot_id,
                 goal.target_node)
        self._ensure_mission_thread(req.robot_id)
        return goal_to_wire(goal)

    def _on_cancel(self, req: CancelRequest, key: str) -> GoalStatus:
        try:
            goal = self.store.cancel(req.goal_id)
        except GoalNotFound as e:
            raise ServiceError(ErrorCode.NOT_FOUND, str(e)) from None
        except GoalFinalError as e:
            raise ServiceError(ErrorCode.CONFLICT, str(e)) from None
        log.info("goal %s canceled", goal.goal_id)
        return goal_to_wire(goal)

    def _on_list(self, req: GoalListRequest, key: str) -> GoalStatusList:
        goals = self.store.goals(state=req.state, robot_id=req.robot_id)
        return GoalStatusList(goals=tuple(goal_to_wire(g) for g in goals))

    def _on_get(self, req: GoalGetRequest, key: str) -> GoalStatus:
        goal = self.store.find(req.goal_id)
        if goal is None:
            raise ServiceError(ErrorCode.NOT_FOUND, f"unknown goal {req.goal_id!r}")
        return goal_to_wire(goal)

    # missions ------------------------------------------------------------------------------

    def _ensure_mission_thread(self, robot_id: str) -> None:
        with self._lock:
            t = self._threads.get(robot_id)
            if t is None or not t.is_alive():
                t = threading.Thread(target=self._mission_loop, args=(robot_id,),
                                     name=f"mission-{robot_id}", daemon=True)
                self._threads[robot_id] = t
                t.start()

    def _mission_loop(self, robot_id: str) -> None:
        while not self._stop.is_set():
            goal = self.store.wait_for_work(robot_id, timeout=0.2)
            if goal is None:
                continue
            try:
                self._run_goal(goal)
            except Exception:  # the loop must outlive any one goal
                log.exception("goal %s: the mission runner failed", goal.goal_id)
            finally:
                if not self.store.get(goal.goal_id).is_final:
                    self._fail(goal.goal_id, GoalErrorCode.INTERNAL,
                               "the controller stopped during the mission"
                               if self._stop.is_set() else "the mission ended unresolved")

    def _fetch_model(self, node_id: int, view: int) -> np.ndarray:
        key = (node_id, view)
        model = self._models.get(key)
        if model is None:
            model = self._models[key] = self._fetch_planner_model(node_id, view)
        return model

    def _map_with_models(self, path: list[int]) -> TopologicalMap:
        """The map whose nodes along ``path`` carry their stored models (fetched from the
        planner once): run_mission chooses each reference among the models rich and deep
        enough to servo on, exactly as in process. Raises ServiceMissing / BadReply."""
        with self._models_lock:
            return self._map_with_models_locked(path)

    def _map_with_models_locked(self, path: list[int]) -> TopologicalMap:
        for node_id in path[1:]:
            if node_id in self._full_nodes:
                continue
            node = self.map.node(node_id)
            models = tuple(StereoModel(self._fetch_model(node_id, v), m.pan_rad)
                           for v, m in enumerate(node.models))
            self._full_nodes[node_id] = dataclasses.replace(node, models=models)
        nodes = tuple(self._full_nodes.get(n.id, n) for n in self.map.nodes)
        return TopologicalMap(nodes, self.map.edges, self.map.meta)

    def _fail(self, goal_id: str, code: GoalErrorCode, message: str) -> None:
        try:
            self.store.fail(goal_id, code, message[:2000])
            log.warning("goal %s failed: %s: %s", goal_id, code.value, message)
        except GoalFinalError:
            pass

    def _start_node(self, robot_id: str, base: BusBase) -> tuple[int, int | None]:
        """The last node reached and the model it was reached on, or else the map node
        nearest to the odometry (the robot standing on that node's pose)."""
        reading = base.stop()  # a zero command: the robot stands, the reply holds its odometry
        with self._lock:
            last = self._last_node.get(robot_id)
        if last is not None:
            return last
        node = nearest_node(self.map, reading.odometry)
        log.info("robot %s starts at node %d (nearest to its odometry %.2f, %.2f)",
                 robot_id, node, reading.odometry.x_m, reading.odometry.y_m)
        return node, None

    def _run_goal(self, goal: Goal) -> None:
        p, robot = self.params, goal.robot_id
        counters = self.bus
        base = BusBase(self.session, robot, realtime=self.settings.clock == "realtime",
                       period_s=p.period_s, timeout_s=p.base_timeout_s, counters=counters,
                       stop=self._stop)
        sensor = BusSensor(self.session, robot, timeout_s=p.sensor_timeout_s, counters=counters)
        base.retry_window_s = sensor.retry_window_s = p.retry_window_s
        truth = BusTruth(self.session, robot, timeout_s=p.truth_timeout_s)
        local = PoolLocalNavigator(self.pool, self._fetch_model, p.navigator,
                                   job_timeout_s=p.job_timeout_s, job_prefix=goal.goal_id[:24],
                                   counters=counters)
        feedback = _Feedback(self.store, goal.goal_id, self.map, truth.pose, self._stop.is_set)
        moved = False
        # the outcome: None = succeeded, a (code, message) = failed, "canceled" = left as is
        outcome: tuple[GoalErrorCode, str] | str | None = "canceled"
        try:
            if not self.robots.alive(robot):
                raise ServiceMissing(f"the base of robot {robot!r} is not alive")
            start, start_view = self._start_node(robot, base)
            feedback.last_view = start_view
            try:
                path = self.map.plan(start, goal.target_node)
            except (KeyError, NoPathError) as e:
                raise _Unreachable(
                    f"node {goal.target_node} is not reachable from node {start}: {e}"
                ) from None
            log.info("goal %s active: robot %s from node %d to node %d", goal.goal_id, robot,
                     start, goal.target_node)
            tmap = self._map_with_models(path)
            moved = True
            run_mission(tmap, start, goal.target_node, sensor, base, local,
                        params=p.navigation, events=feedback.events(), start_view=start_view)
            outcome = None
        except Canceled:
            log.info("goal %s: mission stopped (%s)", goal.goal_id,
                     "controller stopping" if self._stop.is_set() else "canceled")
        except _Unreachable as e:
            outcome = (GoalErrorCode.UNREACHABLE, str(e))
        except NodeNotReached as e:
            outcome = (GoalErrorCode.NODE_NOT_REACHED, str(e))
        except (ServiceMissing, NoWorkersError, JobTimeoutError) as e:
            outcome = (GoalErrorCode.SERVICE_MISSING, str(e))
        except JobFailedError as e:
            missing = e.code in MISSING_CODES
            outcome = (GoalErrorCode.SERVICE_MISSING if missing else GoalErrorCode.INTERNAL,
                       str(e))
        except BadReply as e:
            outcome = (GoalErrorCode.INTERNAL, str(e))
        finally:
            if feedback.last_node is not None:
                with self._lock:
                    self._last_node[robot] = (feedback.last_node, feedback.last_view)
            if moved:  # the robot stands still before the goal's end is announced
                self._stop_robot(base, goal.goal_id)
        if outcome is None:
            try:
                self.store.succeed(goal.goal_id)
                log.info("goal %s succeeded (%d nodes, %d steps)", goal.goal_id,
                         feedback.reached, feedback.steps)
            except GoalFinalError:
                pass  # canceled just as the last node was reached
        elif isinstance(outcome, tuple):
            self._fail(goal.goal_id, *outcome)

    def _stop_robot(self, base: BusBase, goal_id: str) -> None:
        try:
            base.stop()
        except (ServiceMissing, BadReply) as e:
            log.warning("goal %s: could not stop robot %s: %s", goal_id, base.robot_id, e)


def run(
    settings: ServiceSettings,
    stop_event: threading.Event,
    params: ControllerParams | None = None,
    *,
    on_ready: Callable[[Controller], None] | None = None,
) -> None:
    """The controller until ``stop_event`` is set (``on_ready`` sees it once it serves)."""
    params = params or ControllerParams()
    with open_session(settings.bus) as session:
        tmap = wait_for_map(session, stop_event, params)
        if tmap is None:
            return
        controller = Controller(session, settings, tmap, params)
        try:
            controller.start()
            if on_ready is not None:
                on_ready(controller)
            controller.serve(stop_event)
        finally:
            controller.close()
