"""The base service: a HolonomicBase driven by velocity commands over the bus.

Clocks (DESIGN §5):

- ``lockstep``: each command is held for exactly one control period (0.1 s of simulated
  time) before the reply; nothing moves between commands. Deterministic: the base's noise is
  seeded from (world seed, robot id), so the same commands give the same poses.
- ``realtime``: a command becomes the current velocity when it arrives and the base integrates
  it on the wall clock (10 Hz loop, plus exactly up to each arrival and each truth query). A
  command is held for at most ``command_timeout_s`` (0.5 s): without a newer one the base
  stops (safety stop). Replies then carry the pose at arrival.

The start pose is the true pose of map node ``start_node``, asked from the planner (waiting
for it to come up), unless ``start_pose`` is set, or ``sim_state_path`` holds the state a
previous run of this base left (a restarted base resumes its robot: see sim_state).

``start_unknown`` (STEREONAV_START_UNKNOWN=1, the kidnapped robot of issue 10): the odometry
is reported in an arbitrary frame, the map's moved by a random rigid transform drawn once
per robot, and every Odometry says ``frame_unknown``; the compass stays absolute. The
controller relocalises such a robot before its first goal.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable

import numpy as np
import zenoh

from services.base import sim_state
from services.base.capture_truth import CaptureTruthSource
from services.base.sim_state import BaseState
from services.common import (
    QueryServer,
    ServiceError,
    ServiceSettings,
    StartupError,
    StopFlag,
    request,
    service_rng,
    serving,
)
from shared.bus import keys
from shared.bus.codec import WireError, decode, encode
from shared.bus.retry import Backoff, Retry
from shared.bus.schemas import (
    Compass,
    ErrorCode,
    NodeInfo,
    Odometry,
    TruthPose,
    VelocityCommand,
)
from shared.bus.session import open_session
from shared.method.geometry import Pose2D, compose
from shared.sim.base import BaseParams, HolonomicBase
from shared.sim.collision import Collision, CollisionLog
from shared.sim.profiles import sim_profile

log = logging.getLogger(__name__)

COMMAND_TIMEOUT_S = 0.5  #: realtime: a command older than this counts as zero [s]
REALTIME_PERIOD_S = 0.1  #: realtime integration / publication period [s]


class SimulatedBase:
    """The base's state machine, free of Zenoh: commands in, poses out.

    ``clock`` is the wall clock of realtime mode (monotonic seconds).
    """

    def __init__(
        self,
        settings: ServiceSettings,
        start: Pose2D,
        *,
        params: BaseParams | None = None,
        clock: Callable[[], float] = time.monotonic,
        command_timeout_s: float = COMMAND_TIMEOUT_S,
        blocked: Callable[[Pose2D], bool] | None = None,
    ) -> None:
        # the profile's noise (doubled under `double`); the compass field is the world's
        params = params or sim_profile(settings.profile).base_params(settings.base_noise)
        self.base = HolonomicBase(service_rng(settings, "base"), params, start,
                                  world_seed=settings.world_seed, blocked=blocked)
        self.realtime = settings.clock == "realtime"
        self._clock = clock
        self._timeout_s = command_timeout_s
        self._t0 = clock()
        self._advanced_to = 0.0  # realtime: simulated time integrated so far [s]
        self._cmd = (0.0, 0.0, 0.0)
        self._cmd_until = 0.0  # realtime: when the current command expires [s]
        self.cmd_seq: int | None = None
        self._last_cmd_id: tuple[int | None, float] | None = None
        self.commands = 0
        #: STEREONAV_START_UNKNOWN: the odometry is reported in this frame (the map's frame
        #: moved by a random rigid transform, drawn once per robot), flagged `frame_unknown`
        self.odometry_frame = unknown_frame(service_rng(settings, "odometry-frame")) \
            if settings.start_unknown else None

    @property
    def time_s(self) -> float:
        return self.base.time_s

    def command(self, cmd: VelocityCommand) -> None:
        """Apply a command: lockstep holds it one period, realtime makes it current.

        A command re-sent after a lost reply (the same seq and stamp as the last one) is not
        applied again: the controller retries commands across a bus outage."""
        if cmd.seq is not None and (cmd.seq, cmd.stamp_s) == self._last_cmd_id:
            return
        self._last_cmd_id = (cmd.seq, cmd.stamp_s)
        self.commands += 1
        self.cmd_seq = cmd.seq
        if not self.realtime:
            self.base.command(cmd.vx_mps, cmd.vy_mps, cmd.omega_radps)
            return
        now = self.advance()
        self._cmd = (cmd.vx_mps, cmd.vy_mps, cmd.omega_radps)
        self._cmd_until = now + self._timeout_s

    def advance(self) -> float:
        """Realtime: integrate up to the wall clock now (the current command until it expires,
        then rest). Returns the simulated time. Lockstep: nothing moves."""
        if not self.realtime:
            return self.base.time_s
        now = self._clock() - self._t0
        start = self._advanced_to
        if now <= start:
            return start
        moving_until = min(now, self._cmd_until)
        if moving_until > start and any(v != 0.0 for v in self._cmd):
            self.base.command(*self._cmd, dt_s=moving_until - start)
            start = moving_until
        if now > start:
            self.base.command(0.0, 0.0, 0.0, dt_s=now - start)  # at rest: no noise
        self._advanced_to = now
        return now

    def snapshot(self, robot_id: str) -> BaseState:
        """What a restarted base needs to resume this robot (see sim_state)."""
        return BaseState(robot_id, self.base.true_pose, self.base.odometry, self.base.time_s,
                         self._last_cmd_id, self.commands)

    def restore(self, state: BaseState) -> None:
        self.base.restore(state.true_pose, state.odometry, state.time_s)
        self._last_cmd_id, self.commands = state.last_cmd, state.commands
        self._advanced_to = state.time_s  # realtime: the wall clock starts again from here
        self._t0 = self._clock() - state.time_s

    def odometry(self, compass_rad: float | None = None) -> Odometry:
        p = self.base.odometry
        if self.odometry_frame is not None:
            p = compose(self.odometry_frame, p)
        return Odometry(
            x_m=p.x_m, y_m=p.y_m, theta_rad=p.theta_rad, stamp_s=self.base.time_s,
            cmd_seq=self.cmd_seq, compass_theta_rad=compass_rad,
            frame_unknown=self.odometry_frame is not None,
        )

    def truth(self) -> TruthPose:
        p = self.base.true_pose
        return TruthPose(x_m=p.x_m, y_m=p.y_m, theta_rad=p.theta_rad, stamp_s=self.base.time_s)


class FleetContacts:
    """This robot's collisions with the others of the fleet (DESIGN §12): the other bases'
    true poses as they publish them, checked against ours at every change of it."""

    def __init__(self, robot_id: str) -> None:
        self.robot_id = robot_id
        self.log = CollisionLog()
        self._others: dict[str, Pose2D] = {}
        self._lock = threading.Lock()

    def note(self, robot_id: str, truth: TruthPose) -> None:
        if robot_id != self.robot_id:
            with self._lock:
                self._others[robot_id] = Pose2D(truth.x_m, truth.y_m, truth.theta_rad)

    def check(self, own: Pose2D, time_s: float) -> list[Collision]:
        """The collisions of this robot that begin now (logged as warnings)."""
        with self._lock:
            poses = {**self._others, self.robot_id: own}
            new = [c for c in self.log.observe(poses, time_s)
                   if self.robot_id in (c.robot_a, c.robot_b)]
        for c in new:
            log.warning("collision: robots %s and %s at %.1f s, (%.2f, %.2f) m", c.robot_a,
                        c.robot_b, c.time_s, c.x_m, c.y_m)
        return new


def unknown_frame(rng: np.random.Generator) -> Pose2D:
    """A random rigid transform (up to 50 m away, any rotation) to report odometry in."""
    return Pose2D(float(rng.uniform(-50.0, 50.0)), float(rng.uniform(-50.0, 50.0)),
                  float(rng.uniform(-math.pi, math.pi)))


def start_pose(
    session: object, settings: ServiceSettings, stop_event: StopFlag, *,
    backoff: Backoff | None = None, truth: CaptureTruthSource | None = None,
) -> Pose2D | None:
    """``settings.start_pose``, or the true capture pose of ``start_node`` (``truth``, the
    simulator's; its believed pose where the map has no truth) once the planner serves it
    (waits for the planner, with jittered backoff; None if stopped first). Raises
    StartupError for a node the map lacks."""
    if settings.start_pose is not None:
        return settings.start_pose
    key = keys.planner_node(settings.start_node)
    retry = Retry(stop_event, backoff=backoff)
    waited = 0
    while not stop_event.is_set():
        try:
            node = request(session, key, None, NodeInfo, timeout_s=2.0)  # type: ignore[arg-type]
        except ServiceError as e:
            if e.code == ErrorCode.NOT_FOUND:
                raise StartupError(f"start node {settings.start_node}: {e.message}") from None
            if waited % 10 == 0:
                log.info("waiting for the planner to give start node %d (%s)",
                         settings.start_node, e)
            waited += 1
            retry.wait()
            continue
        true = truth.pose(settings.start_node) if truth is not None else None
        if true is None:  # a map without its simulator's truth: the robot's belief
            log.info("no capture truth for start node %d: starting at its believed pose",
                     settings.start_node)
            return Pose2D(node.x_m, node.y_m, node.theta_rad)
        return true
    return None


#: how often an idle lockstep base republishes its odometry [s]
HEARTBEAT_PERIOD_S = 0.5


def run(settings: ServiceSettings, stop_event: threading.Event, *,
        blocked: Callable[[Pose2D], bool] | None = None) -> None:
    """Serve the simulated base of ``settings.robot_id`` until ``stop_event`` is set.
    ``blocked``: where the robot would collide (tests: obstacles not in the map; see
    ``HolonomicBase``)."""
    robot = settings.robot_id
    state_path = settings.sim_state_path
    kept = sim_state.load(state_path, robot) if state_path is not None else None
    with open_session(settings.bus) as session:
        captures = CaptureTruthSource(settings)
        start = kept.true_pose if kept is not None else start_pose(session, settings,
                                                                   stop_event, truth=captures)
        if start is None:
            return
        sim = SimulatedBase(settings, start, blocked=blocked)
        if kept is not None:
            sim.restore(kept)
            log.info("resuming %s from %s: %s at %.1f s", robot, state_path, start, kept.time_s)

        def keep() -> None:
            if state_path is not None:
                sim_state.save(state_path, sim.snapshot(robot))
        pub_odom = session.declare_publisher(keys.robot_odom(robot))
        pub_compass = session.declare_publisher(keys.robot_compass(robot))
        pub_truth = session.declare_publisher(keys.sim_truth(robot))

        fleet = FleetContacts(robot)

        def on_other_truth(sample: zenoh.Sample) -> None:
            try:
                other = keys.robot_id_from_truth_key(str(sample.key_expr))
                fleet.note(other, decode(sample.payload.to_bytes(), expected=TruthPose))
            except (keys.InvalidIdError, WireError) as e:
                log.warning("ignoring a true pose on %s: %s", sample.key_expr, e)
        truth_sub = session.declare_subscriber(keys.SIM_TRUTH_ALL, on_other_truth)

        def publish(compass_rad: float) -> None:
            pub_odom.put(encode(sim.odometry()))
            pub_compass.put(encode(Compass(theta_rad=compass_rad, stamp_s=sim.time_s)))
            pub_truth.put(encode(sim.truth()))
            fleet.check(sim.base.true_pose, sim.time_s)

        def on_cmd(cmd: VelocityCommand, key: str) -> Odometry:
            sim.command(cmd)
            keep()  # before the reply: a command answered is a command kept
            compass = sim.base.compass_rad()
            publish(compass)
            return sim.odometry(compass)

        def on_truth(_: None, key: str) -> TruthPose:
            sim.advance()
            return sim.truth()

        def tick() -> None:
            sim.advance()
            keep()
            publish(sim.base.compass_rad())

        server = QueryServer(session)
        server.add(keys.robot_cmd(robot), VelocityCommand, on_cmd)
        server.add(keys.sim_truth(robot), None, on_truth)
        server.add(keys.SIM_CAPTURE_TRUTH, None, captures.reply)
        keep()
        publish(sim.base.compass_rad())
        with serving(session, server, "base", settings.instance):
            log.info("base of %s at %s, %s clock", robot, start, settings.clock)
            if sim.realtime:
                server.serve(stop_event, tick=tick, tick_period_s=REALTIME_PERIOD_S)
            else:
                # lockstep: time stands still between commands, but late subscribers (the
                # gateway's robot list) still learn the pose. Odometry only: a compass reading
                # draws noise and would make lockstep runs depend on wall-clock timing.
                server.serve(stop_event, tick=lambda: pub_odom.put(encode(sim.odometry())),
                             tick_period_s=HEARTBEAT_PERIOD_S)
        truth_sub.undeclare()
        log.info("base stopped after %d commands, %d collisions", sim.commands,
                 sum(robot in (c.robot_a, c.robot_b) for c in fleet.log.collisions))
