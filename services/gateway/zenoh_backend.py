"""`GatewayBackend` over the bus: the controller's goal queryables, the planner's map, the
services' liveliness tokens and the robots' odometry.

- robots: the robot ids whose base declared ``service_alive("base", robot_id)`` (alive →
  idle or navigating, gone → offline) plus any seen publishing odometry; the pose is the latest
  ``robot_odom`` sample, the state and node come from the controller's goals (an active goal
  → navigating; the node is the last one a goal of the robot reached).
- map: ``PLANNER_NODES`` once (cached after the first answer).
- goals: ``CONTROLLER_GOAL_*`` queries; ``ErrorReply`` not_found → NotFound, conflict →
  Conflict, anything else (no answer in time included) → BackendUnavailable.
- readiness: how many planner, controller, sensor and base tokens are alive (one per instance),
  and how many recognition worker tokens (``recognition_alive``), followed by liveliness
  subscribers.
- the console's calls: ``watch_goals`` subscribes to ``CONTROLLER_STATUS_ALL``, ``floorplan``
  asks ``PLANNER_FLOORPLAN`` once, ``telemetry`` holds the latest MetricsReport of every
  service instance (``SERVICE_METRICS_ALL``).

An id the bus could not carry (``shared.bus.keys.validate_id``) names nothing: lookups give
None / NotFound without a query.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import TypeVar

import numpy as np
import zenoh

from services.common import MessageCounters, ServiceError, request
from services.common.goals.model import Goal, GoalState
from services.common.goals.store import GoalPage
from services.common.goals.wire import goal_from_wire
from services.common.model_overlay import aligned_model_lines
from services.gateway.backend import (
    OPTIONAL_SERVICES,
    REQUIRED_SERVICES,
    BackendError,
    BackendUnavailable,
    BadRequest,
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
from shared.bus import keys
from shared.bus.codec import WireError, decode
from shared.bus.map_schemas import (
    MapActivateRequest,
    StoredMap,
    StoredMapList,
    TeachCancelRequest,
    TeachGetRequest,
    TeachRequest,
    TeachStatus,
)
from shared.bus.schemas import (
    GOAL_PAGE_MAX,
    CancelRequest,
    ErrorCode,
    FloorPlan,
    GoalGetRequest,
    GoalListRequest,
    GoalRequest,
    GoalStatus,
    GoalStatusList,
    LocalisationList,
    LocalisationStatus,
    LocalizeRequest,
    MapNodes,
    MetricsReport,
    NavigationStepReport,
    Odometry,
    PauseRequest,
    ResumeRequest,
    StereoModel,
    StereoView,
    TrafficState,
)
from shared.method.geometry import Pose2D

log = logging.getLogger(__name__)

MODELS_KEPT = 16  #: reference models kept for the console's camera

MAX_REPORTING_INSTANCES = 256  #: service instances whose metrics are kept (oldest dropped)


_T = TypeVar("_T")


def _read_report(key: str, data: bytes) -> MetricsReport:
    who = keys.parse_service_metrics(key)
    report = decode(data, expected=MetricsReport)
    if (report.service, report.instance) != who:
        raise WireError(f"a report of {report.service}/{report.instance} on {key}")
    return report


def _localisation_info(msg: LocalisationStatus) -> LocalisationInfo:
    return LocalisationInfo(msg.state, msg.node, msg.view, msg.confidence, msg.error,
                            msg.updated_at_s)


def _valid(value: str) -> bool:
    try:
        keys.validate_id(value)
    except keys.InvalidIdError:
        return False
    return True


class LivelinessSet:
    """The keys of live tokens matching ``key_expr`` (a subscriber plus an initial get), and
    when each came back after it had gone (a restart seen while subscribed: `back_since`)."""

    def __init__(self, session: zenoh.Session, key_expr: str, timeout_s: float = 1.0) -> None:
        self._lock = threading.Lock()
        self._alive: set[str] = set()
        self._gone: set[str] = set()
        self._back: dict[str, float] = {}
        self._sub = session.liveliness().declare_subscriber(key_expr, self._on, history=True)
        for reply in session.liveliness().get(key_expr, timeout=timeout_s):
            if reply.ok is not None:
                key = str(reply.ok.key_expr)
                with self._lock:
                    if key not in self._gone:  # a get answer may trail a deletion
                        self._alive.add(key)

    def _on(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                if key in self._gone:  # back after it had gone: restarted, now
                    self._back[key] = time.time()
                self._alive.add(key)
                self._gone.discard(key)
            else:
                self._alive.discard(key)
                self._gone.add(key)

    def live(self) -> set[str]:
        with self._lock:
            return set(self._alive)

    def gone(self) -> set[str]:
        """Keys of tokens that went away while this set listened and are not back."""
        with self._lock:
            return set(self._gone)

    def back_since(self, key: str) -> float | None:
        """Unix time [s] the token `key` came back after it had gone; None if it never did
        while this set listened."""
        with self._lock:
            return self._back.get(key)

    def close(self) -> None:
        self._sub.undeclare()


class ZenohBackend:
    """GatewayBackend over a Zenoh session (which the caller opens and closes)."""

    def __init__(self, session: zenoh.Session, *, timeout_s: float = 5.0) -> None:
        self._session = session
        self.timeout_s = timeout_s
        self.counters = MessageCounters()
        self._lock = threading.Condition()
        self._poses: dict[str, Pose2D] = {}
        self._map: MapInfo | None = None
        self._service_prefix = keys.ROOT + "/service/"
        self._services = LivelinessSet(session, keys.service_alive_all())
        self._workers = LivelinessSet(session, keys.RECOGNITION_ALIVE_ALL)
        self._odom = session.declare_subscriber(keys.ROBOT_ODOM_ALL, self._on_odometry)
        self._floorplan: FloorPlanInfo | None = None
        self._reports: OrderedDict[tuple[str, str], MetricsReport] = OrderedDict()
        self._status_subs: list[zenoh.Subscriber] = []
        self._metrics = session.declare_subscriber(keys.SERVICE_METRICS_ALL, self._on_metrics)
        #: the console's camera: step reports of the robots looked at, models they matched
        self._step_subs: dict[str, zenoh.Subscriber] = {}
        self._steps: dict[str, NavigationStepReport] = {}
        self._models: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()

    def close(self) -> None:
        for sub in [*self._status_subs, *self._step_subs.values()]:
            sub.undeclare()
        self._metrics.undeclare()
        self._odom.undeclare()
        self._workers.close()
        self._services.close()

    # bus plumbing --------------------------------------------------------------------------

    def _accept(self, sample: zenoh.Sample, key_all: str, what: str,
                read: Callable[[str, bytes], _T]) -> _T | None:
        """``read(key, payload)``, or None after counting and logging a bad sample."""
        key = str(sample.key_expr)
        try:
            got = read(key, sample.payload.to_bytes())
        except (keys.InvalidIdError, WireError, ValueError) as e:
            self.counters.count(key_all, rejected=True)
            log.warning("ignoring %s on %s: %s", what, key, e)
            return None
        self.counters.count(key_all)
        return got

    def _on_odometry(self, sample: zenoh.Sample) -> None:
        got = self._accept(sample, keys.ROBOT_ODOM_ALL, "odometry", lambda key, data: (
            keys.robot_id_from_odom_key(key), decode(data, expected=Odometry)))
        if got is None:
            return
        robot, odom = got
        with self._lock:
            self._poses[robot] = Pose2D(odom.x_m, odom.y_m, odom.theta_rad)
            self._lock.notify_all()

    def _on_metrics(self, sample: zenoh.Sample) -> None:
        report = self._accept(sample, keys.SERVICE_METRICS_ALL, "metrics", _read_report)
        if report is None:
            return
        who = (report.service, report.instance)
        with self._lock:
            self._reports[who] = report
            self._reports.move_to_end(who)
            while len(self._reports) > MAX_REPORTING_INSTANCES:
                self._reports.popitem(last=False)

    def wait_for_pose(self, robot_id: str, timeout_s: float) -> Pose2D | None:
        """The robot's latest odometry pose, waiting up to ``timeout_s`` for a first one."""
        with self._lock:
            self._lock.wait_for(lambda: robot_id in self._poses, timeout_s)
            return self._poses.get(robot_id)

    def _ask(self, who: str, key: str, msg, expected):
        try:
            return request(self._session, key, msg, expected, timeout_s=self.timeout_s)
        except ServiceError as e:
            if e.code == ErrorCode.NOT_FOUND:
                raise NotFound(e.message) from None
            if e.code == ErrorCode.CONFLICT:
                raise Conflict(e.message) from None
            if e.code == ErrorCode.BAD_REQUEST and who in ("controller", "planner"):
                raise BadRequest(e.message) from None
            raise BackendUnavailable(f"{who}: {e.code}: {e.message}", code=e.code) from None
        except zenoh.ZError as e:
            raise BackendUnavailable(f"{who}: {e}") from None

    def _goal(self, msg: GoalStatus) -> Goal:
        try:
            return goal_from_wire(msg)
        except ValueError as e:
            raise BackendUnavailable(f"controller: unreadable goal {msg.goal_id}: {e}") from None

    def _instances(self, service: str) -> set[str]:
        prefix = f"{self._service_prefix}{service}/"
        return {k[len(prefix):] for k in self._services.live() if k.startswith(prefix)}

    # robots --------------------------------------------------------------------------------

    def _robot_infos(self, want: Callable[[str], bool]) -> list[RobotInfo]:
        alive = self._instances("base")
        with self._lock:
            poses = dict(self._poses)
        ids = sorted(r for r in alive | set(poses) if want(r))
        if not ids:
            return []
        # the newest goals tell each robot's state and node (a robot idle for more than a
        # page of others' goals shows the node nearest its pose)
        goals = list(self.goals(limit=GOAL_PAGE_MAX).goals)
        located = self._localisations()
        infos = []
        for robot in ids:
            mine = [g for g in goals if g.robot_id == robot]
            loc = located.get(robot)
            state = robot_state(robot in alive, any(g.state == GoalState.ACTIVE for g in mine),
                                loc)
            # what was known before its base last restarted says nothing of where it is now
            restarted = self._services.back_since(f"{self._service_prefix}base/{robot}")
            def fresh(t: float, restarted: float | None = restarted) -> bool:
                return restarted is None or t >= restarted
            reached = [g for g in mine if g.current_node is not None and fresh(g.updated_at)]
            last = max(reached, key=lambda g: g.updated_at) if reached else None
            node = last.current_node if last is not None else None
            known = loc if loc is not None and fresh(loc.updated_at_s) else None
            if known is not None and known.state == "localized" and (
                    last is None or known.updated_at_s >= last.updated_at):
                node = known.node  # relocalised since its last goal: the node it was put on
            elif node is None and known is None:  # before its first goal (or since its base
                node = self._nearest_node(poses.get(robot))  # restarted): the node nearest
            infos.append(RobotInfo(robot, state, node, poses.get(robot), loc))  # its pose
        return infos

    def _localisations(self) -> dict[str, LocalisationInfo]:
        """The controller's relocalisation states; none when it does not answer (the robots
        are still listed, by their goals)."""
        try:
            msg = self._ask("controller", keys.CONTROLLER_ROBOT_LOCALISATIONS, None,
                            LocalisationList)
        except BackendError as e:
            log.warning("no relocalisation states from the controller: %s", e)
            return {}
        return {r.robot_id: _localisation_info(r) for r in msg.robots}

    def localize(self, robot_id: str) -> RobotInfo:
        if not _valid(robot_id):
            raise NotFound(f"unknown robot {robot_id!r}")
        self._ask("controller", keys.CONTROLLER_ROBOT_LOCALIZE,
                  LocalizeRequest(robot_id=robot_id), LocalisationStatus)
        info = self.robot(robot_id)
        if info is None:
            raise NotFound(f"unknown robot {robot_id!r}")
        return info

    def _nearest_node(self, pose: Pose2D | None) -> int | None:
        if pose is None:
            return None
        try:
            nodes = self.map().nodes
        except BackendUnavailable:
            return None  # no planner yet: the robot's node is not known
        if not nodes:
            return None
        return min(nodes, key=lambda n: (n.x_m - pose.x_m) ** 2 + (n.y_m - pose.y_m) ** 2).id

    def robots(self) -> list[RobotInfo]:
        return self._robot_infos(lambda r: True)

    def robot(self, robot_id: str) -> RobotInfo | None:
        infos = self._robot_infos(lambda r: r == robot_id)
        return infos[0] if infos else None

    # map -----------------------------------------------------------------------------------

    def map(self) -> MapInfo:
        if self._map is None:
            msg = self._ask("planner", keys.PLANNER_NODES, None, MapNodes)
            self._map = MapInfo.build(
                ((n.node_id, n.x_m, n.y_m) for n in sorted(msg.nodes, key=lambda n: n.node_id)),
                (tuple(e) for e in msg.edges),
            )
        return self._map

    # stored maps ---------------------------------------------------------------------------

    def teach_map(self, request: TeachRequest) -> TeachStatus:
        return self._ask("controller", keys.CONTROLLER_TEACH_START, request, TeachStatus)

    def teach_job(self, job_id: str) -> TeachStatus:
        return self._ask("controller", keys.CONTROLLER_TEACH_GET,
                         TeachGetRequest(job_id=job_id), TeachStatus)

    def cancel_teach(self, job_id: str) -> TeachStatus:
        return self._ask("controller", keys.CONTROLLER_TEACH_CANCEL,
                         TeachCancelRequest(job_id=job_id), TeachStatus)

    def stored_maps(self) -> StoredMapList:
        return self._ask("planner", keys.PLANNER_MAPS, None, StoredMapList)

    def activate_map(self, name: str) -> StoredMap:
        stored = self._ask("controller", keys.CONTROLLER_MAP_ACTIVATE,
                           MapActivateRequest(name=name), StoredMap)
        self._map = None  # the nodes and edges of the new map, on the next ask
        return stored

    # goals ---------------------------------------------------------------------------------

    def submit_goal(self, robot_id: str, target_node: int | None,
                    idempotency_key: str | None = None, waypoints: tuple[int, ...] = ()) -> Goal:
        if not _valid(robot_id):
            raise NotFound(f"unknown robot {robot_id!r}")
        req = GoalRequest(robot_id=robot_id, target_node=None if waypoints else target_node,
                          waypoints=tuple(waypoints), idempotency_key=idempotency_key)
        return self._goal(self._ask("controller", keys.CONTROLLER_GOAL_SUBMIT, req, GoalStatus))

    def goals(self, state: GoalState | None = None, robot_id: str | None = None, *,
              limit: int = 100, cursor: str | None = None, order: str = "newest") -> GoalPage:
        if robot_id is not None and not _valid(robot_id):
            return GoalPage((), 0, None)
        req = GoalListRequest(state=None if state is None else GoalState(state).value,
                              robot_id=robot_id, limit=limit, cursor=cursor, order=order)
        msg = self._ask("controller", keys.CONTROLLER_GOAL_LIST, req, GoalStatusList)
        return GoalPage(tuple(self._goal(g) for g in msg.goals), msg.total, msg.next_cursor)

    def goal(self, goal_id: str) -> Goal | None:
        if not _valid(goal_id):
            return None
        try:
            msg = self._ask("controller", keys.CONTROLLER_GOAL_GET,
                            GoalGetRequest(goal_id=goal_id), GoalStatus)
        except NotFound:
            return None
        return self._goal(msg)

    def cancel_goal(self, goal_id: str) -> Goal:
        return self._change(goal_id, keys.CONTROLLER_GOAL_CANCEL, CancelRequest)

    def pause_goal(self, goal_id: str) -> Goal:
        return self._change(goal_id, keys.CONTROLLER_GOAL_PAUSE, PauseRequest)

    def resume_goal(self, goal_id: str) -> Goal:
        return self._change(goal_id, keys.CONTROLLER_GOAL_RESUME, ResumeRequest)

    def _change(self, goal_id: str, key: str, request_type) -> Goal:
        if not _valid(goal_id):
            raise NotFound(f"unknown goal {goal_id!r}")
        return self._goal(self._ask("controller", key, request_type(goal_id=goal_id),
                                    GoalStatus))

    # readiness -----------------------------------------------------------------------------

    def readiness(self) -> dict[str, int]:
        # one liveliness token per instance: counted, not just "some"
        counts = {name: len(self._instances(name)) for name in REQUIRED_SERVICES}
        counts["recognition"] = len(self._workers.live())
        for name in OPTIONAL_SERVICES:  # shown where they run
            if n := len(self._instances(name)):
                counts[name] = n
        return counts

    def gone_instances(self) -> dict[str, list[str]]:
        gone: dict[str, list[str]] = {}
        for key in sorted(self._services.gone()):
            service, _, instance = key[len(self._service_prefix):].partition("/")
            gone.setdefault(service, []).append(instance)
        return gone

    # the operator console ------------------------------------------------------------------

    def watch_goals(self, listener: GoalListener) -> Callable[[], None]:
        def on_status(sample: zenoh.Sample) -> None:
            goal = self._accept(sample, keys.CONTROLLER_STATUS_ALL, "goal status",
                                lambda key, data: goal_from_wire(decode(data,
                                                                        expected=GoalStatus)))
            if goal is None:
                return
            try:
                listener(goal)
            except Exception:  # a listener's bug must not kill the subscription
                log.exception("goal listener failed on goal %s", goal.goal_id)

        sub = self._session.declare_subscriber(keys.CONTROLLER_STATUS_ALL, on_status)
        self._status_subs.append(sub)

        def unwatch() -> None:
            if sub in self._status_subs:
                self._status_subs.remove(sub)
                sub.undeclare()

        return unwatch

    def floorplan(self) -> FloorPlanInfo:
        if self._floorplan is None:
            msg = self._ask("planner", keys.PLANNER_FLOORPLAN, None, FloorPlan)
            self._floorplan = FloorPlanInfo(msg.world_seed, msg.bounds_m, msg.walls_m,
                                            msg.furniture_m)
        return self._floorplan

    def traffic(self) -> TrafficState:
        return self._ask("controller", keys.CONTROLLER_TRAFFIC, None, TrafficState)

    def camera_view(self, robot_id: str) -> CameraPicture:
        try:
            view = self._ask("frontend", keys.robot_stereo_view(robot_id), None, StereoView)
        except BackendUnavailable as e:
            if e.code != ErrorCode.TIMEOUT:
                raise
            raise NotFound(f"no camera view of {robot_id}: no front end answers (the system "
                           f"runs in sensor mode images?)") from None
        if view.robot_id != robot_id:
            raise BackendUnavailable(f"frontend: a view of {view.robot_id}, not {robot_id}")
        self._watch_steps(robot_id)  # a robot with a camera: its steps may place a model
        with self._lock:
            step = self._steps.get(robot_id)
        # the step's scene is the capture's lines: equal arrays say it recognised this view
        if step is None or not np.array_equal(step.scene_lines_px, view.lines_px):
            return CameraPicture(view)
        try:
            model = self._model(step.node_id, step.view)
        except BackendError as e:  # the picture without the model, rather than none
            log.info("camera of %s without its model %d/%d: %s", robot_id, step.node_id,
                     step.view, e)
            return CameraPicture(view)
        return CameraPicture(view, aligned_model_lines(model, step),
                             f"model {step.node_id}/{step.view}")

    def _watch_steps(self, robot_id: str) -> None:
        """Subscribe to the robot's step reports once its camera is first seen: the
        controller builds them only while someone listens."""
        key = keys.controller_step(robot_id)
        with self._lock:
            if key in self._step_subs:
                return
            self._step_subs[key] = self._session.declare_subscriber(key, self._on_step)

    def _on_step(self, sample: zenoh.Sample) -> None:
        report = self._accept(sample, keys.CONTROLLER_STEP_ALL, "step report",
                              lambda key, data: decode(data, expected=NavigationStepReport))
        if report is None or str(sample.key_expr) != keys.controller_step(report.robot_id):
            return
        with self._lock:
            self._steps[report.robot_id] = report

    def _model(self, node_id: int, view: int) -> np.ndarray:
        with self._lock:
            seg = self._models.get((node_id, view))
        if seg is None:
            seg = self._ask("planner", keys.planner_model(node_id, view), None,
                            StereoModel).segments_cam_m
            with self._lock:
                self._models[(node_id, view)] = seg
                while len(self._models) > MODELS_KEPT:
                    self._models.popitem(last=False)
        return seg

    def telemetry(self) -> Telemetry:
        with self._lock:
            reports = tuple(self._reports.values())
        counts = self.counters.snapshot()
        return Telemetry(reports=reports, recognition_workers=len(self._workers.live()),
                         received_messages=sum(counts["received"].values()),
                         rejected_messages=sum(counts["rejected"].values()))
