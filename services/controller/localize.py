"""Relocalisation in the controller (DESIGN §8, issue 10): a robot whose place is unknown turns
on the spot, names its node (``shared.method.relocalisation``: shortlist over every model, confirmed by
the worker pool) and servos onto it; its anchor becomes that node, so its next goal plans from
there.

When it runs, always in the robot's mission thread (a goal submitted meanwhile waits, queued):

- at start, for a base that reports ``frame_unknown`` odometry (STEREONAV_START_UNKNOWN) and has
  no anchor on this map: :class:`UnknownFrameWatcher` sees its odometry and asks for it; a goal
  that comes first relocalises the robot before it plans (``MissionRunner._start_from``);
- on an operator's request (``CONTROLLER_ROBOT_LOCALIZE``, ``POST /robots/{id}/localize``);
- when the mission loop's recovery asks: ``MissionRunner.localize(robot_id, base=, sensor=)``.

The robot's state is ``localizing`` meanwhile, then ``localized`` (node, view, confidence) or
``lost`` (the error says why; a goal of a lost robot fails with ``lost``, never planned from a
guess, until a relocalisation succeeds).
The states are kept in the goal store (:class:`Localisations`, issue #26): a restarted
controller shows each robot's last settled state (``localized`` or ``lost``; ``localizing`` is
never kept, so a relocalisation the restart cut short leaves the state it had before, as a
canceled one does), and knows the robots by their stored anchors again.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import zenoh

from services.common.goals.store import GoalStore, RobotAnchor
from services.controller.adapters import (
    BadReply,
    BusBase,
    BusCounters,
    BusSensor,
    PoolLocalNavigator,
)
from services.controller.maps import ModelCache
from services.controller.params import ControllerParams
from shared.bus import keys
from shared.bus.codec import WireError, decode
from shared.bus.pool import WorkerPool
from shared.bus.schemas import LocalisationStatus, Odometry, RecognitionJob
from shared.method.navigation import Canceled, MissionEvents
from shared.method.recognition import RecognitionResult
from shared.method.relocalisation import (
    ConfirmJob,
    Localisation,
    ModelIndex,
    RelocalisationParams,
    TurnViews,
    approach,
    load_or_build_index,
    locate,
    reach_named_node,
    servo_probe,
)
from shared.method.topomap import TopologicalMap

log = logging.getLogger(__name__)

LOCALIZING, LOCALIZED, LOST = "localizing", "localized", "lost"


@dataclass(frozen=True)
class RobotLocalisation:
    """A robot's relocalisation as the gateway shows it."""

    robot_id: str
    state: str  #: localizing | localized | lost
    node: int | None = None
    view: int | None = None
    confidence: float = 0.0
    error: str | None = None
    updated_at_s: float = 0.0

    def to_wire(self) -> LocalisationStatus:
        return LocalisationStatus(robot_id=self.robot_id, state=self.state, node=self.node,
                                  view=self.view, confidence=float(np.clip(self.confidence, 0, 1)),
                                  error=None if self.error is None else self.error[:2000],
                                  updated_at_s=self.updated_at_s)


class Localisations:
    """Every robot's latest relocalisation (thread-safe). While one is ``localizing``, the
    state it had before is kept: a relocalisation stopped half way (:meth:`abandon`) gives it
    back, so a canceled one leaves the robot as it was, never ``lost``. With a `store`, every
    settled state is kept there and the kept ones are the states at start."""

    def __init__(self, store: GoalStore | None = None) -> None:
        self._lock = threading.Lock()
        self._store = store
        self._items: dict[str, RobotLocalisation] = {}
        self._before: dict[str, RobotLocalisation | None] = {}
        for body in store.localisations() if store is not None else ():
            item = RobotLocalisation(
                robot_id=body["robot_id"], state=body["state"], node=body.get("node"),
                view=body.get("view"), confidence=float(body.get("confidence") or 0.0),
                error=body.get("error"), updated_at_s=float(body.get("updated_at_s") or 0.0))
            self._items[item.robot_id] = item

    def set(self, robot_id: str, state: str, **fields) -> RobotLocalisation:
        item = RobotLocalisation(robot_id, state, updated_at_s=time.time(), **fields)
        with self._lock:
            if state == LOCALIZING:
                if robot_id not in self._before:  # (asked for, then run: the first counts)
                    self._before[robot_id] = self._items.get(robot_id)
            else:
                self._before.pop(robot_id, None)
                if self._store is not None:  # on disk before anyone is told
                    self._store.set_localisation(asdict(item))
            self._items[robot_id] = item
        return item

    def abandon(self, robot_id: str) -> RobotLocalisation | None:
        """End a relocalisation that was stopped before it found anything: the robot's state
        is again the one it had before it began (none, when it had none)."""
        with self._lock:
            if robot_id not in self._before:
                return self._items.get(robot_id)
            before = self._before.pop(robot_id)
            if before is None:
                self._items.pop(robot_id, None)
            else:
                self._items[robot_id] = before
            return before

    def get(self, robot_id: str) -> RobotLocalisation | None:
        with self._lock:
            return self._items.get(robot_id)

    def all(self) -> list[RobotLocalisation]:
        with self._lock:
            return sorted(self._items.values(), key=lambda r: r.robot_id)


class PoolConfirmer:
    """``shared.method.relocalisation.Confirm`` over the worker pool: one job per (model, view) at
    view angle 0, the scale range of a robot near the node, all sent at once."""

    def __init__(self, pool: WorkerPool, params: RelocalisationParams, *, timeout_s: float,
                 prefix: str, counters: BusCounters | None = None) -> None:
        self.pool, self.params, self.timeout_s = pool, params, timeout_s
        self.prefix = keys.validate_id(prefix, "job prefix")[:40]
        self.counters = counters if counters is not None else BusCounters()
        self._ids = itertools.count()

    def __call__(self, turn: TurnViews, jobs: Sequence[ConfirmJob]) -> list[RecognitionResult]:
        batch = next(self._ids)
        msgs = [RecognitionJob(
            job_id=f"{self.prefix}-loc{batch}-{k}",
            scene_lines_px=turn.scenes_px[j.scene].astype(np.float32), node_id=j.node,
            view=j.view, angle_rad=0.0, scale_range=tuple(self.params.scale_range))
            for k, j in enumerate(jobs)]
        if not msgs:
            return []
        t0 = time.perf_counter()
        replies = self.pool.map(msgs, self.timeout_s)
        self.counters.add("job", n=len(msgs), nbytes=sum(m.scene_lines_px.nbytes for m in msgs),
                          seconds=time.perf_counter() - t0)
        try:
            return [RecognitionResult.from_dict(r.result) for r in replies]
        except (KeyError, TypeError, ValueError) as e:
            raise BadReply(f"a recognition worker returned an unusable result: {e!r}") from None


class Localizer:
    """Relocalises robots over the bus (see the module); one index of the map, built on first
    use from the planner's models and cached under ``cache_dir`` by the map's fingerprint."""

    def __init__(self, tmap: TopologicalMap, models: ModelCache, pool: WorkerPool,
                 store: GoalStore, params: ControllerParams, fingerprint: str, *,
                 cache_dir: Path | None, counters: BusCounters,
                 reloc_params: RelocalisationParams | None = None) -> None:
        self.map, self.models, self.pool, self.store = tmap, models, pool, store
        self.params, self.fingerprint, self.cache_dir = params, fingerprint, cache_dir
        self.counters = counters
        self.reloc = reloc_params or RelocalisationParams()
        self.states = Localisations(store)
        self._index: ModelIndex | None = None
        self._index_lock = threading.Lock()

    def index(self) -> ModelIndex:
        """The map's relocalisation index (its models fetched from the planner once)."""
        with self._index_lock:
            if self._index is None:
                self._index = load_or_build_index(
                    self.map, lambda n, v: self.models.model(n, v), self.fingerprint,
                    self.cache_dir)
            return self._index

    def run(self, robot_id: str, base: BusBase, sensor: BusSensor,
            should_cancel: Callable[[], bool] | None = None) -> Localisation:
        """Relocalise the robot: turn and capture, shortlist, confirm, approach the node; the
        anchor becomes that node. Raises what the ports and the pool raise (ServiceMissing,
        NoWorkersError, ...): the state is then ``lost`` too. Raises Canceled when
        `should_cancel` says so (the goal whose recovery asked was canceled or paused, the
        controller stops): the robot's state is then the one it had before, and its anchor
        is untouched — it was not found lost, its odometry from that anchor still holds."""
        self.states.set(robot_id, LOCALIZING)
        log.info("robot %s: relocalising (turning on the spot, %d views)", robot_id,
                 self.reloc.views)
        try:
            loc = self._run(robot_id, base, sensor, should_cancel)
        except Canceled:
            before = self.states.abandon(robot_id)
            log.info("robot %s: relocalisation stopped; its state is %s again", robot_id,
                     before.state if before is not None else "none")
            raise
        except Exception as e:
            self.states.set(robot_id, LOST, error=f"relocalisation failed: {e}")
            raise
        if loc.lost:
            self.states.set(robot_id, LOST, confidence=loc.confidence, error=loc.message)
            log.warning("robot %s is lost: %s", robot_id, loc.message)
        else:
            self.states.set(robot_id, LOCALIZED, node=loc.node, view=loc.view,
                            confidence=loc.confidence)
            log.info("robot %s localised on node %s (view %s, confidence %.2f)", robot_id,
                     loc.node, loc.view, loc.confidence)
        return loc

    def _run(self, robot_id: str, base: BusBase, sensor: BusSensor,
             should_cancel: Callable[[], bool] | None) -> Localisation:
        p = self.params
        index = self.index()
        confirm = PoolConfirmer(self.pool, self.reloc, timeout_s=p.job_timeout_s,
                                prefix=f"{robot_id}"[:24], counters=self.counters)
        local = PoolLocalNavigator(
            self.pool, self.models.model, p.navigator, job_timeout_s=p.job_timeout_s,
            job_prefix=f"{robot_id}"[:24], counters=self.counters)
        events = MissionEvents(should_cancel=should_cancel)
        probe = servo_probe(self._node_with_models, sensor, base, local, self.reloc,
                            p.navigation, events) if self.reloc.probe_steps > 0 else None

        def approach_named(named: Localisation) -> None:
            if named.node is None:
                raise ValueError("a lost robot has no node to approach")
            approach(named, self.models.map_along([named.node, named.node]), sensor, base,
                     local, p.navigation, events)

        loc = reach_named_node(
            lambda: locate(sensor, base, self.map, index, confirm, self.reloc,
                           nav_params=p.navigation, should_cancel=should_cancel, probe=probe),
            approach_named, self.reloc)
        if loc.lost or loc.node is None:
            return loc
        reading = base.stop()
        self.store.set_anchor(robot_id, RobotAnchor(loc.node, loc.view, reading.odometry,
                                                    reading.compass_rad, self.fingerprint))
        return loc

    def _node_with_models(self, node_id: int):
        """The map's node with its models (the loops' reference), fetched from the planner."""
        return self.models.map_along([node_id, node_id]).node(node_id)


class UnknownFrameWatcher:
    """Calls ``on_unknown(robot_id)`` once for each robot whose odometry says
    ``frame_unknown`` (its base started with STEREONAV_START_UNKNOWN) and ``needs(robot_id)``
    (no anchor on this map yet). A sample that does not decode is ignored."""

    def __init__(self, session: zenoh.Session, on_unknown: Callable[[str], object],
                 needs: Callable[[str], bool]) -> None:
        self._on_unknown, self._needs = on_unknown, needs
        self._asked: set[str] = set()
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(keys.ROBOT_ODOM_ALL, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            robot = keys.robot_id_from_odom_key(str(sample.key_expr))
            odom = decode(sample.payload.to_bytes(), expected=Odometry)
        except (keys.InvalidIdError, WireError, ValueError):
            return
        if not odom.frame_unknown:
            return
        with self._lock:
            if robot in self._asked:
                return
            self._asked.add(robot)
        if self._needs(robot):
            log.info("robot %s started in an unknown frame: relocalising it", robot)
            self._on_unknown(robot)

    def close(self) -> None:
        self._sub.undeclare()
