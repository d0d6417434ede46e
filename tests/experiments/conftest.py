"""The tiny maps of `tests.experiments.tiny_maps` in a map cache of their own, and a local
Ray for a module."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.experiments.tiny_maps import write_tiny_cache


@pytest.fixture(scope="session")
def tiny_cache(tmp_path_factory) -> Path:
    return write_tiny_cache(tmp_path_factory.mktemp("tiny-maps"))


@pytest.fixture
def tiny_maps(tiny_cache, monkeypatch) -> Path:
    """The map cache of the tiny maps, in STEREONAV_CACHE_DIR for this test (and the
    commands it starts)."""
    monkeypatch.setenv("STEREONAV_CACHE_DIR", str(tiny_cache))
    return tiny_cache


@pytest.fixture(scope="module")
def local_ray():
    """A local Ray of two CPUs for the module (started in process, as the CLI does)."""
    from services.cli.ray_runner import RayRunner

    runner = RayRunner(num_cpus=2)
    yield runner
    runner.shutdown()
