"""The wait helper itself: it returns what it saw, fails naming what it waited for, wakes on an
event, and with `progress` times out only when progress stops."""

from __future__ import annotations

import itertools
import threading
import time

import pytest

from tests.support.wait import wait_goal_final, wait_until


def test_returns_the_first_truthy_value() -> None:
    calls = itertools.count()
    assert wait_until(lambda: max(0, next(calls) - 2), 5.0, interval_s=0.001) == 1


def test_fails_after_the_timeout_naming_what_it_waited_for() -> None:
    t0 = time.monotonic()
    with pytest.raises(AssertionError, match="not within 0.2 s: the door to open"):
        wait_until(lambda: False, 0.2, interval_s=0.01, message=lambda: "the door to open")
    assert 0.2 <= time.monotonic() - t0 < 5.0


def test_a_set_event_wakes_it_before_the_interval() -> None:
    wake, ready = threading.Event(), []
    threading.Timer(0.05, lambda: (ready.append(True), wake.set())).start()
    t0 = time.monotonic()
    assert wait_until(lambda: bool(ready), 10.0, interval_s=5.0, wake=wake)
    assert time.monotonic() - t0 < 4.0  # woken by the event, not after the 5 s interval


def test_progress_moves_the_deadline_and_a_stall_fails() -> None:
    ticks = itertools.count()
    # each call makes progress: 30 calls of 10 ms outlast a 0.1 s timeout without failing
    assert wait_until(lambda: next(ticks) >= 30, 0.1, interval_s=0.01,
                      progress=time.monotonic)
    stalled = itertools.count()
    with pytest.raises(AssertionError, match="without progress"):
        wait_until(lambda: False, 0.1, interval_s=0.01,
                   progress=lambda: min(next(stalled), 3))


def test_a_goal_is_waited_for_while_its_revision_moves() -> None:
    revisions = iter([1, 1, 2, 3, 4, 5, 6, 7, 8])
    states = iter(["queued", "active", "active", None, "active", "active", "active", "active",
                   "succeeded"])

    def read() -> dict | None:
        state = next(states)
        return None if state is None else {"state": state, "revision": next(revisions)}

    goal = wait_goal_final(read, 0.05, interval_s=0.01)
    assert goal["state"] == "succeeded"
    stuck = {"state": "active", "revision": 4}
    with pytest.raises(AssertionError, match="without progress: goal still active"):
        wait_goal_final(lambda: stuck, 0.05, interval_s=0.01)
