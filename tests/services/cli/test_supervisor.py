"""The supervisor with fake children and a fake clock: restarts on any exit, the backoff sequence,
the reset after 60 s up, the crash-loop report, the clean stop; then real processes."""

from __future__ import annotations

import logging
import signal
import subprocess
import sys
import threading

import pytest

from services.cli.supervisor import Backoff, ChildSpec, Supervisor, describe_exit
from tests.support.wait import wait_until


class Clock:
    def __init__(self) -> None:
        self.now_s = 1000.0

    def __call__(self) -> float:
        return self.now_s

    def advance(self, dt_s: float) -> None:
        self.now_s += dt_s


class FakeProcess:
    """A child that runs until `exit(code)`; it obeys SIGTERM unless told to ignore it."""

    pids = iter(range(100, 10_000))

    def __init__(self, ignores_sigterm: bool = False) -> None:
        self.pid = next(self.pids)
        self.returncode: int | None = None
        self._code: int | None = None
        self.ignores_sigterm = ignores_sigterm
        self.signals: list[int] = []

    def exit(self, code: int) -> None:
        self._code = code

    def poll(self) -> int | None:
        if self._code is not None:
            self.returncode = self._code
        return self.returncode

    def send_signal(self, sig: int) -> None:
        self.signals.append(sig)
        if not self.ignores_sigterm:
            self.exit(-sig)

    def kill(self) -> None:
        self.signals.append(signal.SIGKILL)
        self.exit(-signal.SIGKILL)

    def wait(self, timeout: float | None = None) -> int:
        if self.poll() is None:
            raise subprocess.TimeoutExpired("fake", timeout or 0)
        return self.returncode  # type: ignore[return-value]


class Fakes:
    """Children named a, b, ...: every start makes a new FakeProcess, kept in `started`."""

    def __init__(self, *names: str, fail_to_start: set[str] | None = None) -> None:
        self.started: dict[str, list[FakeProcess]] = {n: [] for n in names}
        self.fail_to_start = fail_to_start or set()
        self.reports: list[tuple[str, str]] = []
        self.clock = Clock()
        self.sup = Supervisor([ChildSpec(n, self._starter(n), tail=lambda n=n: f"  | {n} died")
                               for n in names],
                              clock=self.clock, on_report=lambda *r: self.reports.append(r))

    def _starter(self, name: str):
        def start() -> FakeProcess:
            if name in self.fail_to_start:
                raise FileNotFoundError(f"no such program for {name}")
            p = FakeProcess()
            self.started[name].append(p)
            return p
        return start

    def current(self, name: str) -> FakeProcess:
        return self.started[name][-1]

    def crash(self, name: str, code: int = 1, after_s: float = 0.0) -> float:
        """Let `name` run `after_s`, exit with `code`; poll; return the restart delay."""
        self.clock.advance(after_s)
        self.current(name).exit(code)
        self.sup.poll()
        child = self.sup.children[name]
        assert child.restart_at is not None
        return child.restart_at - self.clock.now_s

    def wait_restart(self, name: str) -> None:
        child = self.sup.children[name]
        n = len(self.started[name])
        self.clock.now_s = child.restart_at - 0.01
        self.sup.poll()
        assert len(self.started[name]) == n, "restarted before its delay"
        self.clock.now_s = child.restart_at
        self.sup.poll()
        assert len(self.started[name]) == n + 1, "not restarted at its delay"


@pytest.mark.parametrize("code", [0, 1, 2, -signal.SIGKILL, -signal.SIGSEGV])
def test_any_exit_is_restarted_and_the_others_keep_running(code: int) -> None:
    f = Fakes("a", "b")
    f.sup.start_all()
    b = f.current("b")
    assert f.crash("a", code) == 0.5
    f.wait_restart("a")
    assert f.current("b") is b and b.poll() is None and b.signals == []
    assert f.sup.children["a"].restarts == 1


def test_backoff_doubles_to_ten_seconds() -> None:
    f = Fakes("a")
    f.sup.start_all()
    f.sup.backoff = Backoff(burst=100)  # this test is about the sequence, not the report
    delays = []
    for _ in range(8):
        delays.append(f.crash("a", after_s=1.0))
        f.wait_restart("a")
    assert delays == [0.5, 1.0, 2.0, 4.0, 8.0, 10.0, 10.0, 10.0]
    assert [Backoff().delay_s(n) for n in range(1, 8)] == [0.5, 1, 2, 4, 8, 10, 10]


def test_sixty_seconds_up_resets_the_backoff() -> None:
    f = Fakes("a")
    f.sup.start_all()
    assert f.crash("a", after_s=1.0) == 0.5
    f.wait_restart("a")
    assert f.crash("a", after_s=1.0) == 1.0
    f.wait_restart("a")
    assert f.crash("a", after_s=59.0) == 2.0  # 59 s is not enough
    f.wait_restart("a")
    assert f.crash("a", after_s=60.0) == 0.5  # 60 s up: counted afresh
    f.wait_restart("a")
    f.clock.advance(61.0)
    f.sup.poll()  # noticed while still running, too
    assert f.sup.children["a"].failures == 0


def test_five_failures_within_a_minute_are_reported_once_and_retried_slowly() -> None:
    f = Fakes("a", "b")
    f.sup.start_all()
    delays = []
    for _ in range(8):
        delays.append(f.crash("a", code=3, after_s=0.2))
        if len(delays) < 5:
            assert f.reports == [] and f.sup.crash_looping() == []
        f.wait_restart("a")
    # the 5th failure came 0.5+1+2+4 s + 5 x 0.2 s after the first: within the minute
    assert delays == [0.5, 1.0, 2.0, 4.0, 10.0, 10.0, 10.0, 10.0]
    assert len(f.reports) == 1 and f.reports[0][0] == "a"
    assert "5 times in a row" in f.reports[0][1]
    assert f.sup.crash_looping() == ["a"]
    f.clock.advance(60.0)  # healthy for a minute: no longer crash-looping
    f.sup.poll()
    assert f.sup.crash_looping() == []
    for _ in range(5):
        f.crash("a", after_s=0.1)
        f.wait_restart("a")
    assert len(f.reports) == 2  # a new crash loop is a new report


def test_five_failures_spread_over_more_than_a_minute_are_not_reported() -> None:
    f = Fakes("a")
    f.sup.start_all()
    delays = []
    for _ in range(6):
        delays.append(f.crash("a", after_s=20.0))  # 20 s up each: 5 failures span > 60 s
        f.wait_restart("a")
    assert f.reports == [] and delays == [0.5, 1.0, 2.0, 4.0, 8.0, 10.0]


def test_a_child_that_cannot_start_is_retried_and_reported() -> None:
    f = Fakes("a", "b", fail_to_start={"a"})
    f.sup.start_all()
    assert f.started["a"] == [] and f.sup.children["a"].restart_at == f.clock.now_s + 0.5
    for _ in range(6):
        f.clock.now_s = f.sup.children["a"].restart_at
        f.sup.poll()
    assert len(f.reports) == 1 and f.sup.pid("a") is None and f.sup.pid("b") is not None
    f.fail_to_start.clear()
    f.clock.now_s = f.sup.children["a"].restart_at
    f.sup.poll()
    assert f.sup.pid("a") == f.current("a").pid


def test_restart_is_logged_with_the_last_lines(caplog: pytest.LogCaptureFixture) -> None:
    f = Fakes("a")
    f.sup.start_all()
    with caplog.at_level(logging.WARNING, logger="services.cli.supervisor"):
        f.crash("a", code=-signal.SIGKILL, after_s=3.0)
    assert "a exited (killed by SIGKILL) after 3.0 s up; restarting in 0.5 s" in caplog.text
    assert "| a died" in caplog.text


def test_stop_terminates_every_child_and_restarts_nothing() -> None:
    f = Fakes("a", "b", "c")
    f.sup.start_all()
    f.current("c").ignores_sigterm = True
    f.crash("b")  # b waits for its restart
    codes = f.sup.stop(grace_s=0.05)
    assert codes == {"a": -signal.SIGTERM, "b": 1, "c": -signal.SIGKILL}
    assert f.current("c").signals == [signal.SIGTERM, signal.SIGKILL]
    f.clock.advance(100.0)
    f.sup.poll()
    assert [len(v) for v in f.started.values()] == [1, 1, 1]


def test_a_stop_last_child_is_stopped_once_the_others_have_exited() -> None:
    order: list[str] = []

    class Logged(FakeProcess):
        def __init__(self, name: str) -> None:
            super().__init__(ignores_sigterm=True)  # exits only when waited on: see wait()
            self.name = name

        def send_signal(self, sig: int) -> None:
            order.append(f"term {self.name}")
            super().send_signal(sig)

        def wait(self, timeout: float | None = None) -> int:
            if self.returncode is None:
                order.append(f"exit {self.name}")
                self.exit(0)
            return super().wait(timeout)

    sup = Supervisor([ChildSpec("router", lambda: Logged("router"), stop_last=True),
                      ChildSpec("a", lambda: Logged("a")), ChildSpec("b", lambda: Logged("b"))])
    sup.start_all()
    assert sup.stop(grace_s=1.0) == {"router": 0, "a": 0, "b": 0}
    assert order == ["term a", "term b", "exit a", "exit b", "term router", "exit router"]


def test_start_all_can_start_some_first_and_starts_nobody_twice() -> None:
    f = Fakes("router", "a", "b")
    f.sup.start_all(only=["router"])
    assert [len(v) for v in f.started.values()] == [1, 0, 0]
    f.sup.start_all()
    f.sup.start_all()
    assert [len(v) for v in f.started.values()] == [1, 1, 1]


def test_names_must_differ() -> None:
    with pytest.raises(ValueError):
        Supervisor([ChildSpec("a", FakeProcess), ChildSpec("a", FakeProcess)])


def test_describe_exit() -> None:
    assert describe_exit(0) == "status 0" and describe_exit(None) == "did not start"
    assert describe_exit(-9) == "killed by SIGKILL"


def test_real_processes_are_restarted_after_sigkill() -> None:
    """The loop on the real clock: a SIGKILLed `sleep` is back within its 0.5 s delay."""
    def start() -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])

    sup = Supervisor([ChildSpec("sleeper", start)])
    sup.start_all()
    stop = threading.Event()
    loop = threading.Thread(target=sup.run, args=(stop, 0.02), daemon=True)
    loop.start()
    try:
        first = sup.pid("sleeper")
        assert first is not None
        sup.children["sleeper"].proc.kill()  # type: ignore[union-attr]
        wait_until(lambda: sup.pid("sleeper") not in (None, first), 10.0, interval_s=0.02,
                   message="not restarted")
    finally:
        stop.set()
        loop.join(10.0)  # the loop stops the children itself, from the thread that forked them
    assert not loop.is_alive()
    assert sup.children["sleeper"].proc.returncode == -signal.SIGTERM  # type: ignore[union-attr]
    assert sup.stop() == {"sleeper": -signal.SIGTERM}  # idempotent
