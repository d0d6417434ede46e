"""Keep child processes running: a child that exits, for any reason, is started again (DESIGN §8).

The restart waits 0.5 s, doubling with each failure in a row up to 10 s; a child that stayed up
60 s starts counting afresh. A child that failed 5 times in a row within a minute is reported
once (it is crash-looping: a person should look) and is retried at the slowest pace meanwhile.
Nothing here stops because one child stopped: only `stop()` ends the children, each with
SIGTERM and, after a grace period, SIGKILL; a child marked ``stop_last`` (the router the others
talk through) is stopped once the others are gone, so they can still say goodbye on the bus.

The supervisor only polls (`poll()`, or `run()` in a loop) with an injectable clock, so the
tests drive it with fake children and fake time.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import subprocess
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Protocol

log = logging.getLogger(__name__)


class Process(Protocol):
    """What the supervisor needs of a child (subprocess.Popen has it)."""

    pid: int
    returncode: int | None

    def poll(self) -> int | None: ...

    def send_signal(self, sig: int) -> None: ...

    def kill(self) -> None: ...

    def wait(self, timeout: float | None = None) -> int: ...


@dataclass(frozen=True)
class Backoff:
    """When to restart: ``initial_s`` doubling per failure in a row, at most ``max_s``."""

    initial_s: float = 0.5
    max_s: float = 10.0
    #: up this long, a child's next exit starts a fresh count
    reset_after_s: float = 60.0
    #: this many failures in a row within ``burst_window_s``: reported, retried every max_s
    burst: int = 5
    burst_window_s: float = 60.0

    def delay_s(self, failures: int) -> float:
        """The wait before the restart that follows the ``failures``-th failure in a row."""
        return min(self.initial_s * 2.0 ** max(0, failures - 1), self.max_s)


@dataclass
class ChildSpec:
    """A child to keep running: how to start it, and how to read its last stderr lines."""

    name: str
    start: Callable[[], Process]
    tail: Callable[[], str] = field(default=lambda: "")
    #: stopped after every other child (what the others need to stop cleanly: the router)
    stop_last: bool = False


@dataclass
class Child:
    """A supervised child's state."""

    spec: ChildSpec
    proc: Process | None = None
    started_at: float | None = None
    failures: int = 0  #: in a row (reset after `reset_after_s` up)
    failure_times: deque[float] = field(default_factory=lambda: deque(maxlen=64))
    restart_at: float | None = None
    reported: bool = False  #: crash-looping, and said so
    restarts: int = 0  #: in all

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.returncode is None


class Supervisor:
    """Starts ``specs`` and keeps them running until `stop()`.

    on_report(name, message) is called once when a child starts crash-looping (besides the
    log's error). ``clock`` is monotonic seconds.
    """

    def __init__(self, specs: Iterable[ChildSpec], *, backoff: Backoff | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 on_report: Callable[[str, str], None] | None = None) -> None:
        self.backoff = backoff or Backoff()
        self.clock = clock
        self.on_report = on_report
        specs = list(specs)
        self.children = {s.name: Child(s) for s in specs}
        if len(self.children) != len(specs):
            raise ValueError("child names must differ")
        self._lock = threading.RLock()
        self._stopping = False
        self.grace_s = 5.0  #: run()'s stop: SIGTERM, then SIGKILL after this long

    # -- one pass ---------------------------------------------------------------------------

    def start_all(self, only: Iterable[str] | None = None) -> None:
        """Start the children (or those named in ``only``) that are not running or waiting."""
        names = set(self.children if only is None else only)
        with self._lock:
            for child in self.children.values():
                if child.name in names and child.proc is None and child.restart_at is None:
                    self._start(child)

    def poll(self) -> None:
        """Reap what exited, schedule its restart, start what is due."""
        with self._lock:
            if self._stopping:
                return
            now = self.clock()
            for child in self.children.values():
                if child.running:
                    assert child.proc is not None and child.started_at is not None
                    if child.proc.poll() is None:
                        if now - child.started_at >= self.backoff.reset_after_s:
                            child.failures, child.reported = 0, False  # healthy again
                        continue
                    self._exited(child, now)
                if child.restart_at is not None and now >= child.restart_at:
                    self._start(child)

    def _start(self, child: Child) -> None:
        child.restart_at = None
        try:
            child.proc = child.spec.start()
        except OSError as e:  # could not even exec: a failure like any other
            log.error("%s could not start: %s", child.name, e)
            child.proc, child.started_at = None, self.clock()
            self._exited(child, self.clock())
            return
        child.started_at = self.clock()

    def _exited(self, child: Child, now: float) -> None:
        b = self.backoff
        up_s = now - (child.started_at if child.started_at is not None else now)
        if up_s >= b.reset_after_s:
            child.failures, child.reported = 0, False
        child.failures += 1
        child.failure_times.append(now)
        looping = (child.failures >= b.burst
                   and now - child.failure_times[-b.burst] <= b.burst_window_s)
        delay_s = b.max_s if looping else b.delay_s(child.failures)
        child.restart_at = now + delay_s
        child.restarts += 1
        code = child.proc.returncode if child.proc is not None else None
        tail = child.spec.tail()
        log.warning("%s exited (%s) after %.1f s up; restarting in %.1f s%s", child.name,
                    describe_exit(code), up_s, delay_s, f"; its last lines:\n{tail}" if tail else "")
        if looping and not child.reported:
            child.reported = True
            message = (f"{child.name} failed {child.failures} times in a row within "
                       f"{b.burst_window_s:.0f} s; retrying every {b.max_s:.0f} s")
            log.error("%s%s", message, f"; its last lines:\n{tail}" if tail else "")
            if self.on_report is not None:
                self.on_report(child.name, message)

    # -- views ------------------------------------------------------------------------------

    def crash_looping(self) -> list[str]:
        """Children reported as crash-looping and not yet healthy again."""
        with self._lock:
            return [c.name for c in self.children.values() if c.reported]

    def pid(self, name: str) -> int | None:
        with self._lock:
            child = self.children[name]
            return child.proc.pid if child.running and child.proc is not None else None

    # -- the loop and the end ---------------------------------------------------------------

    def run(self, stop: threading.Event, period_s: float = 0.1) -> None:
        """Poll until ``stop`` is set, then `stop(self.grace_s)` the children from this thread
        (the one that forked the restarted children, and outlives them)."""
        while not stop.wait(period_s):
            self.poll()
        self.stop(self.grace_s)

    def stop(self, grace_s: float = 5.0) -> dict[str, int | None]:
        """SIGTERM every running child, SIGKILL what is left after ``grace_s``; no restarts
        from now on. Returns each child's exit status (None: it was not running)."""
        with self._lock:
            self._stopping = True
            for last in (False, True):  # the stop_last ones once the others are gone
                terminate([(c.name, c.proc) for c in self.children.values()
                           if c.running and c.proc is not None and c.spec.stop_last == last],
                          grace_s)
            return {c.name: (c.proc.returncode if c.proc is not None else None)
                    for c in self.children.values()}


def terminate(live: Iterable[tuple[str, Process]], grace_s: float) -> None:
    """SIGTERM each ``(name, process)``, SIGKILL those still running after ``grace_s``."""
    live = list(live)
    for _, proc in live:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for name, proc in live:
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            log.warning("%s did not stop within %.0f s: killing it", name, grace_s)
            proc.kill()
            proc.wait()


def describe_exit(code: int | None) -> str:
    """``status 1``, ``killed by SIGKILL`` (Popen's negative codes), or ``did not start``."""
    if code is None:
        return "did not start"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"status {code}"
