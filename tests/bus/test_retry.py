"""The retry helper every re-asking loop waits through: jittered exponential backoff, capped,
cut short by a stop; and the controller's and the recognition worker's retries stopping at
once on shutdown."""

from __future__ import annotations

import random
import statistics
import threading
import time

import pytest
import zenoh

from services.common import ServiceError
from services.controller.adapters import ServiceMissing, ask_retrying
from services.recognition.service import MODEL_TIMEOUT_S, RecognitionHandler
from shared.bus import keys
from shared.bus.retry import Backoff, Retry
from shared.bus.schemas import CaptureReply, CaptureRequest
from shared.bus.session import Router

#: a stop must end a wait "at once"; this bound only keeps a loaded machine from flaking,
#: against waits of 30 s and more that the old loops slept through
STOPPED_WITHIN_S = 2.0


def test_the_ceiling_doubles_up_to_the_cap() -> None:
    b = Backoff(first_s=0.25, factor=2.0, max_s=5.0)
    assert [b.ceiling_s(n) for n in range(7)] == [0.25, 0.5, 1.0, 2.0, 4.0, 5.0, 5.0]
    assert b.ceiling_s(10**9) == 5.0  # a loop retrying for days does not overflow
    rng = random.Random(0)
    assert max(b.delay_s(n, rng) for n in range(50) for _ in range(20)) <= 5.0
    with pytest.raises(ValueError):
        Backoff(first_s=2.0, max_s=1.0)


def test_delays_are_spread_over_the_whole_ceiling() -> None:
    """Full jitter: clients that failed together do not retry together."""
    b = Backoff(first_s=1.0, factor=2.0, max_s=8.0)
    delays = [b.delay_s(2, random.Random(seed)) for seed in range(400)]  # ceiling 4 s
    assert all(0.0 <= d <= 4.0 for d in delays)
    assert len(set(delays)) == len(delays)
    assert 1.6 < statistics.mean(delays) < 2.4  # uniform on [0, 4]: mean 2
    assert min(delays) < 0.4 and max(delays) > 3.6
    # two loops of their own generators draw different waits
    a, c = Retry(rng=random.Random(1)), Retry(rng=random.Random(2))
    assert [a.next_delay_s() for _ in range(5)] != [c.next_delay_s() for _ in range(5)]
    assert a.attempts == 5
    a.reset()
    assert a.attempts == 0


def test_a_wait_ends_as_soon_as_the_stop_is_set() -> None:
    stop = threading.Event()
    retry = Retry(stop, backoff=Backoff(first_s=60.0, max_s=60.0))
    result: list[bool] = []
    t = threading.Thread(target=lambda: result.append(retry.wait()))
    t.start()
    t.join(0.2)
    assert t.is_alive()  # it is waiting its (long) delay
    stop.set()
    set_at = time.monotonic()
    t.join(STOPPED_WITHIN_S)
    assert not t.is_alive() and result == [False]
    assert time.monotonic() - set_at < STOPPED_WITHIN_S
    assert retry.wait() is False  # stopped: no more waits, no more attempts


def test_the_window_ends_the_retries() -> None:
    retry = Retry(backoff=Backoff(first_s=0.01, max_s=0.02), window_s=0.2)
    t0 = time.monotonic()
    waits = 0
    while retry.wait():
        waits += 1
    assert waits >= 5 and time.monotonic() - t0 < 0.2 + STOPPED_WITHIN_S


def _stop_after(stop: threading.Event, delay_s: float) -> None:
    threading.Timer(delay_s, stop.set).start()


def test_the_controllers_request_retry_gives_up_on_stop(session: zenoh.Session) -> None:
    """Nobody serves the sensor: without the stop this retries for its 30 s window."""
    stop = threading.Event()
    _stop_after(stop, 0.3)
    t0 = time.monotonic()
    with pytest.raises(ServiceMissing):
        ask_retrying(session, "the sensor", keys.robot_capture("nobody"),
                     CaptureRequest(robot_id="nobody", pan_rad=0.0), CaptureReply,
                     timeout_s=0.2, window_s=30.0, stop=stop)
    assert time.monotonic() - t0 < 0.3 + STOPPED_WITHIN_S


def test_the_workers_model_fetch_gives_up_on_stop(router: Router,
                                                 session: zenoh.Session) -> None:
    """No planner: the worker's model fetch retries for its window unless stopped."""
    stop = threading.Event()
    handler = RecognitionHandler(session, stop=stop)
    handler.retry_window_s = 30.0
    _stop_after(stop, 0.3)
    t0 = time.monotonic()
    with pytest.raises(ServiceError):
        handler.model(0, 0)
    assert time.monotonic() - t0 < 0.3 + STOPPED_WITHIN_S + MODEL_TIMEOUT_S  # + one query
