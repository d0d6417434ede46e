"""A service started by `stereonav up` stops by itself when the launcher is SIGKILLed: it
watches the process named in STEREONAV_PARENT_PID (no preexec_fn in the launcher)."""

from __future__ import annotations

import inspect
import signal
import subprocess
import sys
import time
from pathlib import Path

import zenoh

from services.cli import launcher
from services.common.parent import PARENT_PID_ENV
from shared.bus import keys
from shared.bus.session import Router
from tests.support.service_harness import REPO, WAIT_S, child_env

#: the watcher sees the launcher's end at once (a pidfd); the slack is for a loaded machine
STOP_BOUND_S = 10.0

#: a stand-in launcher: starts one worker naming itself as the parent, then waits to be killed
LAUNCHER = """
import os, subprocess, sys
env = dict(os.environ, {name}=str(os.getpid()))
log = open(sys.argv[1], "w")
child = subprocess.Popen([sys.executable, "-m", "services.recognition"], env=env, stderr=log)
print(child.pid, flush=True)
child.wait()
"""


def _live(session: zenoh.Session, key: str) -> bool:
    return any(r.ok is not None for r in session.liveliness().get(key, timeout=1.0))


def test_a_child_stops_when_its_launcher_is_killed(router: Router, session: zenoh.Session,
                                                   tmp_path: Path) -> None:
    log = tmp_path / "worker.log"
    env = child_env(router, STEREONAV_INSTANCE="w-orphan")
    key = keys.service_alive("recognition", "w-orphan")
    parent = subprocess.Popen([sys.executable, "-c", LAUNCHER.format(name=PARENT_PID_ENV),
                               str(log)], cwd=REPO, env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert parent.stdout is not None
        int(parent.stdout.readline())  # the worker's pid: it was started
        deadline = time.monotonic() + WAIT_S
        while not _live(session, key):
            assert time.monotonic() < deadline, log.read_text()
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=WAIT_S)
        killed = time.monotonic()
        while "recognition stopped" not in log.read_text():
            assert time.monotonic() - killed < STOP_BOUND_S, log.read_text()
            time.sleep(0.1)
        assert "the launcher (pid" in log.read_text()
        assert not _live(session, key)  # it left the bus as a SIGTERM makes it
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()


def test_the_launcher_forks_without_a_preexec_fn() -> None:
    source = inspect.getsource(launcher)
    assert "preexec_fn" not in source and "ctypes" not in source
