"""The planner service on a loopback router, over a small 8-node map file."""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from services import planner as planner_service
from services.common import ServiceError, StartupError, request
from shared.bus import keys
from shared.bus.codec import decode, encode
from shared.bus.schemas import (
    ErrorCode,
    ErrorReply,
    FloorPlan,
    MapNodes,
    MapSummary,
    MetricsReport,
    NodeInfo,
    Plan,
    PlanRequest,
    StereoModel,
)
from shared.bus.session import Router, open_session
from shared.method.topomap import TopologicalMap
from shared.sim.mapbuild import save_built
from tests.support.service_harness import (
    GARBAGE,
    WAIT_S,
    ServiceThread,
    child_env,
    run_service,
    running,
    settings_for,
    small_map,
)
from tests.support.wait import wait_until


@pytest.fixture(scope="module")
def tmap() -> TopologicalMap:
    """The small map with node 7 cut off (its only edge removed): an unreachable target."""
    m = small_map()
    return dataclasses.replace(m, edges=tuple(e for e in m.edges if 7 not in e))


@pytest.fixture(scope="module")
def map_file(tmap: TopologicalMap, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("maps") / "small.snmap"
    save_built(tmap, path)
    return path


@pytest.fixture(scope="module")
def session(router: Router, map_file: Path) -> Iterator[zenoh.Session]:
    with open_session(router.client_settings()) as s:
        settings = settings_for(router, "planner", map_path=str(map_file))
        with running(s, planner_service.run, settings):
            yield s


def test_summary_and_nodes(session: zenoh.Session, tmap: TopologicalMap) -> None:
    summary = request(session, keys.PLANNER_MAP, None, MapSummary)
    assert (summary.n_nodes, summary.models_per_node, summary.n_edges) == (8, 12, 6)
    assert summary.world_seed == 0 and summary.profile == "paper"
    assert summary.model_segments_total == sum(m.n_segments for n in tmap.nodes for m in n.models)
    listing = request(session, keys.PLANNER_NODES, None, MapNodes)
    assert [n.node_id for n in listing.nodes] == list(range(8))
    assert listing.edges == tmap.edges
    for info, node in zip(listing.nodes, tmap.nodes, strict=True):
        assert (info.x_m, info.y_m, info.theta_rad) == (node.pose.x_m, node.pose.y_m,
                                                        node.pose.theta_rad)
        assert info.view_pans_rad == tuple(m.pan_rad for m in node.models)
    assert listing.nodes[3].neighbours == (2, 4)
    assert listing.nodes[7].neighbours == ()
    one = request(session, keys.planner_node(5), None, NodeInfo)
    assert one == listing.nodes[5]


def test_models(session: zenoh.Session, tmap: TopologicalMap) -> None:
    for node_id, view in [(0, 0), (3, 7), (7, 11)]:
        m = request(session, keys.planner_model(node_id, view), None, StereoModel)
        src = tmap.nodes[node_id].models[view]
        assert (m.node_id, m.view, m.pan_rad) == (node_id, view, src.pan_rad)
        assert m.segments_cam_m.dtype == np.float32
        np.testing.assert_array_equal(m.segments_cam_m, src.segments_cam_m)


def test_plans(session: zenoh.Session) -> None:
    plan = request(session, keys.PLANNER_PLAN, PlanRequest(start_node=0, target_node=5), Plan)
    assert plan.path_nodes == (0, 1, 2, 3, 4, 5)
    same = request(session, keys.PLANNER_PLAN, PlanRequest(start_node=4, target_node=4), Plan)
    assert same.path_nodes == (4,)
    with pytest.raises(ServiceError) as e:
        request(session, keys.PLANNER_PLAN, PlanRequest(start_node=0, target_node=7), Plan)
    assert e.value.code == ErrorCode.UNREACHABLE


@pytest.mark.parametrize(
    ("key", "payload"),
    [
        (keys.planner_node(8), None),
        (keys.planner_model(8, 0), None),
        (keys.planner_model(0, 12), None),
        (keys.PLANNER_PLAN, encode(PlanRequest(start_node=0, target_node=99))),
        (keys.PLANNER_PLAN, encode(PlanRequest(start_node=99, target_node=0))),
    ],
)
def test_unknown_nodes_and_views_are_not_found(session: zenoh.Session, key: str,
                                               payload: bytes | None) -> None:
    replies = list(session.get(key, payload=payload, timeout=5.0))
    assert len(replies) == 1 and replies[0].err is not None
    err = decode(replies[0].err.payload.to_bytes(), expected=ErrorReply)
    assert err.code == ErrorCode.NOT_FOUND


def test_garbage_on_every_key_is_rejected_and_the_planner_still_answers(
    session: zenoh.Session
) -> None:
    listened = [keys.PLANNER_MAP, keys.PLANNER_NODES, keys.planner_node(1),
                keys.planner_model(1, 1), keys.PLANNER_PLAN, keys.PLANNER_FLOORPLAN]
    for key in listened:
        for junk in GARBAGE:
            replies = list(session.get(key, payload=junk, timeout=5.0))
            assert len(replies) == 1 and replies[0].err is not None, key
            err = decode(replies[0].err.payload.to_bytes(), expected=ErrorReply)
            assert err.code == ErrorCode.BAD_REQUEST
    # a wildcard query matching the model queryable is refused, not answered for a guess
    replies = list(session.get("stereonav/planner/model/1/*", timeout=5.0))
    assert len(replies) == 1 and replies[0].err is not None
    plan = request(session, keys.PLANNER_PLAN, PlanRequest(start_node=1, target_node=3), Plan)
    assert plan.path_nodes == (1, 2, 3)


def test_floorplan_of_the_maps_world(session: zenoh.Session, world0) -> None:
    from shared.sim.floorplan import floor_plan

    fp = request(session, keys.PLANNER_FLOORPLAN, None, FloorPlan, timeout_s=10.0)
    want = floor_plan(world0)  # the small map was explored in world 0
    assert fp.world_seed == 0 and fp.bounds_m == (20.0, 15.0)
    np.testing.assert_array_equal(fp.walls_m, want.walls_m)
    np.testing.assert_array_equal(fp.furniture_m, want.furniture_m)


def test_metrics_report_counts_the_rejected_messages(session: zenoh.Session) -> None:
    """The planner's report carries its QueryServer's counts: garbage sent now shows up."""
    reports: list[MetricsReport] = []
    got = threading.Event()

    def on_report(sample: zenoh.Sample) -> None:
        reports.append(decode(sample.payload.to_bytes(), expected=MetricsReport))
        got.set()

    sub = session.declare_subscriber(keys.service_metrics("planner", "planner-test"), on_report)
    try:
        assert got.wait(WAIT_S)
        before = reports[-1].rejected_messages
        for junk in GARBAGE[:2]:
            list(session.get(keys.PLANNER_MAP, payload=junk, timeout=5.0))
        got.clear()
        wait_until(lambda: reports[-1].rejected_messages >= before + 2, WAIT_S, interval_s=1.0,
                   wake=got, message=lambda: f"rejected {reports[-1].rejected_messages}")
    finally:
        sub.undeclare()
    last = reports[-1]
    assert last.service == "planner" and last.rejected_messages == before + 2
    assert last.received_messages >= last.rejected_messages


def test_a_corrupt_map_file_stops_the_planner_at_start(router: Router, tmp_path: Path) -> None:
    bad = tmp_path / "bad.snmap"
    bad.write_bytes(b"PK\x03\x04 this is no map")
    svc = ServiceThread(planner_service.run, settings_for(router, "planner",
                                                          map_path=str(bad)))
    assert svc.done.wait(WAIT_S)
    assert isinstance(svc.error, StartupError) and "not a stereonav map file" in str(svc.error)
    proc = run_service("planner", child_env(router, STEREONAV_MAP_PATH=str(bad)))
    assert proc.returncode == 1
    assert "not a stereonav map file" in proc.stderr and str(bad) in proc.stderr
