"""Waiting between retries: jittered exponential backoff that a stop cuts short.

Every loop that re-asks a missing service waits through `Retry`. Fixed sleeps made every client
re-send in step after a router restart; the waits here are "full jitter" (uniform over
``[0, min(cap, first * factor**n)]``, as AWS's architecture note on backoff recommends), so
clients spread out. A wait is ``stop.wait(delay)``: a stop ends it at once, and `Retry.wait`
then says to give up, so no request is sent after shutdown began.
"""

from __future__ import annotations

import random
import time
from dataclasses import dataclass
from typing import Protocol


class StopFlag(Protocol):
    """What a retry needs of a stop event (a threading.Event is one)."""

    def is_set(self) -> bool: ...
    def wait(self, timeout: float | None = None) -> bool: ...


class _NeverStops:
    """A stop that never comes, for loops run without one (its wait is a sleep)."""

    def is_set(self) -> bool:
        return False

    def wait(self, timeout: float | None = None) -> bool:
        time.sleep(timeout or 0.0)
        return False


@dataclass(frozen=True)
class Backoff:
    """The ceiling of wait n (from 0) is ``min(max_s, first_s * factor**n)`` [s]."""

    first_s: float = 0.25
    factor: float = 2.0
    max_s: float = 5.0

    def __post_init__(self) -> None:
        if not (0 < self.first_s <= self.max_s and self.factor >= 1):
            raise ValueError(f"{self}: expected 0 < first_s <= max_s and factor >= 1")

    def ceiling_s(self, attempt: int) -> float:
        # the exponent is bounded so that a loop that retries for days cannot overflow it
        return min(self.max_s, self.first_s * self.factor ** min(attempt, 64))

    def delay_s(self, attempt: int, rng: random.Random) -> float:
        """Wait n: uniform over [0, ceiling_s(n)]."""
        return rng.uniform(0.0, self.ceiling_s(attempt))


class Retry:
    """The waits of one retry loop::

        retry = Retry(stop_event, window_s=30.0)
        while True:
            try:
                return ask(...)
            except ServiceMissing:
                if not retry.wait():
                    raise

    ``wait()`` sleeps the next jittered delay and returns True to try again, or False (at
    once) when ``stop`` is set, or when ``window_s`` has passed since the loop began (the
    last wait is cut to end at the window). ``rng``: the jitter's generator (a fresh one
    seeded by the OS by default: jitter is only useful when clients differ).
    """

    def __init__(self, stop: StopFlag | None = None, *, backoff: Backoff | None = None,
                 window_s: float | None = None, rng: random.Random | None = None) -> None:
        self.stop: StopFlag = stop if stop is not None else _NeverStops()
        self.backoff = backoff or Backoff()
        self.attempts = 0  #: waits so far
        self._rng = rng or random.Random()
        self._deadline = None if window_s is None else time.monotonic() + window_s

    def next_delay_s(self) -> float:
        """The next wait's length, counted as a wait (for loops that schedule rather than
        sleep, e.g. the viz service's step loop)."""
        delay = self.backoff.delay_s(self.attempts, self._rng)
        self.attempts += 1
        return delay

    def wait(self) -> bool:
        if self.stop.is_set():
            return False
        delay = self.next_delay_s()
        if self._deadline is not None:
            left = self._deadline - time.monotonic()
            if left <= 0:
                return False
            delay = min(delay, left)
        return not self.stop.wait(delay)

    def reset(self) -> None:
        """Start the backoff again from the first wait (after a success)."""
        self.attempts = 0
