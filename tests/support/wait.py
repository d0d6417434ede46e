"""Waiting in tests for a condition: one helper, so every wait has a timeout, says what it
waited for, and returns what it saw.

Wait on an event where there is one: pass it as `wake`, and the helper sleeps on it rather
than on the clock. A long run (a mission through the launched system) waits on its
`progress` (a goal's revision): the timeout is then the longest time without progress, so a
run that keeps moving on a loaded machine is never cut off by a budget fitted to a quiet one.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")

_UNSEEN = object()


def wait_until(predicate: Callable[[], T], timeout_s: float, *, interval_s: float = 0.05,
               wake: threading.Event | None = None,
               progress: Callable[[], object] | None = None,
               message: str | Callable[[], str] = "") -> T:
    """Call `predicate` until it returns something truthy, and return that.

    Between calls it waits `interval_s`, or until `wake` is set (then cleared). It fails the
    test with an AssertionError naming `message` (a callable is asked then, so it can report
    the last state seen) once `timeout_s` (wall clock) has passed, counted from the start or,
    with `progress`, from the last call after which `progress()` returned a new value.
    `predicate` is called once more at the deadline, so a condition reached just as time runs
    out still passes.
    """
    deadline = time.monotonic() + timeout_s
    seen: object = _UNSEEN
    while True:
        late = time.monotonic() >= deadline
        value = predicate()
        if value:
            return value
        if progress is not None:
            now = progress()
            if seen is _UNSEEN or now != seen:
                seen, late = now, False
                deadline = time.monotonic() + timeout_s
        if late:
            text = message() if callable(message) else message
            what = "without progress" if progress is not None else ""
            raise AssertionError(f"not within {timeout_s:g} s{what and ' ' + what}: "
                                 f"{text or predicate}")
        pause_s = max(0.0, min(interval_s, deadline - time.monotonic()))
        if wake is not None:
            if wake.wait(pause_s):
                wake.clear()
        else:
            time.sleep(pause_s)


#: the states a goal ends in
FINAL_STATES = ("succeeded", "failed", "canceled")


def wait_goal_final(read_goal: Callable[[], dict | None], stall_s: float, *,
                    interval_s: float = 0.2, context: Callable[[], str] | None = None) -> dict:
    """The goal's JSON once it is final, as `read_goal` returns it (None: unreadable now, the
    bus restarting). It waits on the goal's progress, its revision: it fails only when
    `stall_s` pass without a new revision, never because a mission that keeps reaching nodes
    took longer than on a quiet machine."""
    last: list[dict | None] = [None]

    def final() -> dict | None:
        goal = read_goal()
        if goal is not None:
            last[0] = goal
        return goal if goal is not None and goal["state"] in FINAL_STATES else None

    def revision() -> object:
        return None if last[0] is None else last[0].get("revision")

    def report() -> str:
        goal = last[0]
        text = f"goal still {goal['state'] if goal else 'unread'}: {goal}"
        return f"{text}\n{context()}" if context is not None else text

    return wait_until(final, stall_s, interval_s=interval_s, progress=revision, message=report)
