"""The mission loop: one thread per robot pulls its next goal from the store and drives it
node by node (``shared.method.navigation.run_mission`` over the bus ports of `adapters`).

A mission starts from the robot's anchor (the node it last stood on, the model it reached it
on, its odometry then); a robot that moved since — a mission canceled or killed mid-hop — is
first driven back to it by odometry. The first mission of a robot starts at the map node
nearest its odometry, or, when its base reports odometry in an unknown frame
(STEREONAV_START_UNKNOWN), where relocalisation puts it (``localize``, issue 10; a lost robot's
goal fails with ``lost``). A goal a stopped or killed controller left active resumes the same way
once its base is back (DESIGN §8), its path reading start to target across the restart; one
that cannot (base gone, map changed, robot too far from its anchor) fails with
``controller_restarted``. Goals queued before the restart, too, give their base
``resume_wait_s`` to come back before they fail. A node not reached within its step budget
is recovered from (``shared.method.recovery``: back off to the node last reached, re-approach it —
or, when that fails, relocalise globally and re-plan from the node found — try the edge once
more, then block it for the goal and re-plan; the goal's feedback counts
``recoveries`` and lists ``blocked_edges``). Other failures: ``unreachable`` (no path, or
none left around the blocked edges), ``node_not_reached`` (the robot could not get back onto
the node it came from, or the leg's recoveries are spent), ``service_missing`` (base gone,
sensor / base / planner / workers not answering) or ``internal``. A cancel (the goal became final in the store) stops the robot with a zero
command; a pause (the goal became paused) stops it the same way, and the goal's resume runs
the mission again from the node last reached, keeping the path driven so far; a controller that
stops leaves its goals active (or paused) for the next one.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from pathlib import Path

import zenoh

from services.common.goals.model import (
    Goal,
    GoalErrorCode,
    GoalFinalError,
    GoalState,
    InvalidTransition,
)
from services.common.goals.store import GoalStore, RobotAnchor
from services.common.step_reports import StepReports
from services.common.telemetry import TRAFFIC_WAIT_BOUNDS_S, DurationHistogram, timed_steps
from services.controller.adapters import (
    MISSING_CODES,
    BadReply,
    BaseReading,
    BusBase,
    BusCounters,
    BusSensor,
    BusTruth,
    PoolLocalNavigator,
    ServiceMissing,
)
from services.controller.feedback import MissionFeedback
from services.controller.localize import (
    LOCALIZING,
    LOST,
    Localizer,
    RobotLocalisation,
    UnknownFrameWatcher,
)
from services.controller.maps import ModelCache, nearest_node
from services.controller.params import ControllerParams
from services.controller.tracker import RobotTracker
from services.controller.traffic import FleetTraffic, traffic_graph
from shared.bus.pool import JobFailedError, JobTimeoutError, NoWorkersError, WorkerPool
from shared.method.astar import NoPathError
from shared.method.navigation import (
    Canceled,
    MissionEvents,
    NavigationParams,
    NodeNotReached,
    run_mission,
    servo_to,
    turn_to,
)
from shared.method.recovery import RecoveryState, navigate_with_recovery, relocalise_step
from shared.method.relocalisation import Localisation
from shared.method.topomap import TopologicalMap, map_fingerprint

log = logging.getLogger(__name__)

#: closer than this to its anchor, a robot is on it [m]
ON_ANCHOR_M = 0.01
#: a robot starting on a node turns to its heading first when further off than this [rad]
FACING_TOL_RAD = math.radians(10.0)


class _Unreachable(Exception):
    """No path in the map from the robot's node to the target."""


class CannotResume(Exception):
    """A goal left active by the previous controller cannot go on."""


class Lost(Exception):
    """The robot's place is unknown and relocalisation could not tell it."""


def return_to_anchor(base: BusBase, anchor: RobotAnchor, reading: BaseReading,
                     params: NavigationParams) -> float:
    """Drive back to the odometry pose of ``anchor`` (holonomic, heading kept), then turn to
    its compass heading; returns the distance driven [m]. The displacement is in the odometry
    frame, expressed in the robot frame by the odometry's heading."""
    dx = anchor.odometry.x_m - reading.odometry.x_m
    dy = anchor.odometry.y_m - reading.odometry.y_m
    dist = math.hypot(dx, dy)
    if dist >= ON_ANCHOR_M:
        theta = reading.odometry.theta_rad
        c, s = math.cos(theta), math.sin(theta)
        fwd, left = c * dx + s * dy, -s * dx + c * dy
        steps = math.ceil(dist / (params.approach_speed_mps * params.period_s))
        for _ in range(steps):
            base.command(fwd / (steps * params.period_s), left / (steps * params.period_s), 0.0)
    turn_to(base, anchor.compass_rad, params)
    return dist


#: realtime: a capture asked for ahead is used at most this old [s]
PREFETCH_MAX_AGE_S = 1.0


class MissionRunner:
    """The mission threads of every robot. ``start`` resumes what the store holds."""

    def __init__(
        self, session: zenoh.Session, store: GoalStore, tmap: TopologicalMap,
        models: ModelCache, pool: WorkerPool, robots: RobotTracker, params: ControllerParams,
        *, realtime: bool, counters: BusCounters, step_times: DurationHistogram | None = None,
        relocalisation_cache: Path | None = None,
    ) -> None:
        self.session, self.store, self.map, self.models = session, store, tmap, models
        # every period the missions use (pacing, dead reckoning, search) is the clock's
        self.pool, self.robots, self.params = pool, robots, params.for_clock(realtime)
        self.realtime, self.counters = realtime, counters
        self.step_times = step_times  #: each control step's duration, for /metrics
        self.fingerprint = map_fingerprint(tmap)
        self._adjacency = tmap.adjacency()
        self.started_at = time.time()  #: goals created before were queued by another controller
        self.stop_event = threading.Event()
        self._lock = threading.Lock()
        self._threads: dict[str, threading.Thread] = {}
        #: goals the previous controller left active: they resume, or fail controller_restarted
        self._resuming = {g.goal_id for g in store.goals(state=GoalState.ACTIVE)}
        self.step_reports = StepReports(session)  # for viewers: only while one subscribes
        #: relocalisation (issue 10): the robots' states, and the robots asked for
        self.localizer = Localizer(tmap, models, pool, store, self.params, self.fingerprint,
                                   cache_dir=relocalisation_cache, counters=counters)
        self._localize_asked: set[str] = set()
        self._unknown_frames: UnknownFrameWatcher | None = None
        #: the fleet's right of way (issue #26), kept in the store; None: traffic control off
        self.traffic_waits = DurationHistogram("traffic_wait", TRAFFIC_WAIT_BOUNDS_S)
        self.traffic = self._fleet_traffic(tmap) if params.traffic.enabled else None

    def use_map(self, tmap: TopologicalMap, models: ModelCache) -> None:
        """Drive on ``tmap`` from now on (the controller switches only while no goal runs)."""
        self.map, self.models = tmap, models
        self.fingerprint = map_fingerprint(tmap)
        self._adjacency = tmap.adjacency()
        if self.traffic is not None:  # the kept reservations, on the new map's graph
            traffic = self._fleet_traffic(tmap)
            traffic.listeners = self.traffic.listeners
            self.traffic = traffic

    def _fleet_traffic(self, tmap: TopologicalMap) -> FleetTraffic:
        return FleetTraffic(traffic_graph(tmap, self.params.traffic), self.store,
                            self.params.traffic, alive=self.robots.alive,
                            wait_times=self.traffic_waits, idle=self._idle,
                            on_move=self._send_along)

    def _idle(self, robot_id: str) -> bool:
        """No goal running, paused or queued: traffic may send the robot aside."""
        return robot_id not in self.store.robots_with_work()

    def _send_along(self, robot_id: str, way: list[int]) -> None:
        """Traffic sends an idle robot along `way` (parking, or moving aside for another): a
        goal through each node of it, so it drives that way and no other."""
        goal = self.store.submit_once(None, robot_id, way[-1], waypoints=way[1:])[0]
        log.info("robot %s sent along %s by traffic control (goal %s)", robot_id, way,
                 goal.goal_id)
        self.ensure(robot_id)

    def start(self) -> None:
        """A mission thread for every robot the store has goals for (resumed goals first)."""
        for goal_id in sorted(self._resuming):
            log.info("goal %s was active when the controller stopped: resuming it", goal_id)
        for robot_id in self.store.robots_with_work():
            self.ensure(robot_id)
        # a base that starts in an unknown frame and has no anchor here is relocalised (the
        # watcher drops request_localize's result)
        self._unknown_frames = UnknownFrameWatcher(
            self.session, self.request_localize,
            self._needs_localisation)

    def ensure(self, robot_id: str) -> None:
        """The robot's mission thread, started if it is not running."""
        with self._lock:
            t = self._threads.get(robot_id)
            if t is None or not t.is_alive():
                t = threading.Thread(target=self._loop, args=(robot_id,),
                                     name=f"mission-{robot_id}", daemon=True)
                self._threads[robot_id] = t
                t.start()

    def close(self, join_timeout_s: float = 10.0) -> None:
        self.stop_event.set()
        if self._unknown_frames is not None:
            self._unknown_frames.close()
        with self._lock:
            threads = list(self._threads.values())
        for t in threads:
            t.join(join_timeout_s)
            if t.is_alive():
                log.warning("mission thread %s did not stop in %.0f s", t.name, join_timeout_s)
        self.step_reports.close()

    # the loop ------------------------------------------------------------------------------

    # relocalisation (issue 10) ------------------------------------------------------------

    def localize(self, robot_id: str, *, base: BusBase | None = None,
                 sensor: BusSensor | None = None,
                 should_cancel=None) -> Localisation:
        """Relocalise the robot now, in the calling (mission) thread: it turns on the spot,
        names its node and servos onto it; its anchor becomes that node (the next plan starts
        there). Its state is ``localizing`` meanwhile, then ``localized`` or ``lost`` (the
        result's ``lost``: no node, the message says why). ``base`` / ``sensor``: the ports
        of the mission calling it (new ones when None). Raises what the ports and the pool
        raise (ServiceMissing, NoWorkersError, JobTimeoutError, BadReply, Canceled)."""
        p = self.params
        own = sensor is None
        base = base or BusBase(self.session, robot_id, realtime=self.realtime,
                               period_s=p.period_s, timeout_s=p.base_timeout_s,
                               counters=self.counters, stop=self.stop_event)
        sensor = sensor or BusSensor(self.session, robot_id, timeout_s=p.sensor_timeout_s,
                                     counters=self.counters, stop=self.stop_event)
        try:
            return self.localizer.run(robot_id, base, sensor,
                                      should_cancel or self.stop_event.is_set)
        finally:
            if own:
                sensor.close()

    def request_localize(self, robot_id: str) -> RobotLocalisation:
        """Ask for the robot's relocalisation in its mission thread (before its next goal;
        a goal queued meanwhile waits). Its state is ``localizing`` from now on."""
        with self._lock:
            self._localize_asked.add(robot_id)
        state = self.localizer.states.set(robot_id, LOCALIZING)
        self.ensure(robot_id)
        return state

    def _needs_localisation(self, robot_id: str) -> bool:
        anchor = self.store.anchor(robot_id)
        return anchor is None or anchor.map_fingerprint != self.fingerprint

    def _asked(self, robot_id: str) -> bool:
        with self._lock:
            return robot_id in self._localize_asked

    def _localize_if_asked(self, robot_id: str) -> None:
        with self._lock:
            asked = robot_id in self._localize_asked
            self._localize_asked.discard(robot_id)
        if not asked:
            return
        try:
            self.localize(robot_id)
        except Canceled:  # the controller stops: the state is the one from before
            log.info("robot %s: relocalisation stopped: the controller is stopping", robot_id)
        except Exception as e:  # the state says lost, with the error; the loop goes on
            log.warning("robot %s: relocalisation failed: %s", robot_id, e)

    def _loop(self, robot_id: str) -> None:
        while not self.stop_event.is_set():
            self._localize_if_asked(robot_id)
            # a relocalisation asked for meanwhile goes first: the queue waits for it
            goal = self.store.wait_for_work(robot_id, timeout=0.2,
                                            held=lambda: self._asked(robot_id))
            if goal is None:
                continue
            stopped = False
            try:
                stopped = self._run(goal)
                if self.traffic is not None and not stopped and self._idle(robot_id):
                    self.traffic.park(robot_id)  # off the through-ways, if others drive
            except Exception:  # the loop must outlive any one goal
                log.exception("goal %s: the mission runner failed", goal.goal_id)
            finally:
                state = self.store.get(goal.goal_id).state
                if state.is_final or state is GoalState.PAUSED:
                    pass  # a paused goal waits for its resume; wait_for_work returns it then
                elif self.stop_event.is_set():
                    log.info("goal %s stays active: it resumes when the controller restarts",
                             goal.goal_id)
                elif stopped:  # paused and resumed before the mission saw it: run it again
                    log.info("goal %s resumed as its mission stopped: going on", goal.goal_id)
                else:
                    self._fail(goal.goal_id, GoalErrorCode.INTERNAL,
                               "the mission ended unresolved")

    def _fail(self, goal_id: str, code: GoalErrorCode, message: str) -> None:
        try:
            self.store.fail(goal_id, code, message[:2000])
            log.warning("goal %s failed: %s: %s", goal_id, code.value, message)
        except GoalFinalError:
            pass

    def _take_resuming(self, goal_id: str) -> bool:
        with self._lock:
            resumed = goal_id in self._resuming
            self._resuming.discard(goal_id)
        return resumed

    # one goal ------------------------------------------------------------------------------

    def _fresh_anchor(self, robot_id: str, reading: BaseReading, base: BusBase,
                      sensor: BusSensor) -> RobotAnchor:
        """The robot stands on the map node nearest its odometry (its first mission, or the
        first on a map switched to), turned by compass to the node's heading: the mission
        starts facing it (a robot a teach run or another map left facing elsewhere would
        otherwise turn and hop by a wrong compass-to-map offset); one whose odometry frame is
        unknown is relocalised instead. Raises Lost."""
        if reading.frame_unknown:
            loc = self.localize(robot_id, base=base, sensor=sensor)
            anchor = self.store.anchor(robot_id)
            if loc.lost or anchor is None:
                raise Lost(f"robot {robot_id} is lost: {loc.message}")
            return anchor
        node = nearest_node(self.map, reading.odometry)
        log.info("robot %s starts at node %d (nearest to its odometry %.2f, %.2f)", robot_id,
                 node, reading.odometry.x_m, reading.odometry.y_m)
        heading = self.map.node(node).pose.theta_rad
        if abs(math.remainder(reading.compass_rad - heading, math.tau)) > FACING_TOL_RAD:
            turn_to(base, heading, self.params.navigation)
            reading = base.last or reading
        anchor = RobotAnchor(node, None, reading.odometry, reading.compass_rad, self.fingerprint)
        self.store.set_anchor(robot_id, anchor)  # on disk before the robot moves
        return anchor

    def _start_from(self, goal: Goal, base: BusBase, sensor: BusSensor,
                    resumed: bool) -> tuple[RobotAnchor, tuple]:
        """The anchor the mission starts from, the robot brought onto it; and for a resumed
        goal, the nodes of its path before the anchor. A robot whose odometry frame is unknown
        and that has no anchor here is relocalised first. Raises CannotResume, Lost."""
        robot = goal.robot_id
        reading = base.stop()  # a zero command: the robot stands, the reply holds its odometry
        state = self.localizer.states.get(robot)
        if state is not None and state.state == LOST:
            raise Lost(f"robot {robot} is lost ({state.error}): relocalise it first "
                       f"(POST /api/v1/robots/{robot}/localize)")
        anchor = self.store.anchor(robot)
        if anchor is not None and anchor.map_fingerprint != self.fingerprint:
            if resumed:
                raise CannotResume(f"robot {robot} last stood on node {anchor.node} of another "
                                   "map than the planner serves now")
            anchor = None
        if anchor is None:
            return self._fresh_anchor(robot, reading, base, sensor), ()
        away_m = math.hypot(anchor.odometry.x_m - reading.odometry.x_m,
                            anchor.odometry.y_m - reading.odometry.y_m)
        # driven back in a straight line, so only from the anchor's node or a neighbour
        # (an edge is a line of sight), and not far
        # (an odometry in an unknown frame names no node: only the distance driven counts; nor
        # does one that has not moved since the anchor: after a teach run the map's frame is
        # the compass-held belief, and the odometry drifted metres from it)
        near = (anchor.node if reading.frame_unknown or away_m < ON_ANCHOR_M
                else nearest_node(self.map, reading.odometry))
        in_sight = near == anchor.node or anchor.node in self._adjacency.get(near, ())
        if away_m > self.params.max_return_m or not in_sight:
            if resumed:
                raise CannotResume(
                    f"robot {robot} is {away_m:.2f} m from where it stood on node "
                    f"{anchor.node}, nearest node {near}: too far to drive back by odometry "
                    f"(more than {self.params.max_return_m} m, or not from node "
                    f"{anchor.node} or a neighbour)")
            return self._fresh_anchor(robot, reading, base, sensor), ()
        driven = return_to_anchor(base, anchor, reading, self.params.navigation)
        if driven >= ON_ANCHOR_M:
            log.info("robot %s driven back %.2f m to node %d", robot, driven, anchor.node)
        # a goal that ran before (resumed after a restart or a pause) keeps the path it drove
        path = list(goal.path)
        if anchor.node in path:
            return anchor, tuple(path[:len(path) - 1 - path[::-1].index(anchor.node)])
        return anchor, ()

    def _run(self, goal: Goal) -> bool:
        """Run the goal's mission; True when it stopped without ending the goal (the goal
        was canceled or paused, or the controller is stopping)."""
        p, robot = self.params, goal.robot_id
        resumed = self._take_resuming(goal.goal_id)
        base = BusBase(self.session, robot, realtime=self.realtime, period_s=p.period_s,
                       timeout_s=p.base_timeout_s, counters=self.counters, stop=self.stop_event)
        # realtime: the next capture is taken while this one is recognised (used when no
        # command but the step's own went out since, and under a second old); lockstep:
        # each capture must follow the last command
        sensor = BusSensor(self.session, robot, timeout_s=p.sensor_timeout_s,
                           counters=self.counters,
                           prefetch_max_age_s=PREFETCH_MAX_AGE_S if self.realtime else None,
                           commands_sent=lambda: base.commands_sent, stop=self.stop_event)
        base.retry_window_s = sensor.retry_window_s = p.retry_window_s
        truth = BusTruth(self.session, robot, timeout_s=p.truth_timeout_s)
        local = PoolLocalNavigator(self.pool, self.models.model, p.navigator,
                                   job_timeout_s=p.job_timeout_s, job_prefix=goal.goal_id[:24],
                                   counters=self.counters, map_id=self.fingerprint)
        moved = False
        # the outcome: None = succeeded, a (code, message) = failed, "canceled" = left as is
        outcome: tuple[GoalErrorCode, str] | str | None = "canceled"
        try:
            gone = set(goal.route) - {n.id for n in self.map.nodes}
            if resumed and gone:
                raise CannotResume(f"node {min(gone)} is not in the map the planner "
                                   "serves now")
            # a goal from before the restart gives its base time to come back (a whole
            # system restarting starts the bases and the controller together)
            carried = resumed or goal.created_at < self.started_at
            if not (self.robots.wait_until(robot, True, p.resume_wait_s) if carried
                    else self.robots.alive(robot)):
                missing = (f"the base of robot {robot!r} did not come back within "
                           f"{p.resume_wait_s:g} s of the controller's restart" if carried
                           else f"the base of robot {robot!r} is not alive")
                raise CannotResume(missing) if resumed else ServiceMissing(missing)
            moved = True
            anchor, prefix = self._start_from(goal, base, sensor, resumed)
            log.info("goal %s %s: robot %s from node %d to node %d", goal.goal_id,
                     "resumed" if resumed else "active", robot, anchor.node, goal.target_node)
            route = goal.route
            for index in range(goal.waypoint_index or 0, len(route)):
                # a leg per waypoint, each from the node the last one reached
                if goal.waypoints:
                    self._set_waypoint(goal.goal_id, index)
                prefix = self._leg(goal, route[index], anchor, prefix, base, sensor, truth,
                                   local)
                anchor = self.store.anchor(robot) or anchor
            if goal.waypoints:
                self._set_waypoint(goal.goal_id, len(route))
            outcome = None
            log.info("goal %s: target reached", goal.goal_id)
        except Canceled:
            log.info("goal %s: mission stopped (%s)", goal.goal_id,
                     "controller stopping" if self.stop_event.is_set() else
                     self.store.get(goal.goal_id).state.value)
        except CannotResume as e:
            outcome = (GoalErrorCode.CONTROLLER_RESTARTED, str(e))
        except Lost as e:
            outcome = (GoalErrorCode.LOST, str(e))
        except _Unreachable as e:
            outcome = (GoalErrorCode.UNREACHABLE, str(e))
        except NodeNotReached as e:
            outcome = (GoalErrorCode.NODE_NOT_REACHED, str(e))
        except (ServiceMissing, NoWorkersError, JobTimeoutError) as e:
            outcome = (GoalErrorCode.SERVICE_MISSING, str(e))
        except JobFailedError as e:
            service_missing = e.code in MISSING_CODES
            outcome = (GoalErrorCode.SERVICE_MISSING if service_missing
                       else GoalErrorCode.INTERNAL, str(e))
        except BadReply as e:
            outcome = (GoalErrorCode.INTERNAL, str(e))
        finally:
            sensor.close()
            if moved:  # the robot stands still before the goal's end is announced
                self._stop_robot(base, goal.goal_id)
        if outcome is None:
            try:
                self.store.succeed(goal.goal_id)
                log.info("goal %s succeeded", goal.goal_id)
            except InvalidTransition:
                pass  # canceled or paused just as the last node was reached (a resume ends it)
        elif isinstance(outcome, tuple):
            self._fail(goal.goal_id, *outcome)
        return outcome == "canceled"

    def _leg(self, goal: Goal, target: int, anchor: RobotAnchor, prefix: tuple[int, ...],
             base: BusBase, sensor: BusSensor, truth: BusTruth,
             local: PoolLocalNavigator) -> tuple[int, ...]:
        """Drive from ``anchor`` to ``target``, recovering from nodes not reached
        (`shared.method.recovery`); returns the path driven so far (the next leg's prefix: every
        node but this leg's last)."""
        known = self.store.get(goal.goal_id)  # an earlier leg's (or run's) recoveries count
        recovery = RecoveryState(known.recoveries, list(known.blocked_edges))

        def drive(path: list[int], view: int | None, driven: tuple[int, ...]) -> list:
            feedback = MissionFeedback(
                self.store, goal.goal_id, goal.robot_id, self.map, self.fingerprint,
                reading=lambda: base.last, truth=truth,
                should_stop=self.stop_event.is_set, prefix=(*prefix, *driven))
            events = self.step_reports.wrap(feedback.events(), goal.robot_id, goal.goal_id,
                                            lambda: sensor.last_lines)
            if self.step_times is not None:
                events = timed_steps(events, self.step_times)
            if self.traffic is not None:
                events = self.traffic.gate(goal.robot_id, events, feedback.should_cancel)
            return run_mission(self.models.map_along(path), path[0], target, sensor, base,
                               local, params=self.params.navigation, events=events,
                               start_view=view, path=path)

        def recover(node: int, view: int | None, failed: int) -> tuple[int, int | None]:
            return self._recover(goal, node, view, failed, base, sensor, local)

        try:
            nodes, _ = navigate_with_recovery(
                self.map, anchor.node, target, drive=drive, recover=recover,
                params=self.params.recovery, state=recovery, start_view=anchor.view,
                on_recovery=lambda st: self._record_recovery(goal.goal_id, st))
        except (KeyError, NoPathError) as e:
            blocked = (f" (blocked for this goal: {recovery.blocked_edges})"
                       if recovery.blocked_edges else "")
            raise _Unreachable(f"node {target} is not reachable from node {anchor.node}"
                               f"{blocked}: {e}") from None
        return (*prefix, *nodes[:-1])

    def _record_recovery(self, goal_id: str, state: RecoveryState) -> None:
        with contextlib.suppress(InvalidTransition):  # canceled or paused: the mission
            self.store.update_feedback(goal_id, recoveries=state.recoveries,  # sees it next
                                       blocked_edges=state.blocked_edges)  # step

    def _recover(self, goal: Goal, node: int, view: int | None, failed: int, base: BusBase,
                 sensor: BusSensor, local: PoolLocalNavigator) -> tuple[int, int | None]:
        """Back off from the way to ``failed`` onto ``node`` (the robot's anchor, where it
        last stood) by odometry, then relocalise (`shared.method.recovery.relocalise_step`): the
        visual re-approach of ``node``, and when that fails the global relocalisation
        (``localize``). Returns the node the robot stands on and its model; raises
        NodeNotReached when it is on none."""
        anchor = self.store.anchor(goal.robot_id)
        reading = base.last or base.stop()
        if anchor is not None and anchor.node == node:
            back_m = return_to_anchor(base, anchor, reading, self.params.navigation)
            log.info("goal %s: backed off %.2f m towards node %d", goal.goal_id, back_m, node)
        return relocalise_step(
            node, lambda: self._reapproach(goal, node, view, base, sensor, local),
            lambda: self._localize_for(goal, base, sensor))

    def _localize_for(self, goal: Goal, base: BusBase,
                      sensor: BusSensor) -> tuple[int, int | None] | None:
        """The global relocalisation of the goal's robot (its anchor becomes the node found),
        as recovery's fallback: (node, view), or None when it is lost."""
        loc = self.localize(goal.robot_id, base=base, sensor=sensor,
                            should_cancel=lambda: self._stopped(goal.goal_id))
        return None if loc.lost or loc.node is None else (loc.node, loc.view)

    def _reapproach(self, goal: Goal, node: int, view: int | None, base: BusBase,
                    sensor: BusSensor, local: PoolLocalNavigator) -> int:
        """Re-approach ``node``, the node the robot backed off to, with the
        visual loops on the model it last reached it on (the best aligned with its heading
        when it has none), so the retry or the re-planned path starts from a known pose."""
        p = self.params.navigation
        full = self.models.map_along([node, node]).node(node)  # map_along skips a path's start
        if view is None:  # backed off onto a node it started on: face its best model
            view = full.best_aligned_view(base.compass_rad(), min_segments=p.min_model_segments,
                                          min_depth_m=p.min_model_depth_m)
            turn_to(base, full.view_direction_rad(view), p)
        # (else return_to_anchor turned it to the compass heading it had on the node, the
        # view's direction as the compass reads it: no map-frame offset to guess)
        servo_to(full, view, sensor, base, local, p,
                 MissionEvents(should_cancel=lambda: self._stopped(goal.goal_id)))
        reading = base.last or base.stop()
        self.store.set_anchor(goal.robot_id, RobotAnchor(
            node, view, reading.odometry, reading.compass_rad, self.fingerprint))
        return view

    def _stopped(self, goal_id: str) -> bool:
        goal = self.store.find(goal_id)
        return self.stop_event.is_set() or goal is None or goal.state is not GoalState.ACTIVE

    def _set_waypoint(self, goal_id: str, index: int) -> None:
        with contextlib.suppress(InvalidTransition):  # canceled or paused: the mission
            self.store.update_feedback(goal_id, waypoint_index=index)  # sees it next step

    def _stop_robot(self, base: BusBase, goal_id: str) -> None:
        try:
            base.stop()
        except (ServiceMissing, BadReply) as e:
            log.warning("goal %s: could not stop robot %s: %s", goal_id, base.robot_id, e)
