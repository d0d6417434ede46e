"""The recognition worker with the planner on a loopback router: same answers as in process."""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from services import planner as planner_service
from services import recognition as recognition_service
from services.common import ServiceError
from services.controller.adapters import (
    JobPlan,
    PoolLocalNavigator,
    plan_step,
    predicted_best,
    split_angles,
)
from services.recognition import RecognitionHandler, recognition_params
from shared.bus import keys
from shared.bus.codec import decode
from shared.bus.pool import JobFailedError, WorkerPool
from shared.bus.schemas import ErrorCode, ErrorReply, RecognitionJob
from shared.bus.session import Router, open_session, start_router
from shared.method.camera import StereoRig
from shared.method.local_navigation import LocalNavigator
from shared.method.recognition import (
    RecognitionParams,
    RecognitionResult,
    build_model_database,
    run_job,
    run_jobs,
)
from shared.method.topomap import TopologicalMap
from shared.sim.mapbuild import save_built
from shared.sim.perturbation import profile, true_rig
from shared.sim.stereo_head import capture_scene
from tests.support.result_compare import assert_same_result
from tests.support.service_harness import GARBAGE, WAIT_S, running, settings_for, small_map

NODE, VIEW = 2, 0
ANGLES_DEG = (-3.0, 0.0, 3.0)


@pytest.fixture(scope="module")
def tmap() -> TopologicalMap:
    return small_map()


@pytest.fixture(scope="module")
def session(router: Router, tmap: TopologicalMap, tmp_path_factory) -> Iterator[zenoh.Session]:
    path: Path = tmp_path_factory.mktemp("maps") / "small.snmap"
    save_built(tmap, path)
    settings = settings_for(router, "planner", map_path=str(path))
    with open_session(router.client_settings()) as s, running(s, planner_service.run, settings):
        yield s


@pytest.fixture(scope="module")
def worker(router: Router, session: zenoh.Session) -> Iterator[str]:
    settings = settings_for(router, "recognition", instance="w-test")
    with running(session, recognition_service.run, settings):
        yield settings.instance


@pytest.fixture(scope="module")
def scene(world0, tmap: TopologicalMap) -> np.ndarray:
    """A paper-noise scene a little behind node 2, as float32 (what travels)."""
    node = tmap.nodes[NODE]
    pose = node.true_pose
    behind = type(pose)(pose.x_m - 0.3 * math.cos(pose.theta_rad),
                        pose.y_m - 0.3 * math.sin(pose.theta_rad), pose.theta_rad)
    p = profile("paper")
    lines = capture_scene(world0, true_rig(StereoRig(), p), behind, p,
                          np.random.default_rng(11), pan_rad=node.models[VIEW].pan_rad)
    return lines.astype(np.float32)


def job(scene: np.ndarray, angle_deg: float, job_id: str, node: int = NODE,
        params: dict[str, float] | None = None) -> RecognitionJob:
    return RecognitionJob(job_id=job_id, scene_lines_px=scene, node_id=node, view=VIEW,
                          angle_rad=math.radians(angle_deg), params=params or {})


def direct(tmap: TopologicalMap, scene: np.ndarray, angle_deg: float,
           params: RecognitionParams | None = None) -> RecognitionResult:
    db = build_model_database(tmap.nodes[NODE].models[VIEW].segments_cam_m, angle_deg)
    return run_job(scene.astype(np.float64), db, params)


def test_three_angle_jobs_match_run_job_in_process(session: zenoh.Session, worker: str,
                                                   tmap: TopologicalMap, scene) -> None:
    with WorkerPool(session) as pool:
        pool.wait_for_workers(1)
        replies = pool.map([job(scene, a, f"a{i}") for i, a in enumerate(ANGLES_DEG)],
                           timeout_s=30.0)
    for reply, angle in zip(replies, ANGLES_DEG, strict=True):
        assert reply.worker_id == worker
        got = RecognitionResult.from_dict(reply.result)
        assert got.angle_deg == angle
        assert_same_result(got, direct(tmap, scene, angle))
    centre = RecognitionResult.from_dict(replies[1].result)
    assert centre.trusted and 0.8 < centre.scale < 1.0  # behind the node: the scene is smaller


def test_params_override_recognition_params(session: zenoh.Session, worker: str,
                                            tmap: TopologicalMap, scene) -> None:
    with WorkerPool(session) as pool:
        pool.wait_for_workers(1)
        reply = pool.submit(job(scene, 0.0, "p", params={"max_scene_lines": 120,
                                                          "label_fraction": 0.5}), 30.0)
        got = RecognitionResult.from_dict(reply.result)
        want = direct(tmap, scene, 0.0, RecognitionParams(max_scene_lines=120,
                                                          label_fraction=0.5))
        assert_same_result(got, want)
        with pytest.raises(JobFailedError, match="unknown recognition parameter"):
            pool.submit(job(scene, 0.0, "q", params={"no_such": 1.0}), 30.0)
        with pytest.raises(JobFailedError, match="not_found"):
            pool.submit(job(scene, 0.0, "r", node=99), 30.0)


def test_garbage_is_rejected_and_the_worker_still_answers(session: zenoh.Session, worker: str,
                                                          scene) -> None:
    key = keys.recognition_job(worker)
    for junk in GARBAGE:
        replies = list(session.get(key, payload=junk, timeout=5.0))
        assert len(replies) == 1 and replies[0].err is not None
        assert decode(replies[0].err.payload.to_bytes(),
                      expected=ErrorReply).code == ErrorCode.BAD_REQUEST
    with WorkerPool(session) as pool:
        pool.wait_for_workers(1)
        assert pool.submit(job(scene, 0.0, "after"), 30.0).result["n_lines"] > 0


def test_models_and_databases_are_cached(session: zenoh.Session, scene) -> None:
    handler = RecognitionHandler(session, max_models=1, max_databases=2)
    first = handler(job(scene, 3.0, "c1"))
    assert handler(job(scene, 3.0, "c2"))["score"] == first["score"]
    assert (handler.models_fetched, len(handler.databases)) == (1, 1)
    handler(job(scene, -3.0, "c3"))
    assert (handler.models_fetched, len(handler.databases)) == (1, 2)
    handler(job(scene, 0.0, "c4", node=3))  # evicts node 2's model and its oldest database
    handler(job(scene, 3.0, "c5"))
    assert (handler.models_fetched, len(handler.databases)) == (3, 2)


def test_a_model_asked_while_the_planner_is_away_waits_for_it(tmap: TopologicalMap,
                                                              tmp_path: Path) -> None:
    """A planner restart delays a job's model instead of failing the job (until the window)."""
    path = tmp_path / "small.snmap"
    save_built(tmap, path)
    with start_router() as r, open_session(r.client_settings()) as s:
        handler = RecognitionHandler(s)
        handler.retry_window_s = 0.0  # no window: the first miss fails
        with pytest.raises(ServiceError):
            handler.model(NODE, VIEW)
        handler.retry_window_s = 60.0
        got: dict = {}
        asking = threading.Thread(target=lambda: got.update(seg=handler.model(NODE, VIEW)))
        asking.start()
        asking.join(1.0)
        assert asking.is_alive() and not got  # still asking, not failed
        with running(s, planner_service.run, settings_for(r, "planner", map_path=str(path))):
            asking.join(WAIT_S)
        assert not asking.is_alive()
        np.testing.assert_array_equal(got["seg"], tmap.nodes[NODE].models[VIEW].segments_cam_m)


def test_recognition_params_validation() -> None:
    assert recognition_params({}) == RecognitionParams()
    assert recognition_params({"min_lines": 8.0}).min_lines == 8
    with pytest.raises(ValueError, match="takes an integer"):
        recognition_params({"min_lines": 8.5})
    with pytest.raises(ValueError, match="unknown"):
        recognition_params({"gain": 1.0})


def test_one_job_carries_the_scene_once_for_every_angle(session: zenoh.Session, worker: str,
                                                        tmap: TopologicalMap, scene) -> None:
    """A three-angle job: the same results as run_jobs in process, position and scale at
    the best angle only; asked to locate every angle, the same as three run_job calls."""
    dbs = [build_model_database(tmap.nodes[NODE].models[VIEW].segments_cam_m, a)
           for a in ANGLES_DEG]
    scene64 = scene.astype(np.float64)
    batch = dataclasses.replace(
        job(scene, ANGLES_DEG[0], "m1"),
        more_angles_rad=tuple(math.radians(a) for a in ANGLES_DEG[1:]),
        scale_range=(0.7, 1.1), locate_best_only=True,
    )
    with WorkerPool(session) as pool:
        pool.wait_for_workers(1)
        reply = pool.submit(batch, timeout_s=30.0)
        every = pool.submit(dataclasses.replace(batch, job_id="m2", locate_best_only=False,
                                                scale_range=()), timeout_s=30.0)
    got = [RecognitionResult.from_dict(d) for d in (reply.result, *reply.more_results)]
    want = run_jobs(scene64, dbs, scale_range=(0.7, 1.1))
    assert [r.located for r in got] == [r.located for r in want] and sum(r.located for r in got) == 1
    for g, w in zip(got, want, strict=True):
        assert_same_result(g, w)
    got = [RecognitionResult.from_dict(d) for d in (every.result, *every.more_results)]
    for g, angle in zip(got, ANGLES_DEG, strict=True):
        assert_same_result(g, direct(tmap, scene, angle))


def test_a_bad_scale_range_is_refused() -> None:
    with pytest.raises(ValueError, match="scale_range"):
        dataclasses.replace(job(np.zeros((2, 4), np.float32), 0.0, "x"), scale_range=(1.0,))
    with pytest.raises(ValueError, match="scale_range"):
        dataclasses.replace(job(np.zeros((2, 4), np.float32), 0.0, "x"), scale_range=(2.0, 1.0))


@pytest.mark.parametrize("predict", ["smoothed", "always wrong"])
def test_two_workers_share_every_step_and_drive_as_in_process(
        router: Router, session: zenoh.Session, worker: str, tmap: TopologicalMap, world0,
        monkeypatch, predict: str) -> None:
    """Over the bus with 2 workers each step is two jobs, one per worker: the angle predicted
    to score best, located, and the other two scored only; a missed prediction adds a job
    that locates the best. The commands equal those of the in-process navigator on the same
    scenes either way (the second case predicts an angle that is never the best)."""
    import services.controller.adapters as adapters

    node = tmap.nodes[NODE]
    p = profile("paper")
    rig = true_rig(StereoRig(), p)
    rng = np.random.default_rng(3)
    pose = node.true_pose
    poses = [type(pose)(pose.x_m - d * math.cos(pose.theta_rad),
                        pose.y_m - d * math.sin(pose.theta_rad), pose.theta_rad)
             for d in (0.3, 0.28, 0.26, 0.25)]
    scenes = [capture_scene(world0, rig, q, p, rng, pan_rad=node.models[VIEW].pan_rad)
              .astype(np.float32) for q in poses]
    local = LocalNavigator()
    local.begin(node, VIEW)
    second = settings_for(router, "recognition", instance="w-second")
    with running(session, recognition_service.run, second), WorkerPool(session) as pool:
        pool.wait_for_workers(2)
        remote = PoolLocalNavigator(pool, lambda n, v: tmap.nodes[n].models[v].segments_cam_m)
        remote.begin(node, VIEW)
        for k, s in enumerate(scenes):
            b = local.step(s.astype(np.float64))
            best = [r.located for r in b.results].index(True)
            if predict != "smoothed":
                monkeypatch.setattr(adapters, "predicted_best", lambda _s, w=(best + 1) % 3: w)
            jobs = remote.jobs(s)
            assert [(1 + len(j.more_angles_rad), j.scores_only) for j in jobs] == [
                (1, False), (2, True)]
            assert bool(jobs[0].scale_range) == (k > 0)  # narrowed after the first trusted step
            before = dict(pool.stats.per_worker)
            again = remote.counters.queries.get("job_again", 0)
            a = remote.step(s)
            served = {w: n - before.get(w, 0) for w, n in pool.stats.per_worker.items()}
            missed = remote.counters.queries.get("job_again", 0) - again
            if predict != "smoothed":
                assert missed == 1
            assert set(served) == {worker, "w-second"} and sum(served.values()) == 2 + missed
            assert (a.vx_mps, a.vy_mps, a.omega_radps, a.reached) == (
                b.vx_mps, b.vy_mps, b.omega_radps, b.reached)
            for ra, rb in zip(a.results, b.results, strict=True):
                assert_same_result(ra, rb)
            assert a.estimates.trusted


def test_angles_split_over_the_workers() -> None:
    angles = (-3.0, 0.0, 3.0)
    assert split_angles(angles, 1) == [[-3.0, 0.0, 3.0]]
    assert split_angles(angles, 2) == [[-3.0, 0.0], [3.0]]
    assert split_angles(angles, 3) == split_angles(angles, 5) == [[-3.0], [0.0], [3.0]]
    assert split_angles(angles, 0) == [[-3.0, 0.0, 3.0]]


def test_a_step_locates_one_angle_whatever_the_workers() -> None:
    """One job locates (the predicted angle, alone when there are other workers), the rest
    only score; every angle is in exactly one job."""
    assert plan_step(3, 1, 2) == [JobPlan((0, 1, 2), True)]
    assert plan_step(3, 2, 1) == [JobPlan((1,), True), JobPlan((0, 2), False)]
    assert plan_step(3, 2, 0) == [JobPlan((0,), True), JobPlan((1, 2), False)]
    assert plan_step(3, 3, 2) == plan_step(3, 8, 2) == [
        JobPlan((2,), True), JobPlan((0,), False), JobPlan((1,), False)]
    assert predicted_best(None) == 1 and predicted_best((0.8, 0.7, 0.9)) == 2
