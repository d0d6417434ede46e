"""The recognition worker pool over real in-process Zenoh on loopback.

Each test runs its own embedded router on a free 127.0.0.1 port; workers are client sessions
served in threads (or a subprocess that is SIGKILLed); multicast scouting is off throughout.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import zenoh

from shared.bus import keys
from shared.bus.codec import decode, encode
from shared.bus.pool import (
    JobFailedError,
    JobTimeoutError,
    NoWorkersError,
    WorkerPool,
    WorkerStats,
    serve_worker,
)
from shared.bus.schemas import Compass, ErrorReply, RecognitionJob
from shared.bus.session import Router, open_session, start_router

REPO = Path(__file__).resolve().parents[2]
WAIT_S = 10.0  # upper bound on any wait for an event; tests finish far sooner


def sum_handler(job: RecognitionJob) -> dict:
    """A small deterministic stand-in for the recognition library."""
    lines = job.scene_lines_px.astype(np.float64)
    return {
        "sum": float(lines.sum()) * job.params.get("gain", 1.0),
        "n_lines": int(lines.shape[0]),
        "angle_rad": job.angle_rad,
        "node_view": np.array([job.node_id, job.view], dtype=np.int64),
        "row_sums": lines.sum(axis=1),
    }


def make_jobs(n: int, seed: int = 0, prefix: str = "job") -> list[RecognitionJob]:
    rng = np.random.default_rng(seed)
    return [
        RecognitionJob(
            job_id=f"{prefix}-{i}",
            scene_lines_px=rng.uniform(0, 640, size=(int(rng.integers(5, 300)), 4)),
            node_id=i,
            view=i % 12,
            angle_rad=float(rng.uniform(-0.05, 0.05)),
            params={"gain": 2.0},
        )
        for i in range(n)
    ]


def assert_replies_correct(jobs, replies) -> None:
    assert [r.job_id for r in replies] == [j.job_id for j in jobs]
    for job, reply in zip(jobs, replies, strict=True):
        expected = sum_handler(job)
        assert reply.result["sum"] == pytest.approx(expected["sum"], rel=1e-12)
        assert reply.result["n_lines"] == expected["n_lines"]
        assert reply.result["angle_rad"] == job.angle_rad
        np.testing.assert_array_equal(reply.result["node_view"], [job.node_id, job.view])
        np.testing.assert_allclose(reply.result["row_sums"], expected["row_sums"], rtol=1e-12)


class Workers:
    """Worker threads, each with its own client session of the test's router."""

    def __init__(self, router: Router) -> None:
        self.router = router
        self._running: dict[str, tuple[zenoh.Session, threading.Event, threading.Thread]] = {}

    def start(self, worker_id: str, handler: Callable = sum_handler) -> WorkerStats:
        session = open_session(self.router.client_settings())
        stop, stats = threading.Event(), WorkerStats()
        thread = threading.Thread(
            target=serve_worker,
            args=(session, worker_id, handler, stop),
            kwargs={"stats": stats},
            name=f"worker-{worker_id}",
            daemon=True,
        )
        thread.start()
        self._running[worker_id] = (session, stop, thread)
        return stats

    def session(self, worker_id: str) -> zenoh.Session:
        return self._running[worker_id][0]

    def stop(self, worker_id: str) -> None:
        session, stop, thread = self._running.pop(worker_id)
        stop.set()
        thread.join(WAIT_S)
        session.close()
        assert not thread.is_alive()

    def stop_all(self) -> None:
        for worker_id in list(self._running):
            self.stop(worker_id)


@pytest.fixture
def router() -> Iterator[Router]:
    with start_router() as r:
        yield r


@pytest.fixture
def workers(router: Router) -> Iterator[Workers]:
    w = Workers(router)
    try:
        yield w
    finally:
        w.stop_all()


@pytest.fixture
def client(router: Router) -> Iterator[zenoh.Session]:
    with open_session(router.client_settings()) as s:
        yield s


def test_round_robin_spreads_jobs_over_three_workers(workers: Workers, client) -> None:
    for w in ("w0", "w1", "w2"):
        workers.start(w)
    with WorkerPool(client) as pool:
        assert pool.wait_for_workers(3, WAIT_S) == ["w0", "w1", "w2"]
        jobs = make_jobs(9)
        replies = pool.map(jobs, timeout_s=WAIT_S)
        assert_replies_correct(jobs, replies)
        assert Counter(r.worker_id for r in replies) == {"w0": 3, "w1": 3, "w2": 3}
        # the next batch carries on where the last one stopped: one job per worker again
        replies = pool.map(make_jobs(3, seed=1, prefix="next"), timeout_s=WAIT_S)
        assert sorted(r.worker_id for r in replies) == ["w0", "w1", "w2"]
        assert pool.stats.sent == 12
        assert pool.stats.resent_lost == pool.stats.resent_timeout == 0


def test_a_batch_runs_in_parallel(workers: Workers, client) -> None:
    """Three jobs meet at a barrier inside their handlers: impossible if run one by one."""
    barrier = threading.Barrier(3, timeout=WAIT_S)

    def meeting_handler(job: RecognitionJob) -> dict:
        barrier.wait()
        return sum_handler(job)

    for w in ("w0", "w1", "w2"):
        workers.start(w, meeting_handler)
    with WorkerPool(client) as pool:
        pool.wait_for_workers(3, WAIT_S)
        jobs = make_jobs(3)
        assert_replies_correct(jobs, pool.map(jobs, timeout_s=WAIT_S))


def test_a_new_pool_sees_running_workers_at_once(workers: Workers, client) -> None:
    for w in ("w0", "w1"):
        workers.start(w)
    with WorkerPool(client) as first:
        first.wait_for_workers(2, WAIT_S)
    with WorkerPool(client) as pool:  # initial liveliness get + history
        assert pool.live_workers() == ["w0", "w1"]
        workers.stop("w0")
        assert pool.wait_for_workers(1, WAIT_S, exactly=True) == ["w1"]
        workers.start("w2")
        assert pool.wait_for_workers(2, WAIT_S, exactly=True) == ["w1", "w2"]


VICTIM = """
import sys, threading, time
from shared.bus.pool import serve_worker
from shared.bus.session import BusSettings, open_session

def handler(job):
    print("started", job.job_id, flush=True)
    time.sleep(60)  # never answers: it is killed mid-job
    return {}

print("up", flush=True)
with open_session(BusSettings(mode="client", connect=(sys.argv[1],))) as session:
    serve_worker(session, sys.argv[2], handler, threading.Event())
"""


def test_killed_worker_jobs_are_resent_and_answered_exactly_once(
    router: Router, workers: Workers, client
) -> None:
    executed: list[str] = []

    def recording_handler(job: RecognitionJob) -> dict:
        executed.append(job.job_id)
        return sum_handler(job)

    workers.start("a-worker", recording_handler)
    workers.start("b-worker", recording_handler)
    victim = subprocess.Popen(
        [sys.executable, "-c", VICTIM, router.endpoint, "victim"],
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stdout=subprocess.PIPE,
        text=True,
    )
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in victim.stdout], daemon=True).start()
    try:
        with WorkerPool(client) as pool, ThreadPoolExecutor(1) as ex:
            pool.wait_for_workers(3, WAIT_S)
            jobs = make_jobs(6)
            batch = ex.submit(pool.map, jobs, WAIT_S)
            while (line := lines.get(timeout=WAIT_S)) == "up\n":
                pass
            assert line.startswith("started ")  # the victim is inside a job
            victim.send_signal(signal.SIGKILL)
            replies = batch.result(timeout=WAIT_S)
            assert_replies_correct(jobs, replies)
            assert "victim" not in {r.worker_id for r in replies}
            assert pool.stats.per_worker["victim"] == 2  # round-robin gave it 2 of the 6
            assert pool.stats.resent_lost == 2
            assert pool.stats.resent_timeout == 0
            # the survivors ran every job exactly once (the victim's two after its death)
            assert Counter(executed) == {j.job_id: 1 for j in jobs}
            assert pool.wait_for_workers(2, WAIT_S, exactly=True) == ["a-worker", "b-worker"]
    finally:
        victim.kill()
        victim.wait(WAIT_S)


def test_worker_whose_session_closes_mid_job_loses_it_to_another(workers: Workers, client) -> None:
    started, release = threading.Event(), threading.Event()

    def stuck_handler(job: RecognitionJob) -> dict:
        started.set()
        release.wait(WAIT_S)
        return sum_handler(job)

    workers.start("a-stuck", stuck_handler)
    workers.start("b-fine")
    try:
        with WorkerPool(client) as pool, ThreadPoolExecutor(1) as ex:
            pool.wait_for_workers(2, WAIT_S)
            jobs = make_jobs(2)
            batch = ex.submit(pool.map, jobs, WAIT_S)
            assert started.wait(WAIT_S)
            workers.session("a-stuck").close()
            replies = batch.result(timeout=WAIT_S)
            assert_replies_correct(jobs, replies)
            assert [r.worker_id for r in replies] == ["b-fine", "b-fine"]
            assert pool.stats.resent_lost == 1
    finally:
        release.set()


def test_timed_out_job_is_retried_on_another_worker(workers: Workers, client) -> None:
    release = threading.Event()
    slow_ran: list[str] = []

    def slow_handler(job: RecognitionJob) -> dict:
        slow_ran.append(job.job_id)
        release.wait(WAIT_S)
        return sum_handler(job)

    workers.start("a-slow", slow_handler)
    workers.start("b-fast")
    try:
        with WorkerPool(client) as pool:
            pool.wait_for_workers(2, WAIT_S)
            jobs = make_jobs(1)
            replies = pool.map(jobs, timeout_s=1.0)  # round-robin starts at a-slow
            assert_replies_correct(jobs, replies)
            assert replies[0].worker_id == "b-fast"
            assert slow_ran == ["job-0"]
            assert pool.stats.resent_timeout == 1 and pool.stats.resent_lost == 0
    finally:
        release.set()


def test_job_that_times_out_everywhere_raises(workers: Workers, client) -> None:
    release = threading.Event()

    def stuck(job: RecognitionJob) -> dict:
        release.wait(WAIT_S)
        return {}

    workers.start("only", stuck)
    try:
        with WorkerPool(client, max_attempts=2) as pool:
            pool.wait_for_workers(1, WAIT_S)
            with pytest.raises(JobTimeoutError, match="no reply after 2 attempts"):
                pool.map(make_jobs(1), timeout_s=0.2)
    finally:
        release.set()


def test_no_workers_raises_after_the_grace_period(client) -> None:
    with WorkerPool(client, grace_s=0.3) as pool:
        assert pool.live_workers() == []
        t0 = time.monotonic()
        with pytest.raises(NoWorkersError, match="no recognition worker alive"):
            pool.map(make_jobs(2), timeout_s=1.0)
        assert time.monotonic() - t0 >= 0.3
        with pytest.raises(NoWorkersError):
            pool.wait_for_workers(1, timeout_s=0.1)


def test_worker_arriving_within_the_grace_period_serves_the_batch(workers: Workers, client) -> None:
    with WorkerPool(client, grace_s=WAIT_S) as pool, ThreadPoolExecutor(1) as ex:
        jobs = make_jobs(3)
        batch = ex.submit(pool.map, jobs, WAIT_S)
        workers.start("late")
        assert_replies_correct(jobs, batch.result(timeout=WAIT_S))


def test_garbage_to_a_job_key_gets_an_error_reply_and_the_worker_keeps_serving(
    workers: Workers, client
) -> None:
    stats = workers.start("w0")
    with WorkerPool(client) as pool:
        pool.wait_for_workers(1, WAIT_S)
        key = keys.recognition_job("w0")
        for bad in (b"\x00garbage\xff", encode(Compass(theta_rad=0.0, stamp_s=0.0)), None):
            replies = list(client.get(key, payload=bad, timeout=WAIT_S))
            assert len(replies) == 1 and replies[0].err is not None
            error = decode(replies[0].err.payload.to_bytes(), expected=ErrorReply)
            assert error.code == "bad_request"
        assert stats.rejected == 3
        jobs = make_jobs(2)
        assert_replies_correct(jobs, pool.map(jobs, timeout_s=WAIT_S))
        assert stats.served == 2 and stats.failed == 0


def test_handler_errors_fail_the_job_and_the_worker_keeps_serving(workers: Workers, client) -> None:
    def picky_handler(job: RecognitionJob) -> dict:
        if job.params.get("explode"):
            raise ValueError("model has no lines")
        if job.params.get("bad_result"):
            return {"label": "not a number"}
        return sum_handler(job)

    stats = workers.start("w0", picky_handler)
    with WorkerPool(client) as pool:
        pool.wait_for_workers(1, WAIT_S)
        job = make_jobs(1)[0]
        boom = RecognitionJob(**{**job.__dict__, "job_id": "boom", "params": {"explode": 1.0}})
        with pytest.raises(JobFailedError, match="model has no lines") as info:
            pool.map([job, boom], timeout_s=WAIT_S)
        assert info.value.code == "handler_error" and info.value.job_id == "boom"
        odd = RecognitionJob(**{**job.__dict__, "job_id": "odd", "params": {"bad_result": 1.0}})
        with pytest.raises(JobFailedError, match="label"):
            pool.submit(odd, timeout_s=WAIT_S)
        assert_replies_correct([job], [pool.submit(job, timeout_s=WAIT_S)])
        assert stats.failed == 2 and stats.rejected == 0
        assert pool.stats.resent_lost == pool.stats.resent_timeout == 0


def test_batch_arguments_are_checked(client) -> None:
    with WorkerPool(client, grace_s=0.0) as pool:
        jobs = make_jobs(2)
        with pytest.raises(ValueError, match="unique"):
            pool.map([jobs[0], jobs[0]], timeout_s=1.0)
        with pytest.raises(ValueError):
            pool.map(jobs, timeout_s=0.0)
        assert pool.map([], timeout_s=1.0) == []


def test_a_router_restart_mid_job_does_not_spend_every_attempt() -> None:
    """A job in flight across a router outage is answered once the workers are back. (In the
    launched system, with three workers, a job re-sent at once lost all three attempts within
    10 ms, before the pool heard that every worker was gone; here the order of those events
    is up to zenoh, so this passes with or without the re-send delay: a guard, not a proof.)"""
    started = threading.Event()

    def slow_handler(job: RecognitionJob) -> dict:
        started.set()
        threading.Event().wait(0.5)
        return sum_handler(job)

    router = start_router()
    endpoint = router.endpoint
    workers = Workers(router)
    try:
        for w in ("w1", "w2", "w3"):
            workers.start(w, slow_handler)
        with open_session(router.client_settings()) as client, \
                WorkerPool(client, grace_s=WAIT_S) as pool, ThreadPoolExecutor(1) as ex:
            pool.wait_for_workers(3, WAIT_S)
            jobs = make_jobs(1)
            batch = ex.submit(pool.map, jobs, WAIT_S)
            assert started.wait(WAIT_S)
            router.close()
            threading.Event().wait(0.5)  # an outage, not a blink
            router = start_router(endpoint)
            assert_replies_correct(jobs, batch.result(timeout=3 * WAIT_S))
    finally:
        workers.stop_all()
        router.close()
