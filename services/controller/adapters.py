"""The method's ports (`shared.method.ports`) over the bus, for the controller's missions: the
bus is one implementation of them, the simulator in process (`shared.sim.robot`) another.

- :class:`BusSensor` — `StereoHead`: one ``robot_capture`` query per control step (head
  forward), or per model when a map is taught;
  with the realtime clock the next capture is asked for while this one is recognised.
- :class:`BusBase` — `Base`: one ``robot_cmd`` query per control period; the reply carries
  the odometry and compass after the command. With the ``realtime`` clock it paces the
  commands at the control period (10 Hz); in ``lockstep`` each reply is the next period.
- :class:`PoolLocalNavigator` — `LocalNavigator`: the three view angles of a step go through
  the worker pool at once (``WorkerPool.map``), one job per live worker (each job carries
  the scene once for its angles; one locates the angle predicted to score best, the others
  only score, :func:`plan_step`), and their results are combined by the same code as in
  process (`shared.method.local_navigation.LocalNavigator.finish`).
- :class:`BusTruth` — `GroundTruth`: the simulation's true pose (``sim_truth``), for
  residuals only.

A service that does not answer raises :class:`ServiceMissing` (the controller fails the goal
with ``service_missing``); the pool's own errors (NoWorkersError, JobTimeoutError) are left to
the caller, which treats them the same way.
"""

from __future__ import annotations

import itertools
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
import zenoh

from services.common import ServiceError, request
from shared.bus import keys
from shared.bus.pool import WorkerPool
from shared.bus.retry import Retry
from shared.bus.schemas import (
    CaptureReply,
    CaptureRequest,
    CaptureTruths,
    ErrorCode,
    Odometry,
    RecognitionJob,
    RecognitionReply,
    StereoModel,
    TruthPose,
    VelocityCommand,
)
from shared.method.camera import StereoRig
from shared.method.geometry import Pose2D
from shared.method.local_navigation import LocalNavigator, NavigationStep, NavigatorParams
from shared.method.recognition import RecognitionResult, as_unlocated, best_scoring
from shared.method.topomap import Node

log = logging.getLogger(__name__)

T = TypeVar("T")  #: what split_angles splits: angles (deg) or their indices

#: ErrorReply codes that mean "the service is not there (or not able to serve now)"
MISSING_CODES = frozenset({ErrorCode.TIMEOUT, ErrorCode.UNAVAILABLE})


class ServiceMissing(RuntimeError):
    """A service the mission needs did not answer (or answered that it cannot serve)."""


class BadReply(RuntimeError):
    """A service answered with something the controller cannot use."""


@dataclass
class BusCounters:
    """Queries a mission made and the bytes they moved (requests + replies), per kind."""

    queries: dict[str, int] = field(default_factory=dict)
    bytes: dict[str, int] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)

    def add(self, kind: str, n: int = 1, nbytes: int = 0, seconds: float = 0.0) -> None:
        self.queries[kind] = self.queries.get(kind, 0) + n
        self.bytes[kind] = self.bytes.get(kind, 0) + nbytes
        self.seconds[kind] = self.seconds.get(kind, 0.0) + seconds


def ask(session: zenoh.Session, what: str, key: str, msg, expected, timeout_s: float):
    """`services.common.request`, with "not there" errors turned into ServiceMissing."""
    try:
        return request(session, key, msg, expected, timeout_s=timeout_s)
    except ServiceError as e:
        if e.code in MISSING_CODES:
            raise ServiceMissing(f"{what} did not answer on {key}: {e.message}") from None
        raise BadReply(f"{what} answered {e.code} on {key}: {e.message}") from None


#: how long an idempotent request keeps being re-sent while its service is missing [s]. A
#: router restart takes the clients a few seconds to reconnect and re-declare; a mission
#: should ride that out, and fail with service_missing only when the service stays away.
RETRY_WINDOW_S = 30.0


def ask_retrying(session: zenoh.Session, what: str, key: str, msg, expected, timeout_s: float,
                 window_s: float = RETRY_WINDOW_S, stop: threading.Event | None = None):
    """`ask`, re-sending the same message while the service is missing, up to `window_s`
    (jittered backoff); gives up at once, raising the last ServiceMissing, once ``stop`` is
    set."""
    retry = Retry(stop, window_s=window_s)
    while True:
        try:
            return ask(session, what, key, msg, expected, min(timeout_s, window_s))
        except ServiceMissing as e:
            log.warning("%s; retrying", e)
            if not retry.wait():
                raise


class BusSensor:
    """`StereoHead` port: the sampled scene from the robot's sensor service (and, teaching, a
stereo edge model at a pan angle).

    ``prefetch_max_age_s`` (realtime clock only): as soon as a capture is returned the next
    one is asked for, so that it is taken while the recognition of this one runs; the next
    ``capture`` returns it if it was asked for at most that long ago and, given
    ``commands_sent`` (the base's command count), at most one command went out since (a
    visual step's own); else (the robot turned or drove open loop in between) it is dropped
    and a fresh one taken. None: every capture is taken when asked (lockstep: the scene must
    follow the last command).
    """

    def __init__(
        self, session: zenoh.Session, robot_id: str, *, timeout_s: float = 10.0,
        counters: BusCounters | None = None, prefetch_max_age_s: float | None = None,
        commands_sent: Callable[[], int] | None = None, stop: threading.Event | None = None,
    ) -> None:
        self._session, self.robot_id, self.timeout_s = session, robot_id, timeout_s
        self._key = keys.robot_capture(robot_id)
        self.counters = counters if counters is not None else BusCounters()
        self.last_scene_bytes = 0
        #: the last scene captured (the controller's step reports show it)
        self.last_lines: np.ndarray | None = None
        self.retry_window_s = RETRY_WINDOW_S
        self._stop = stop  #: ends a retry at once (the controller is stopping)
        self.prefetch_max_age_s = prefetch_max_age_s
        self._commands_sent = commands_sent
        self._pending: _Prefetch | None = None
        self.prefetched = 0  #: captures served from a prefetch
        self.stale = 0  #: prefetches dropped as too old

    def capture(self) -> np.ndarray:
        pending, self._pending = self._pending, None
        lines = None
        if pending is not None:
            fresh = time.monotonic() - pending.asked_at <= (self.prefetch_max_age_s or 0.0)
            if self._commands_sent is not None:
                fresh = fresh and self._commands_sent() - pending.commands_at <= 1
            lines = pending.result()  # its errors are this capture's
            if fresh:
                self.prefetched += 1
            else:
                self.stale += 1
                lines = None
        if lines is None:
            lines = self._capture_now()
        if self.prefetch_max_age_s is not None:
            sent = self._commands_sent() if self._commands_sent is not None else 0
            self._pending = _Prefetch(self._capture_now, sent)
        return lines

    def capture_model(self, pan_rad: float) -> np.ndarray:
        """`StereoHead`: the stereo edge model (N, 2, 3) m, capture camera frame, with the head
        panned by `pan_rad` (teaching a map): one ``robot_capture`` query asking for it."""
        reply = request(self._session, self._key,
                        CaptureRequest(robot_id=self.robot_id, pan_rad=pan_rad, want_model=True),
                        CaptureReply, timeout_s=self.timeout_s)
        if reply.model is None:
            raise BadReply(f"the sensor of {self.robot_id} sent no model")
        return np.asarray(reply.model.segments_cam_m, np.float32)

    def close(self) -> None:
        """Wait for a capture still in flight and drop it: a session must not close under a
        query its prefetch thread is still making (zenoh raises on the closed session)."""
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.wait(self.timeout_s + self.retry_window_s)

    def _capture_now(self) -> np.ndarray:
        t0 = time.perf_counter()
        reply = ask_retrying(self._session, f"the sensor of {self.robot_id}", self._key,
                             CaptureRequest(robot_id=self.robot_id, pan_rad=0.0), CaptureReply,
                             self.timeout_s, self.retry_window_s, self._stop)
        lines = self.last_lines = reply.scene.lines_px
        self.last_scene_bytes = int(lines.nbytes)
        self.counters.add("capture", nbytes=lines.nbytes, seconds=time.perf_counter() - t0)
        return lines


class _Prefetch:
    """One capture running on its own (daemon) thread; `result` waits for it."""

    def __init__(self, capture: Callable[[], np.ndarray], commands_at: int = 0) -> None:
        self.asked_at = time.monotonic()
        self.commands_at = commands_at  #: the base's command count when it was asked for
        self._done = threading.Event()
        self._lines: np.ndarray | None = None
        self._error: BaseException | None = None
        self._capture = capture
        threading.Thread(target=self._run, name="capture-prefetch", daemon=True).start()

    def _run(self) -> None:
        try:
            self._lines = self._capture()
        except BaseException as e:  # handed to whoever takes the result
            self._error = e
        finally:
            self._done.set()

    def wait(self, timeout_s: float) -> bool:
        return self._done.wait(timeout_s)

    def result(self) -> np.ndarray:
        self._done.wait()
        if self._error is not None:
            raise self._error
        assert self._lines is not None
        return self._lines


@dataclass(frozen=True)
class BaseReading:
    """What the base said after a command: odometry (believed pose) and compass heading."""

    odometry: Pose2D
    compass_rad: float
    stamp_s: float
    #: the odometry is in an arbitrary frame, not the map's (STEREONAV_START_UNKNOWN)
    frame_unknown: bool = False


def reading_from_odometry(odom: Odometry) -> BaseReading:
    pose = Pose2D(odom.x_m, odom.y_m, odom.theta_rad)
    compass = odom.compass_theta_rad
    if compass is None:
        raise BadReply("the base's reply to a command carries no compass reading")
    return BaseReading(pose, compass, odom.stamp_s, odom.frame_unknown)


class BusBase:
    """`Base` port: velocity commands to the robot's base service, one query per period.

    ``realtime``: commands are spaced by ``period_s`` of wall-clock time (the base integrates
    on the wall clock); ``stop`` (a threading.Event) cuts a pacing wait short.
    """

    def __init__(
        self, session: zenoh.Session, robot_id: str, *, realtime: bool = False,
        period_s: float = 0.1, timeout_s: float = 5.0, counters: BusCounters | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        self._session, self.robot_id = session, robot_id
        self.realtime, self.period_s, self.timeout_s = realtime, period_s, timeout_s
        self._key = keys.robot_cmd(robot_id)
        self._seq = itertools.count(1)
        self._next_send = 0.0
        self._stop = stop
        self.counters = counters if counters is not None else BusCounters()
        self.last: BaseReading | None = None
        self.retry_window_s = RETRY_WINDOW_S
        self.commands_sent = 0  #: commands answered so far (the sensor's prefetch reads it)

    def command(self, vx_mps: float, vy_mps: float, omega_radps: float) -> None:
        self._send(vx_mps, vy_mps, omega_radps)

    def stop(self) -> BaseReading:
        """A zero command: the robot stands still (also how the controller reads odometry)."""
        return self._send(0.0, 0.0, 0.0)

    def compass_rad(self) -> float:
        if self.last is None:
            self.stop()
        assert self.last is not None
        return self.last.compass_rad

    def _send(self, vx: float, vy: float, omega: float) -> BaseReading:
        if self.realtime:  # one command per period: wait for the slot, never catch up
            now = time.monotonic()
            if now < self._next_send:
                if self._stop is not None:
                    self._stop.wait(self._next_send - now)
                else:
                    time.sleep(self._next_send - now)
            self._next_send = max(self._next_send, now) + self.period_s
        t0 = time.perf_counter()
        cmd = VelocityCommand(vx_mps=float(vx), vy_mps=float(vy), omega_radps=float(omega),
                              stamp_s=time.time(), seq=next(self._seq))
        # the base applies a command once: a re-sent one (same seq and stamp) is only answered
        odom = ask_retrying(self._session, f"the base of {self.robot_id}", self._key, cmd,
                            Odometry, self.timeout_s, self.retry_window_s, self._stop)
        self.counters.add("cmd", seconds=time.perf_counter() - t0)
        self.last = reading_from_odometry(odom)
        self.commands_sent += 1
        return self.last


class BusTruth:
    """The simulation's ground truth of one robot and of the map's capture poses (evaluation
    only: residuals). The map the controller holds has no true pose; the simulator serves
    them while it runs (DESIGN §9)."""

    def __init__(self, session: zenoh.Session, robot_id: str, *, timeout_s: float = 2.0) -> None:
        self._session, self.robot_id, self.timeout_s = session, robot_id, timeout_s
        self._key = keys.sim_truth(robot_id)
        self._captures: CaptureTruths | None = None

    def capture_pose(self, node_id: int, map_fingerprint: str) -> Pose2D:
        """Node `node_id`'s true capture pose on the map of `map_fingerprint` (asked once
        per mission, then kept); raises ServiceMissing / BadReply when the simulation does
        not say, or says it of another map."""
        if self._captures is None:
            self._captures = ask(self._session, "the simulation's capture truth",
                                 keys.SIM_CAPTURE_TRUTH, None, CaptureTruths, self.timeout_s)
        c = self._captures
        if c.map_fingerprint != map_fingerprint:
            raise BadReply("the simulation's capture truth is of another map")
        if not 0 <= node_id < len(c.x_m):
            raise BadReply(f"the simulation's capture truth has no node {node_id}")
        return Pose2D(c.x_m[node_id], c.y_m[node_id], c.theta_rad[node_id])

    def pose(self) -> Pose2D:
        """Raises ServiceMissing / BadReply when the simulation does not say."""
        t = ask(self._session, f"the simulation truth of {self.robot_id}", self._key, None,
                 TruthPose, self.timeout_s)
        return Pose2D(t.x_m, t.y_m, t.theta_rad)


ModelFetcher = Callable[[int, int], np.ndarray]
"""(node id, view) -> the stored 3D stereo edge model (N, 2, 3) m."""


def planner_model_fetcher(session: zenoh.Session, *, timeout_s: float = 10.0) -> ModelFetcher:
    """Models from the planner's ``planner_model(node, view)`` queryable."""

    def fetch(node_id: int, view: int) -> np.ndarray:
        msg = ask(session, "the planner", keys.planner_model(node_id, view), None, StereoModel,
                   timeout_s)
        return np.asarray(msg.segments_cam_m, dtype=np.float64)

    return fetch


class PoolLocalNavigator:
    """`LocalNavigator` port whose recognition runs on the worker pool.

    ``begin`` takes the reference model from the node (or fetches it when the node carries
    only its pan): its centroid depth schedules the gains, as in process; each ``step`` sends
    the scene with the three view angles of the coarse-to-fine state, split over the live
    workers (:meth:`jobs`), and combines their results.
    """

    def __init__(
        self,
        pool: WorkerPool,
        fetch_model: ModelFetcher,
        params: NavigatorParams | None = None,
        *,
        rig: StereoRig | None = None,
        job_timeout_s: float = 30.0,
        job_params: dict[str, float] | None = None,
        job_prefix: str = "nav",
        counters: BusCounters | None = None,
        map_id: str = "",
    ) -> None:
        self._pool = pool
        self._map_id = map_id
        self._fetch = fetch_model
        self._nav = LocalNavigator(params, rig=rig)
        self.job_timeout_s = job_timeout_s
        self._job_params = dict(job_params or {})
        self._prefix = keys.validate_id(job_prefix, "job prefix")[:40]
        self._step_ids = itertools.count()
        self._ref: tuple[int, int] | None = None
        self.counters = counters if counters is not None else BusCounters()

    @property
    def state(self):
        return self._nav.state

    @property
    def gains(self):
        return self._nav.gains

    def begin(self, node: Node, view: int) -> None:
        model = node.models[view]
        segments = model.segments_cam_m if model.n_segments else self._fetch(node.id, view)
        self._nav.set_model(segments, key=(node.id, view))
        self._ref = (node.id, view)

    def jobs(self, scene_lines_px: np.ndarray) -> list[RecognitionJob]:
        """This step's jobs (see :func:`plan_step`): the scene against the model at
        (−a, 0, +a), one job per live worker (at most one per angle), each carrying the scene
        once for its angles and the scale range of the temporal coherence."""
        return self._planned(scene_lines_px)[0]

    def _planned(self, scene_lines_px: np.ndarray) -> tuple[list[RecognitionJob], list[JobPlan]]:
        if self._ref is None:
            raise RuntimeError("no reference model: call begin() first")
        angles = self._nav.job_angles()
        plans = plan_step(len(angles), len(self._pool.live_workers()),
                          predicted_best(self._nav.state.scores))
        step = next(self._step_ids)
        return [self._job(f"{step}-{k}", scene_lines_px, [angles[i] for i in plan.angles],
                          scores_only=not plan.locate)
                for k, plan in enumerate(plans)], plans

    def _job(self, tag: str, scene_lines_px: np.ndarray, angles_deg: Sequence[float], *,
             scores_only: bool = False) -> RecognitionJob:
        node_id, view = self._ref  # type: ignore[misc]  # set by begin(), checked by _planned
        return RecognitionJob(
            job_id=f"{self._prefix}-{tag}", scene_lines_px=scene_lines_px,
            node_id=node_id, view=view, angle_rad=math.radians(angles_deg[0]),
            params=self._job_params,
            more_angles_rad=tuple(math.radians(a) for a in angles_deg[1:]),
            scale_range=self._nav.scale_range() or (), locate_best_only=True,
            scores_only=scores_only, map_id=self._map_id,
        )

    def step(self, scene_lines_px: np.ndarray) -> NavigationStep:
        jobs, plans = self._planned(scene_lines_px)
        results = self._run(jobs, [p.angles for p in plans], "job")
        best = best_scoring(results)
        if not results[best].located:
            # the prediction missed: one more job locates the best angle, and the located
            # one is kept as in process, scores and labels only
            results = [as_unlocated(r) if r.located else r for r in results]
            angle = self._nav.job_angles()[best]
            again = self._job(f"{next(self._step_ids)}-again", scene_lines_px, [angle])
            results[best] = self._run([again], [(0,)], "job_again")[0]
        return self._nav.finish(results)

    def _run(self, jobs: list[RecognitionJob], angles: list[tuple[int, ...]],
             kind: str) -> list[RecognitionResult]:
        """The jobs through the pool; their results in the order of the angle indices."""
        t0 = time.perf_counter()
        replies = self._pool.map(jobs, self.job_timeout_s)
        self.counters.add(kind, n=len(jobs), nbytes=sum(j.scene_lines_px.nbytes for j in jobs),
                          seconds=time.perf_counter() - t0)
        out: dict[int, RecognitionResult] = {}
        try:
            for job, idx, r in zip(jobs, angles, replies, strict=True):
                for k, d in zip(idx, _results_of(job, r), strict=True):
                    out[k] = RecognitionResult.from_dict(d)
        except (KeyError, TypeError, ValueError) as e:
            raise BadReply(f"a recognition worker returned an unusable result: {e!r}") from None
        return [out[k] for k in sorted(out)]


@dataclass(frozen=True)
class JobPlan:
    """One job of a control step: the indices of the step's angles it carries, and whether
    it locates (position and scale at its best-scoring angle) or only scores them."""

    angles: tuple[int, ...]
    locate: bool


def plan_step(n_angles: int, workers: int, predicted: int) -> list[JobPlan]:
    """How a step's angles go to the workers.

    One worker: one job with every angle, locating the best. Two or more: the angle
    predicted to score best alone, located, and the others split over the other workers,
    scores only. A step then labels each angle once and runs one position/scale search, as
    in process (when both workers located their own best angle, the second search and a
    second labelling of the scene were work done twice: issue 11's 0.6× throughput on
    2 workers); a missed prediction costs one more job (:meth:`PoolLocalNavigator.step`).
    """
    if workers <= 1 or n_angles <= 1:
        return [JobPlan(tuple(range(n_angles)), True)]
    predicted = min(max(predicted, 0), n_angles - 1)
    rest = [k for k in range(n_angles) if k != predicted]
    return [JobPlan((predicted,), True), *(JobPlan(tuple(g), False)
                                           for g in split_angles(rest, workers - 1))]


def predicted_best(scores: Sequence[float] | None) -> int:
    """The angle index (−a, 0, +a) likely to score best this step: the best of the level's
    smoothed scores, the centre on a new level (a level is left for a finer one when b0 was
    on top)."""
    if scores is None or not len(scores):
        return 1
    return int(np.argmax(scores))


def split_angles(angles: Sequence[T], workers: int) -> list[list[T]]:
    """The angles in `min(workers, len(angles))` (at least 1) consecutive groups of sizes as
    equal as possible, the larger first: 3 angles over 2 workers are [[−a, 0], [+a]]."""
    n = max(1, min(workers, len(angles)))
    size, extra = divmod(len(angles), n)
    out: list[list[T]] = []
    start = 0
    for k in range(n):
        end = start + size + (1 if k < extra else 0)
        out.append(list(angles[start:end]))
        start = end
    return out


def _results_of(job: RecognitionJob, reply: RecognitionReply) -> list[dict]:
    """A reply's result maps, one per angle of its job (ValueError when the count is off)."""
    results = [reply.result, *reply.more_results]
    if len(results) != 1 + len(job.more_angles_rad):
        raise ValueError(f"job {job.job_id} asked {1 + len(job.more_angles_rad)} angles, "
                         f"the reply holds {len(results)} results")
    return results
