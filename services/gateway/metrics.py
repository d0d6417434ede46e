"""``GET /metrics``: the gateway's own counters and what the services report on the bus, in
the Prometheus text format (prometheus-client, one registry per app).

The gateway's own:
  stereonav_goals_total{state}              goals seen entering each state (status stream)
  stereonav_goal_duration_seconds{state}    submission to end, per final state
  stereonav_http_requests_total{route,method,status}, stereonav_http_request_duration_seconds
                                            by route template (never the raw path)
From the bus (the latest MetricsReport of every instance, summed per service):
  stereonav_control_step_seconds            controller, one control step
  stereonav_recognition_job_seconds         workers, one job
  stereonav_recognition_workers             live worker tokens
  stereonav_bus_rejected_messages_total{service}   undecodable messages and queries
  stereonav_traffic_wait_seconds            controller, one robot's wait for the right of way
From the controller's reservation table (asked at scrape time; absent while it does not answer):
  stereonav_traffic_waits_total             waits for the right of way since it started
  stereonav_traffic_reservations            nodes and edges held by the fleet now
  stereonav_traffic_waiting_robots          robots waiting now
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable

from prometheus_client import CollectorRegistry, Counter, Histogram
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
    Metric,
)
from prometheus_client.registry import Collector

from services.common.goals.model import Goal, GoalState
from services.gateway.backend import BackendError, Telemetry
from shared.bus.schemas import HISTOGRAM_NAMES, HistogramSnapshot, TrafficState

GOAL_DURATION_BUCKETS_S = (1, 2, 5, 10, 20, 30, 60, 120, 300, 600, 1800, 3600)
HTTP_BUCKETS_S = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10)
MAX_TRACKED_GOALS = 10_000  #: goals whose last revision is remembered (oldest forgotten)

_HISTOGRAM_HELP = {
    "control_step": "Duration of one control step of the controller (capture, recognition, "
                    "command)",
    "recognition_job": "Duration of one recognition job on a worker",
    "traffic_wait": "Time a robot waited for the right of way (traffic control)",
}
assert set(_HISTOGRAM_HELP) == set(HISTOGRAM_NAMES)


#: states a goal must have passed through to be in a state (every goal starts queued; only
#: an active goal succeeds; a failed or canceled one may never have been active)
_BEFORE: dict[GoalState, tuple[GoalState, ...]] = {
    GoalState.QUEUED: (),
    GoalState.ACTIVE: (GoalState.QUEUED,),
    GoalState.PAUSED: (GoalState.QUEUED, GoalState.ACTIVE),  # only an active goal pauses
    GoalState.SUCCEEDED: (GoalState.QUEUED, GoalState.ACTIVE),
    GoalState.FAILED: (GoalState.QUEUED,),
    GoalState.CANCELED: (GoalState.QUEUED,),
}


class GoalTracker:
    """The last revision of each goal and the states it was seen in: tells a new revision
    from a repeat or a late one, and which states a revision makes it enter.

    The controller's store announces changes after releasing its lock, so a goal's first
    revisions can reach the bus out of order (``active`` before ``queued``): a state a goal
    must have passed through counts as entered when a later one is seen first.
    """

    def __init__(self, max_goals: int = MAX_TRACKED_GOALS) -> None:
        self._lock = threading.Lock()
        self._seen: OrderedDict[str, tuple[int, frozenset[GoalState]]] = OrderedDict()
        self._max = max_goals

    def accept(self, goal: Goal) -> tuple[bool, list[GoalState]]:
        """(whether this revision is newer than any seen, the states the goal enters by it,
        in order)."""
        with self._lock:
            revision, states = self._seen.get(goal.goal_id, (-1, frozenset()))
            entered = [s for s in (*_BEFORE[goal.state], goal.state) if s not in states]
            newer = goal.revision > revision
            self._seen[goal.goal_id] = (max(revision, goal.revision), states | set(entered))
            self._seen.move_to_end(goal.goal_id)
            while len(self._seen) > self._max:
                self._seen.popitem(last=False)
            return newer, entered


class _BusCollector(Collector):
    """Exports the services' reports at scrape time."""

    def __init__(self, telemetry: Callable[[], Telemetry]) -> None:
        self._telemetry = telemetry

    def collect(self) -> Iterable[Metric]:
        try:
            t = self._telemetry()
        except BackendError:  # /metrics answers whatever the bus does
            t = Telemetry()
        for name in HISTOGRAM_NAMES:
            snaps = [h for r in t.reports for h in r.histograms if h.name == name]
            yield _histogram_family(f"stereonav_{name}_seconds", _HISTOGRAM_HELP[name], snaps)
        workers = GaugeMetricFamily("stereonav_recognition_workers",
                                    "Recognition workers alive on the bus")
        workers.add_metric([], t.recognition_workers)
        yield workers
        rejected = CounterMetricFamily(
            "stereonav_bus_rejected_messages",
            "Bus messages and queries a service could not decode (answered, logged, dropped)",
            labels=["service"])
        per_service: dict[str, int] = {"gateway": t.rejected_messages}
        for r in t.reports:
            per_service[r.service] = per_service.get(r.service, 0) + r.rejected_messages
        for service, n in sorted(per_service.items()):
            rejected.add_metric([service], n)
        yield rejected


class _TrafficCollector(Collector):
    """Exports the controller's reservation table at scrape time."""

    def __init__(self, traffic: Callable[[], TrafficState]) -> None:
        self._traffic = traffic

    def describe(self) -> Iterable[Metric]:
        """The families without asking the controller (the registry describes a collector
        when it is registered, as the app starts)."""
        return self._families(TrafficState(enabled=False))

    def collect(self) -> Iterable[Metric]:
        try:
            t = self._traffic()
        except BackendError:  # the controller not answering: no traffic figures
            return []
        return self._families(t)

    @staticmethod
    def _families(t: TrafficState) -> list[Metric]:
        waits = CounterMetricFamily("stereonav_traffic_waits",
                                    "Waits for the right of way since the controller started")
        waits.add_metric([], t.waits_total)
        held = GaugeMetricFamily("stereonav_traffic_reservations",
                                 "Nodes and edges the fleet's robots hold now")
        held.add_metric([], sum(len(h.resources) for h in t.holds))
        waiting = GaugeMetricFamily("stereonav_traffic_waiting_robots",
                                    "Robots waiting for the right of way now")
        waiting.add_metric([], len(t.waits))
        return [waits, held, waiting]


def _histogram_family(name: str, doc: str, snaps: list[HistogramSnapshot]) -> Metric:
    """The sum of histogram snapshots over instances (those with the first one's bounds;
    every instance of a service runs the same code, hence the same bounds)."""
    fam = HistogramMetricFamily(name, doc)
    if not snaps:
        fam.add_metric([], buckets=[("+Inf", 0)], sum_value=0.0)
        return fam
    bounds = snaps[0].upper_bounds_s
    same = [s for s in snaps if s.upper_bounds_s == bounds]
    counts = [sum(c) for c in zip(*(s.bucket_counts for s in same), strict=True)]
    cumulative, running = [], 0
    for bound, n in zip((*[repr(float(b)) for b in bounds], "+Inf"), counts, strict=True):
        running += n
        cumulative.append((bound, running))
    fam.add_metric([], buckets=cumulative, sum_value=sum(s.sum_s for s in same))
    return fam


class GatewayMetrics:
    """The app's registry and the gateway's own metrics."""

    def __init__(self, telemetry: Callable[[], Telemetry],
                 traffic: Callable[[], TrafficState] | None = None) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.goals = GoalTracker()
        self.goals_total = Counter("stereonav_goals", "Goals seen entering each state",
                                   ["state"], registry=self.registry)
        for state in GoalState:
            self.goals_total.labels(state.value)  # every state shows, from 0
        self.goal_duration = Histogram(
            "stereonav_goal_duration_seconds", "From submission to the end of a goal",
            ["state"], buckets=GOAL_DURATION_BUCKETS_S, registry=self.registry)
        self.http_requests = Counter(
            "stereonav_http_requests", "HTTP requests by route template, method and status",
            ["route", "method", "status"], registry=self.registry)
        self.http_latency = Histogram(
            "stereonav_http_request_duration_seconds",
            "Time to answer an HTTP request (a stream: until it ends)",
            ["route", "method"], buckets=HTTP_BUCKETS_S, registry=self.registry)
        self.registry.register(_BusCollector(telemetry))
        if traffic is not None:
            self.registry.register(_TrafficCollector(traffic))

    def observe_goal(self, goal: Goal) -> bool:
        """Count the states a goal's revision makes it enter; False when the revision is
        not newer than one seen already (a repeat, or one that came late)."""
        newer, entered = self.goals.accept(goal)
        for state in entered:
            # the duration first: a scrape that sees a final state counted sees its duration
            if state.is_final:
                self.goal_duration.labels(state.value).observe(
                    max(0.0, goal.updated_at - goal.created_at))
            self.goals_total.labels(state.value).inc()
        return newer


_METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"})


def route_label(scope: dict) -> str:
    """The route template that served a request; a bounded set of labels."""
    # FastAPI keeps included routers apart: the full template is in the effective route
    # context (FastAPI >= 0.16x); older ones flatten the routes, whose own path is full
    fastapi_scope = scope.get("fastapi")
    context = fastapi_scope.get("effective_route_context") if isinstance(fastapi_scope,
                                                                          dict) else None
    for holder in (context, scope.get("route")):
        path = getattr(holder, "path_format", None)
        if isinstance(path, str):
            return path
    raw = scope.get("path", "")
    return "/ui" if raw == "/ui" or raw.startswith("/ui/") else "<unmatched>"


class HttpMetricsMiddleware:
    """Pure ASGI middleware (a stream passes through unbuffered): counts each request by
    route, method and status and times it to its last byte."""

    def __init__(self, app, metrics: GatewayMetrics) -> None:
        self.app, self.metrics = app, metrics

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()
        status = [500]

        async def send_wrapper(message) -> None:
            if message["type"] == "http.response.start":
                status[0] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            method = scope.get("method", "")
            method = method if method in _METHODS else "other"
            route = route_label(scope)
            self.metrics.http_requests.labels(route, method, str(status[0])).inc()
            self.metrics.http_latency.labels(route, method).observe(time.perf_counter() - t0)
