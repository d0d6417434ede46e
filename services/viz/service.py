"""The viz service (issue #12): a live Foxglove view of the bus, and MCAP recordings.

It subscribes to the robots' odometry and truth, the controller's step reports and goal
statuses (with a recording: to every stereonav key), and

- serves the Foxglove WebSocket protocol (the Foxglove SDK's server) with the topics of
  :mod:`services.viz.bridge` (``/map`` and ``/world`` are sent again to each client that
  subscribes to them: they are static and a late viewer needs them);
- with a recording file, writes every bus message and those topics into one MCAP file.

What it asks: the planner's map summary and nodes (retried until they come; the world is
generated from the summary's seed for ``/world`` and the floor plan) and, once per reference
model, that model (for ``/robots/<id>/match``). Those replies are recorded as well, so that a
replay answers them without the planner.

Zenoh's callbacks only queue the sample; one thread takes it, gives it its log time, records
and converts it, in arrival order (so the log times of a recording never decrease, also
while the map is being fetched; a log time is when the view took the message, at most the
queue's delay after it arrived).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import foxglove
import numpy as np
import zenoh

from services.common import ServiceError, ServiceSettings, declare_service_token
from services.viz import DEFAULT_PORT
from services.viz.bridge import VIEW_KEYS, BusDispatcher, FoxgloveBridge
from services.viz.format import KIND_REPLY, is_bus_topic
from services.viz.foxglove_messages import floor_plan_walls
from services.viz.recording import BusRecorder, LogClock, open_recording
from services.viz.ros2_recording import Ros2Recording, ros2_path
from shared.bus import keys
from shared.bus.codec import WireError, decode
from shared.bus.retry import Backoff, Retry
from shared.bus.schemas import ErrorReply, MapNodes, MapSummary, StereoModel
from shared.bus.session import open_session

log = logging.getLogger(__name__)

MODEL_RETRY_S = 10.0  #: a model the planner did not serve is asked again after this [s]


@dataclass(frozen=True)
class VizSettings:
    """Where the view is served and what is recorded."""

    #: Foxglove WebSocket port (0: any free port; None: no server, e.g. a recorder only)
    port: int | None = DEFAULT_PORT
    host: str = "127.0.0.1"
    #: MCAP file to record into (None: no recording)
    record_path: str | None = None
    #: also write its ROS 2 twin beside it (``services.viz.ros2_recording``)
    record_ros2: bool = False
    #: the most to wait between two map queries while the planner is missing (the waits back
    #: off, jittered, up to it) [s]
    map_retry_s: float = 1.0
    query_timeout_s: float = 5.0
    #: bus samples waiting to be converted; past this the oldest is dropped (and counted)
    inbox_size: int = 20_000

    def __post_init__(self) -> None:
        if self.port is not None and not 0 <= self.port <= 65535:
            raise ValueError(f"foxglove port {self.port}: expected 0..65535")
        if self.port is None and self.record_path is None:
            raise ValueError("the viz service needs a port to serve or a file to record into")


class Viz:
    """The running view: ``start`` (server, subscriptions), ``announce`` (readiness),
    ``serve`` (until stopped), ``close``."""

    def __init__(self, session: zenoh.Session, settings: ServiceSettings,
                 viz: VizSettings) -> None:
        self.session, self.settings, self.viz = session, settings, viz
        self.context = foxglove.Context()
        self.clock = LogClock()
        self.writer = (open_recording(viz.record_path, self.context)
                       if viz.record_path else None)
        self.recorder = BusRecorder(self.context) if self.writer is not None else None
        self.ros2 = (Ros2Recording(ros2_path(viz.record_path))
                     if viz.record_path and viz.record_ros2 else None)
        self.bridge = FoxgloveBridge(self.context)
        self.dispatcher = BusDispatcher(self.bridge, self._model, self.recorder, self.ros2)
        self.server: Any = None
        self.dropped = 0
        self._inbox: queue.Queue[tuple[Any, ...]] = queue.Queue(viz.inbox_size)
        self._models: dict[tuple[int, int], np.ndarray] = {}
        self._model_retry: dict[tuple[int, int], float] = {}
        self._subs: list[Any] = []
        self._token: Any = None
        self._next_map_try = 0.0
        self._map_retry = Retry(backoff=Backoff(first_s=min(0.25, self.viz.map_retry_s),
                                                max_s=self.viz.map_retry_s))
        #: the log time of the sample being handled (None between samples)
        self._now_ns: int | None = None

    # lifetime ------------------------------------------------------------------------------

    def start(self) -> None:
        if self.viz.port is not None:
            self.server = foxglove.start_server(
                name="stereonav", host=self.viz.host, port=self.viz.port,
                context=self.context, server_listener=_Listener(self._enqueue),
                # raw bus channels go to the recording only: Foxglove cannot decode msgpack
                channel_filter=lambda ch: not is_bus_topic(ch.topic))
            log.info("Foxglove WebSocket server on ws://%s:%d", self.viz.host, self.server.port)
        exprs = (keys.ALL,) if self.recorder is not None else VIEW_KEYS
        for expr in exprs:
            self._subs.append(self.session.declare_subscriber(expr, self._on_sample))
        if self.writer is not None:
            log.info("recording the bus into %s", self.viz.record_path)

    def announce(self) -> None:
        """Declare the readiness token (once started)."""
        self._token = declare_service_token(self.session, "viz", self.settings.instance)

    @property
    def port(self) -> int | None:
        return None if self.server is None else int(self.server.port)

    def serve(self, stop_event: threading.Event) -> None:
        """Convert (and record) queued samples until ``stop_event`` is set."""
        while not stop_event.is_set():
            if not self.bridge.has_map:
                self._try_map(stop_event)
            try:
                item = self._inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            self._handle(item)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._subs.clear()
        while True:  # what arrived before the subscriptions closed is still recorded
            try:
                self._handle(self._inbox.get_nowait())
            except queue.Empty:
                break
        if self._token is not None:
            self._token.undeclare()
        if self.server is not None:
            self.server.stop()
        if self.writer is not None and self.recorder is not None:  # (made together)
            self.writer.close()
            log.info("recording closed: %d bus messages", sum(self.recorder.counts.values()))
        if self.ros2 is not None:
            self.ros2.close()
            log.info("ROS 2 recording closed: %s", self.ros2.path)

    # the bus -------------------------------------------------------------------------------

    def _on_sample(self, sample: zenoh.Sample) -> None:  # zenoh's thread: queue only
        if sample.kind != zenoh.SampleKind.PUT:
            return
        self._enqueue(("sample", str(sample.key_expr), sample.payload.to_bytes()))

    def _enqueue(self, item: tuple[Any, ...]) -> None:
        while True:
            try:
                self._inbox.put_nowait(item)
                return
            except queue.Full:
                try:
                    self._inbox.get_nowait()
                    self.dropped += 1
                    if self.dropped in (1, 1000) or self.dropped % 100_000 == 0:
                        log.warning("the view falls behind the bus: %d samples dropped "
                                    "(the recording misses them)", self.dropped)
                except queue.Empty:
                    pass

    def _handle(self, item: tuple[Any, ...]) -> None:
        try:
            if item[0] == "sample":  # timed here: the one thread that writes, in order
                self._now_ns = self.clock()
                self.dispatcher.dispatch(item[1], item[2], self._now_ns)
            elif item[0] == "subscribed" and item[1] == FoxgloveBridge.MAP:
                self.bridge.publish_map(self.clock())
            elif item[0] == "subscribed" and item[1] == FoxgloveBridge.WORLD:
                self.bridge.publish_world(self.clock())
        except Exception:  # one bad message never stops the view
            log.exception("could not show %s", item[:2])
        finally:
            self._now_ns = None

    def _ask(self, key: str, expected: type) -> Any:
        """Query ``key`` and record the reply; raises ServiceError."""
        for reply in self.session.get(key, timeout=self.viz.query_timeout_s):
            if reply.ok is None:
                raise ServiceError("error", f"{key} answered an error")
            data = reply.ok.payload.to_bytes()
            try:
                got = decode(data, expected=(expected, ErrorReply))
            except WireError as e:
                raise ServiceError("bad_reply", f"{key}: {e}") from None
            if isinstance(got, ErrorReply):
                raise ServiceError(got.code, got.message)
            if self.recorder is not None:  # a reply a message needed shares its log time
                self.recorder.record(key, data, self._now_ns or self.clock(), KIND_REPLY)
            return got
        raise ServiceError("timeout", f"no reply on {key}")

    def _try_map(self, stop_event: threading.Event) -> None:
        if time.monotonic() < self._next_map_try:
            return
        self._next_map_try = time.monotonic() + self._map_retry.next_delay_s()
        try:
            summary = self._ask(keys.PLANNER_MAP, MapSummary)
            nodes = self._ask(keys.PLANNER_NODES, MapNodes)
        except ServiceError as e:
            log.info("no map from the planner yet (%s); retrying", e.message)
            return
        walls = np.zeros((0, 2, 3))
        segments = None
        if summary.world_seed is not None:
            from shared.sim.world import WALL, generate_world

            world = generate_world(summary.world_seed)
            walls = floor_plan_walls(world.segments, world.segment_labels, WALL)
            segments = world.segments
        self.bridge.set_map(nodes, walls, segments, self.clock())
        log.info("map: %d nodes, %d edges; world seed %s", len(nodes.nodes), len(nodes.edges),
                 summary.world_seed)

    def _model(self, node_id: int, view: int) -> np.ndarray | None:
        key = (node_id, view)
        if key in self._models:
            return self._models[key]
        if time.monotonic() < self._model_retry.get(key, 0.0):
            return None  # it just failed: don't hold up every step for the planner
        try:
            msg = self._ask(keys.planner_model(node_id, view), StereoModel)
        except ServiceError as e:
            log.warning("no model %d/%d for the match view: %s", node_id, view, e.message)
            self._model_retry[key] = time.monotonic() + MODEL_RETRY_S
            return None
        model = self._models[key] = np.asarray(msg.segments_cam_m, np.float64)
        return model


class _Listener(foxglove.ServerListener):
    """The Foxglove server's callbacks (its own threads): queue a resend of static scenes.
    The others are the protocol's no-ops (they serve capabilities the server does not
    advertise)."""

    def __init__(self, enqueue: Callable[[tuple[Any, ...]], None]) -> None:
        self._enqueue = enqueue

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._enqueue(("subscribed", channel.topic))


def run(settings: ServiceSettings, stop_event: threading.Event, viz: VizSettings | None = None,
        *, on_ready: Callable[[Viz], None] | None = None) -> None:
    """The viz service until ``stop_event`` is set (``on_ready`` sees it once it serves)."""
    viz = viz or VizSettings()
    with open_session(settings.bus) as session:
        view = Viz(session, settings, viz)
        try:
            view.start()
            if on_ready is not None:
                on_ready(view)
            view.announce()
            view.serve(stop_event)
        finally:
            view.close()
