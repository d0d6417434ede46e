"""A child of `stereonav up` stops when the launcher is gone, whatever ended it (SIGKILL too).

The launcher names itself in ``STEREONAV_PARENT_PID``; the child watches that process through
a pidfd (Linux 5.3 and later; elsewhere it polls its parent pid once a second) from a daemon
thread, and sends itself SIGTERM when the launcher ends: it unwinds as ``docker stop`` makes
it, its session closed and its tokens withdrawn.

Why here and not in a ``preexec_fn``: that runs between fork and exec in a copy of a threaded
parent, where whatever another thread held at the fork (the loader's lock that ``ctypes``
needs to load libc, the allocator's) stays held forever, and the child can hang before it
starts. After exec the child is a fresh process. A pidfd also watches the launcher process,
where PR_SET_PDEATHSIG fired when the *thread* that forked the child ended.
"""

from __future__ import annotations

import logging
import os
import select
import signal
import threading
from collections.abc import Mapping

log = logging.getLogger(__name__)

PARENT_PID_ENV = "STEREONAV_PARENT_PID"
POLL_S = 1.0  #: how often the fallback looks at the parent pid [s]


def stop_with_parent(environ: Mapping[str, str]) -> threading.Thread | None:
    """Start watching the process ``STEREONAV_PARENT_PID`` names, if it names one."""
    raw = environ.get(PARENT_PID_ENV, "").strip()
    if not raw:
        return None
    if not raw.isascii() or not raw.isdigit() or int(raw) <= 1:
        log.warning("%s=%r is not a parent pid: not watching it", PARENT_PID_ENV, raw)
        return None
    watcher = threading.Thread(target=_watch, args=(int(raw),), name="parent-watch",
                               daemon=True)
    watcher.start()
    return watcher


def _watch(parent: int) -> None:
    pidfd: int | None = None
    try:
        pidfd = os.pidfd_open(parent)
    except ProcessLookupError:
        pass  # gone already: the check below says so
    except (AttributeError, OSError):  # no pidfd here: poll
        pidfd = None
    try:
        if os.getppid() != parent:  # it ended before we looked: we were handed to another
            _stop(parent)
            return
        if pidfd is not None:
            select.select([pidfd], [], [])  # readable once the process has ended
        else:
            stopped = threading.Event()
            while os.getppid() == parent:
                stopped.wait(POLL_S)
        _stop(parent)
    finally:
        if pidfd is not None:
            os.close(pidfd)


def _stop(parent: int) -> None:
    log.warning("the launcher (pid %d) is gone: stopping", parent)
    os.kill(os.getpid(), signal.SIGTERM)
