"""Service metrics on the bus: every service publishes its counters, the gateway exports them.

A service keeps duration histograms (`DurationHistogram`) and message counters (the
`MessageCounters` of its QueryServers, a worker's `WorkerStats`), and a `MetricsPublisher`
thread puts a cumulative `MetricsReport` on ``keys.service_metrics(service, instance)`` every
``period_s``. Reports are cumulative since the service started, so a lost one costs nothing;
the gateway keeps the latest per instance and sums them (services.gateway.metrics).

Reported today: rejected (undecodable) messages by every service, control step time by the
controller (`timed_steps`), recognition job time by each worker.
"""

from __future__ import annotations

import bisect
import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import zenoh

from services.common.counters import MessageCounters
from shared.bus import keys
from shared.bus.codec import encode
from shared.bus.schemas import HistogramSnapshot, MetricsReport
from shared.method.navigation import MissionEvents

log = logging.getLogger(__name__)

#: a control step is a capture, three recognition jobs (in parallel) and a command
CONTROL_STEP_BOUNDS_S = (0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)
#: one job: one scene against one model's scaled database (a first job builds the database)
RECOGNITION_JOB_BOUNDS_S = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
#: one robot's wait for the right of way (traffic control, issue #26): a moment to minutes
TRAFFIC_WAIT_BOUNDS_S = (0.1, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0)
PERIOD_S = 1.0  #: how often a service publishes its report [s]

#: (received, rejected) messages of some part of a service
CountSource = Callable[[], tuple[int, int]]


class DurationHistogram:
    """Counts of durations per bucket, their sum; thread-safe."""

    def __init__(self, name: str, upper_bounds_s: Sequence[float]) -> None:
        self.name = name
        self.upper_bounds_s = tuple(float(b) for b in upper_bounds_s)
        self._lock = threading.Lock()
        self._counts = [0] * (len(self.upper_bounds_s) + 1)
        self._sum_s = 0.0

    def observe(self, duration_s: float) -> None:
        d = max(0.0, float(duration_s))
        i = bisect.bisect_left(self.upper_bounds_s, d)  # a bound is inclusive (le=)
        with self._lock:
            self._counts[i] += 1
            self._sum_s += d

    def snapshot(self) -> HistogramSnapshot:
        with self._lock:
            return HistogramSnapshot(name=self.name, upper_bounds_s=self.upper_bounds_s,
                                     bucket_counts=tuple(self._counts), sum_s=self._sum_s)


def message_counts(counters: MessageCounters) -> CountSource:
    """A CountSource over a QueryServer's (or any) MessageCounters."""
    def counts() -> tuple[int, int]:
        snap = counters.snapshot()
        return sum(snap["received"].values()), sum(snap["rejected"].values())

    return counts


class MetricsPublisher:
    """Publishes a service's MetricsReport every ``period_s`` until ``close()``."""

    def __init__(
        self, session: zenoh.Session, service: str, instance: str, *,
        counts: Sequence[CountSource] = (),
        histograms: Sequence[DurationHistogram] = (),
        period_s: float = PERIOD_S,
    ) -> None:
        self._session = session
        self.service, self.instance = service, instance
        self.counts = list(counts)
        self.histograms = list(histograms)
        self._pub = session.declare_publisher(keys.service_metrics(service, instance))
        self._period_s = period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=f"metrics-{service}",
                                        daemon=True)
        self.published = 0

    def start(self) -> MetricsPublisher:
        self._thread.start()
        return self

    def report(self) -> MetricsReport:
        received = rejected = 0
        for source in self.counts:
            got, bad = source()
            received, rejected = received + got, rejected + bad
        return MetricsReport(service=self.service, instance=self.instance,
                             received_messages=received, rejected_messages=rejected,
                             histograms=tuple(h.snapshot() for h in self.histograms))

    def publish(self) -> None:
        try:
            self._pub.put(encode(self.report()))
            self.published += 1
        except zenoh.ZError as e:  # the session closing under us, or a bus outage
            log.debug("could not publish metrics: %s", e)

    def _loop(self) -> None:
        while not self._stop.wait(self._period_s):
            self.publish()

    def close(self) -> None:
        """Publish a last report, stop the thread and undeclare the publisher."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(self._period_s + 5.0)
        if not self._session.is_closed():
            self.publish()
            self._pub.undeclare()


def timed_steps(events: MissionEvents, histogram: DurationHistogram,
                clock: Callable[[], float] = time.perf_counter) -> MissionEvents:
    """``events`` whose control steps are timed into ``histogram``: a step is the time from
    the previous step (or the start of the node's approach) to its ``on_step``."""
    last: list[float | None] = [None]

    def on_node_start(node: int, view: int) -> None:
        last[0] = clock()
        if events.on_node_start:
            events.on_node_start(node, view)

    def on_step(node: int, step) -> None:
        now = clock()
        if last[0] is not None:
            histogram.observe(now - last[0])
        last[0] = now
        if events.on_step:
            events.on_step(node, step)

    def on_node_reached(approach) -> None:
        last[0] = None  # the turn towards the next node is not a control step
        if events.on_node_reached:
            events.on_node_reached(approach)

    return replace(events, on_node_start=on_node_start, on_step=on_step,
                   on_node_reached=on_node_reached)


def server_metrics(session: zenoh.Session, service: str, instance: str,
                   counters: MessageCounters) -> MetricsPublisher:
    """A started publisher of a service whose only counters are its QueryServer's."""
    return MetricsPublisher(session, service, instance,
                            counts=[message_counts(counters)]).start()
