"""/metrics: parsed with prometheus-client's own parser; its counts agree with what ran."""

from __future__ import annotations

import itertools
import warnings

from prometheus_client.parser import text_string_to_metric_families

from services.common.goals.model import GoalErrorCode
from services.common.goals.store import GoalStore
from services.common.telemetry import DurationHistogram
from services.gateway.backend import MapInfo, Telemetry
from services.gateway.main import create_app
from shared.bus.schemas import MetricsReport
from shared.method.geometry import Pose2D
from tests.services.gateway.test_gateway import AS_OPERATOR, TOKENS
from tests.support.in_process_backend import InProcessBackend, RobotSnapshot

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")
    from fastapi.testclient import TestClient

MAP = MapInfo.build(nodes=[(0, 0.0, 0.0), (1, 2.0, 0.0)], edges=[(0, 1)])


def scrape(client: TestClient) -> dict[str, dict]:
    """{family name: {(sample name, sorted labels): value}}"""
    r = client.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    out: dict[str, dict] = {}
    for fam in text_string_to_metric_families(r.text):
        out[fam.name] = {(s.name, tuple(sorted(s.labels.items()))): s.value for s in fam.samples}
    return out


def value(metrics: dict, family: str, sample: str, **labels) -> float:
    return metrics[family][(sample, tuple(sorted(labels.items())))]


def histogram(name: str, bounds, values) -> DurationHistogram:
    h = DurationHistogram(name, bounds)
    for v in values:
        h.observe(v)
    return h


def test_goal_counts_and_durations_agree_with_the_goals_run() -> None:
    clock = itertools.count(1000.0, 2.0)
    store = GoalStore(clock=lambda: next(clock))
    backend = InProcessBackend(store, MAP, {"r1": lambda: RobotSnapshot(Pose2D(0, 0, 0), 0)})
    client = TestClient(create_app(backend, TOKENS), headers=AS_OPERATOR)
    ids = [client.post("/api/v1/goals", json={"robot_id": "r1", "target_node": 1}).json()
           ["goal_id"] for _ in range(4)]
    store.activate("r1")
    store.update_feedback(ids[0], nodes_remaining=0)  # feedback: no state change
    store.succeed(ids[0])
    store.activate("r1")
    store.fail(ids[1], GoalErrorCode.NODE_NOT_REACHED, "lost")
    assert client.post(f"/api/v1/goals/{ids[2]}/cancel").status_code == 200
    client.post(f"/api/v1/goals/{ids[2]}/cancel")  # 409: counted as a request, not a goal
    m = scrape(client)
    goals = {s[1][0][1]: v for s, v in m["stereonav_goals"].items()
             if s[0] == "stereonav_goals_total"}
    assert goals == {"queued": 4, "active": 2, "paused": 0, "succeeded": 1, "failed": 1,
                     "canceled": 1}
    dur = "stereonav_goal_duration_seconds"
    assert value(m, dur, f"{dur}_count", state="succeeded") == 1
    assert value(m, dur, f"{dur}_count", state="canceled") == 1
    # the clock ticks 2 s per store change: the first goal was submitted at t=1000, the
    # three others at 1002-1006, it became active at 1008, had feedback at 1010, ended at 1012
    assert value(m, dur, f"{dur}_sum", state="succeeded") == 12.0
    http = "stereonav_http_requests"
    assert value(m, http, f"{http}_total", route="/api/v1/goals", method="POST",
                 status="202") == 4
    assert value(m, http, f"{http}_total", route="/api/v1/goals/{goal_id}/cancel",
                 method="POST", status="409") == 1
    client.get("/no/such/path")
    m = scrape(client)
    assert value(m, http, f"{http}_total", route="<unmatched>", method="GET", status="404") == 1
    assert value(m, http, f"{http}_total", route="/metrics", method="GET", status="200") == 1
    lat = "stereonav_http_request_duration_seconds"
    assert value(m, lat, f"{lat}_count", route="/api/v1/goals", method="POST") == 4


def test_bus_reports_are_summed_per_service() -> None:
    steps = histogram("control_step", (0.1, 1.0), [0.05, 0.5, 0.7, 3.0])
    jobs_a = histogram("recognition_job", (0.01, 0.1), [0.005, 0.05])
    jobs_b = histogram("recognition_job", (0.01, 0.1), [0.02, 0.5, 0.5])
    telemetry = Telemetry(
        reports=(
            MetricsReport(service="controller", instance="c", rejected_messages=2,
                          histograms=(steps.snapshot(),)),
            MetricsReport(service="recognition", instance="w1", rejected_messages=1,
                          histograms=(jobs_a.snapshot(),)),
            MetricsReport(service="recognition", instance="w2", rejected_messages=4,
                          histograms=(jobs_b.snapshot(),)),
            MetricsReport(service="planner", instance="p"),
        ),
        recognition_workers=2, rejected_messages=3)
    backend = InProcessBackend(GoalStore(), MAP, {}, telemetry=lambda: telemetry)
    m = scrape(TestClient(create_app(backend, TOKENS), headers=AS_OPERATOR))
    rej = "stereonav_bus_rejected_messages"
    assert {s[1][0][1]: v for s, v in m[rej].items()} == {
        "controller": 2, "recognition": 5, "planner": 0, "gateway": 3}
    assert value(m, "stereonav_recognition_workers", "stereonav_recognition_workers") == 2
    cs = "stereonav_control_step_seconds"
    assert [value(m, cs, f"{cs}_bucket", le=le) for le in ("0.1", "1.0", "+Inf")] == [1, 3, 4]
    assert value(m, cs, f"{cs}_sum") == 4.25 and value(m, cs, f"{cs}_count") == 4
    rj = "stereonav_recognition_job_seconds"
    assert [value(m, rj, f"{rj}_bucket", le=le) for le in ("0.01", "0.1", "+Inf")] == [1, 3, 5]
    assert value(m, rj, f"{rj}_count") == 5


def test_metrics_answer_without_any_service() -> None:
    backend = InProcessBackend(GoalStore(), MAP, {})
    m = scrape(TestClient(create_app(backend, TOKENS), headers=AS_OPERATOR))
    assert value(m, "stereonav_recognition_workers", "stereonav_recognition_workers") == 0
    cs = "stereonav_control_step_seconds"
    assert value(m, cs, f"{cs}_count") == 0
    assert all(v == 0 for k, v in m["stereonav_goals"].items() if k[0].endswith("_total"))


def test_revisions_out_of_order_count_every_state_once_and_publish_only_news() -> None:
    """The controller can announce `active` before `queued` (its store notifies after
    releasing its lock): the count still has both, the stream only the newer revision."""
    import dataclasses

    store = GoalStore()
    backend = InProcessBackend(store, MAP, {"r1": lambda: RobotSnapshot(Pose2D(0, 0, 0), 0)})
    app = create_app(backend, TOKENS)
    console = app.state.console
    queued = store.submit("r1", 1)
    active = store.activate("r1")
    done = store.succeed(queued.goal_id)
    before = console.hub.last_id  # the store's own notifications went through in order
    fresh = [dataclasses.replace(g, goal_id="late") for g in (queued, active, done)]
    for goal in (fresh[1], fresh[0], fresh[2], fresh[2]):  # active, late queued, done, again
        console.live.on_goal(goal)
    assert console.hub.last_id - before == 2  # active and succeeded; the late one and the
    m = scrape(TestClient(app, headers=AS_OPERATOR))  # repeat are not news
    goals = {s[1][0][1]: v for s, v in m["stereonav_goals"].items()
             if s[0] == "stereonav_goals_total"}
    assert goals == {"queued": 2, "active": 2, "paused": 0, "succeeded": 2, "failed": 0,
                     "canceled": 0}
    # a goal first seen succeeded went through queued and active
    console.live.on_goal(dataclasses.replace(done, goal_id="jumped"))
    m = scrape(TestClient(app, headers=AS_OPERATOR))
    assert value(m, "stereonav_goals", "stereonav_goals_total", state="active") == 3
