"""Running stereonav services for the tests: in threads against an embedded loopback router
(`running`, `ServiceThread`), or as child processes (`service_process`, `run_service`); and
the small maps of world 0 they run on (`small_map`, `corridor_stretch`).

Every wait here is bounded by a timeout and ends on an event, never on a bare sleep.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from services.common import SERVICE_PROCESS_ENV, ServiceSettings
from shared.bus import keys
from shared.bus.session import Router
from shared.method.topomap import TopologicalMap
from shared.sim.world import World
from tests.support.wait import wait_until

REPO = Path(__file__).resolve().parents[2]
WAIT_S = 20.0  #: upper bound on any wait; tests finish far sooner

#: garbage payloads every listening key must survive
GARBAGE = (
    b"\x00\xff\xfe garbage",
    b"\x81\xa1v\x01",  # a msgpack map without type and body
    b"\xc1",  # a byte msgpack never uses
    bytes(range(256)) * 4,
)


def settings_for(router: Router, service: str, **overrides: Any) -> ServiceSettings:
    """Settings of ``service`` as a client of ``router`` (multicast off)."""
    values: dict[str, Any] = {"instance": f"{service}-test", "bus": router.client_settings()}
    values.update(overrides)
    return ServiceSettings(service=service, **values)


def child_env(router: Router, **extra: str) -> dict[str, str]:
    """The environment of a service subprocess joining ``router``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("STEREONAV_")}
    env.update(
        SERVICE_PROCESS_ENV,  # as `stereonav up` starts them
        STEREONAV_ZENOH_MODE="client",
        STEREONAV_ZENOH_CONNECT=router.endpoint,
        STEREONAV_ZENOH_MULTICAST="off",
        PYTHONPATH=str(REPO),
    )
    env.update(extra)
    return env


PYTHON = sys.executable


@contextmanager
def service_process(
    name: str, env: Mapping[str, str], **popen: Any
) -> Iterator[subprocess.Popen[str]]:
    """``python -m services.<name>`` as a child process for the ``with`` block (text pipes as
    ``popen`` asks); killed at the end if it still runs."""
    proc = subprocess.Popen([PYTHON, "-m", f"services.{name}"], cwd=REPO, env=env, text=True,
                            **popen)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def run_service(
    name: str, env: Mapping[str, str], timeout_s: float = 60.0
) -> subprocess.CompletedProcess[str]:
    """``python -m services.<name>`` to its end (a service refusing to start): status, output."""
    return subprocess.run([PYTHON, "-m", f"services.{name}"], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout_s)


class ServiceThread:
    """``run(settings, stop_event, **kwargs)`` in a thread; ``stop()`` joins it."""

    def __init__(self, run: Callable[..., None], settings: ServiceSettings, **kwargs: Any) -> None:
        self.settings = settings
        self.stop_event = threading.Event()
        self.error: BaseException | None = None
        self.done = threading.Event()

        def target() -> None:
            try:
                run(settings, self.stop_event, **kwargs)
            except BaseException as e:  # reported by stop()/wait_ready()
                self.error = e
            finally:
                self.done.set()

        self.thread = threading.Thread(target=target, name=settings.service, daemon=True)
        self.thread.start()

    def stop(self) -> None:
        self.stop_event.set()
        assert self.done.wait(WAIT_S), f"{self.settings.service} did not stop"
        if self.error is not None:
            raise self.error


def wait_ready(session: zenoh.Session, service: ServiceThread, timeout_s: float = WAIT_S) -> None:
    """Block until ``service`` declared its readiness token (or fail if it died first)."""
    seen, came = threading.Event(), []
    key = keys.service_alive(service.settings.service, service.settings.instance)

    def token(_sample) -> None:
        came.append(True)
        seen.set()

    def up() -> bool:
        if came:
            return True
        if service.done.is_set():
            raise AssertionError(f"{service.settings.service} ended early: {service.error!r}")
        return False

    sub = session.liveliness().declare_subscriber(key, token, history=True)
    try:
        wait_until(up, timeout_s, interval_s=0.1, wake=seen,
                   message=f"{service.settings.service} not ready")
    finally:
        sub.undeclare()


@contextmanager
def running(
    session: zenoh.Session, run: Callable[..., None], settings: ServiceSettings, **kwargs: Any
) -> Iterator[ServiceThread]:
    """A service running (and ready) for the ``with`` block."""
    svc = ServiceThread(run, settings, **kwargs)
    try:
        wait_ready(session, svc)
        yield svc
    finally:
        svc.stop()


def get_replies(session: zenoh.Session, key: str, payload: bytes | None,
                timeout_s: float = 5.0) -> list[zenoh.Reply]:
    return list(session.get(key, payload=payload, timeout=timeout_s))


@functools.cache
def small_map() -> TopologicalMap:
    """An 8-node map of world 0 (paper profile), explored once per test process (~2.5 s)."""
    from shared.method.teaching import ExplorationParams
    from shared.sim.exploration import exploration_path, explore
    from shared.sim.perturbation import profile
    from shared.sim.world import generate_world

    world = generate_world(0)
    return explore(world, exploration_path(world), profile=profile("paper"),
                   params=ExplorationParams(n_nodes=8, views_per_node=12))


def mid_corridor_m(world: World) -> np.ndarray:
    """(2,) m: 4 m into the corridor (the world's first room), on its centre line: from there
    the robot sees depth ahead both ways (the corridor's end walls leave little to servo on)."""
    c = world.rooms[0]
    return np.array([c.x_min_m + 4.0, c.centre_m[1]])


def corridor_stretch(world: World, n_nodes: int, length_m: float,
                     **params: float) -> TopologicalMap:
    """`n_nodes` explored eastwards along `length_m` of the corridor from `mid_corridor_m`,
    12 views a node, under the `none` profile (`params`: other ExplorationParams fields)."""
    from shared.method.teaching import ExplorationParams
    from shared.sim.exploration import explore
    from shared.sim.perturbation import profile

    start = mid_corridor_m(world)
    return explore(world, np.array([start, start + np.array([length_m, 0.0])]),
                   profile=profile("none"),
                   params=ExplorationParams(n_nodes=n_nodes, views_per_node=12, **params))
