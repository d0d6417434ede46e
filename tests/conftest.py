"""Shared fixtures: the default world and its map (built once per test session), the small
synthetic scene of the recognition tests, a Zenoh router on loopback with client sessions of
it for the service tests, a REST client of a module's launched ``system``; no test keeps
state in the user's state directory.

A test module that needs another scope or a running service declares its own ``router`` or
``session`` fixture, which overrides these.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from shared.bus.session import Router, open_session, start_router


@pytest.fixture(scope="session", autouse=True)
def _state_dir_of_the_session(tmp_path_factory):
    """A launched system that names no state directory keeps its goals here, not in
    ~/.local/state/stereonav (tests that restart a system name their own)."""
    old = os.environ.get("STEREONAV_STATE_DIR")
    os.environ["STEREONAV_STATE_DIR"] = str(tmp_path_factory.mktemp("state"))
    yield
    if old is None:
        os.environ.pop("STEREONAV_STATE_DIR", None)
    else:
        os.environ["STEREONAV_STATE_DIR"] = old


@pytest.fixture(scope="session")
def world0():
    from shared.sim.world import generate_world

    return generate_world(0)


@pytest.fixture(scope="session")
def synthetic_world0():
    """The small synthetic scene of `tests.support.synthetic_scene` (seed 0), read-only: the
    recognition and navigation tests share it."""
    from tests.support.synthetic_scene import synthetic_world

    segments = synthetic_world(0)
    segments.setflags(write=False)
    return segments


@pytest.fixture(scope="session")
def map0(tmp_path_factory):
    """The default map (world seed 0, `paper` profile), built through the CLI's own path."""
    from shared.sim.mapbuild import build_map

    return build_map(0, "paper", jobs=2)


@pytest.fixture(scope="module")
def corridor_map(tmp_path_factory, world0) -> Path:
    """Four nodes 0.8 m apart along the corridor of world 0 (paper profile), for the real
    services of `tests.support.scripted_system.real_services` (test_system.py has its own)."""
    import numpy as np

    from shared.method.teaching import ExplorationParams
    from shared.sim.exploration import exploration_path, explore
    from shared.sim.mapbuild import save_built

    start = exploration_path(world0)[0]
    tmap = explore(world0, np.array([start, start + np.array([2.4, 0.0])]),
                   params=ExplorationParams(n_nodes=4, views_per_node=12))
    path = tmp_path_factory.mktemp("maps") / "corridor.snmap"
    save_built(tmap, path)
    return path


@pytest.fixture
def http(system):
    """A REST client of the gateway of the module's launched ``system`` (its token sent)."""
    import httpx

    with httpx.Client(base_url=system.gateway_url, headers=system.auth_headers(),
                      timeout=10.0) as client:
        yield client


@pytest.fixture(scope="module")
def router() -> Iterator[Router]:
    """A Zenoh router on a free loopback port (multicast off), one per test module."""
    with start_router() as r:
        yield r


@pytest.fixture
def session(router: Router) -> Iterator[zenoh.Session]:
    """A client session of ``router``, one per test."""
    with open_session(router.client_settings()) as s:
        yield s
