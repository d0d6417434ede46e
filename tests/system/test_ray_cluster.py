"""A two-node Ray cluster on this host (two `ray start` processes on loopback, as two hosts
would run them) runs one tiny study end to end: `stereonav tune --ray-address`."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import suppress
from pathlib import Path

import pytest

from tests.experiments.tiny_maps import write_tiny_cache

RAY = str(Path(sys.executable).with_name("ray"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _alive_nodes(address: str, env: dict) -> int:
    probe = (f"import ray; ray.init(address={address!r}, log_to_driver=False); "
             "print(sum(1 for n in ray.nodes() if n['Alive']))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         env=env, timeout=120)
    return int(out.stdout.strip().splitlines()[-1]) if out.returncode == 0 else 0


def _ours(temp_dir: str) -> list[int]:
    """Processes whose command line names this cluster's own temp dir (left by a stop)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if temp_dir.encode() in (entry / "cmdline").read_bytes():
                    pids.append(int(entry.name))
            except OSError:
                continue
    return pids


@pytest.fixture
def two_node_cluster() -> Iterator[tuple[str, dict]]:
    """`ray start --head` and `ray start --address` (one CPU each) on 127.0.0.1, each in a
    process group of its own, stopped at the end (SIGTERM, then SIGKILL for any of its
    processes left)."""
    port = _free_port()
    address = f"127.0.0.1:{port}"
    # a short root of its own: Ray's socket paths must fit 107 characters
    temp_dir = tempfile.mkdtemp(prefix="snray", dir="/tmp")
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    common = ["--node-ip-address=127.0.0.1", "--num-cpus=1", "--block", "--disable-usage-stats"]
    procs = [subprocess.Popen([RAY, "start", "--head", f"--port={port}",
                               "--include-dashboard=false", f"--temp-dir={temp_dir}", *common],
                              start_new_session=True, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 180
        while _alive_nodes(address, env) < 1:
            assert time.monotonic() < deadline, "the head did not start"
            time.sleep(1.0)
        procs.append(subprocess.Popen([RAY, "start", f"--address={address}", *common],
                                      start_new_session=True, env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        while _alive_nodes(address, env) < 2:
            assert time.monotonic() < deadline, "the second node did not join"
            time.sleep(1.0)
        yield address, env
    finally:
        for p in reversed(procs):
            with suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                with suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
        for pid in _ours(temp_dir):
            with suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_a_two_node_cluster_on_this_host_runs_a_study(two_node_cluster, tmp_path):
    address, env = two_node_cluster
    tiny_maps = write_tiny_cache(tmp_path / "maps")
    out = tmp_path / "tune.json"
    cmd = [sys.executable, "-m", "services.cli", "tune", "--ray-address", address,
           "--tune-worlds", "0", "--validate-worlds", "1", "--trials", "2",
           "--experiments", "2", "--min-path-nodes", "2",
           "--storage", f"sqlite:///{tmp_path / 'study.db'}", "--json", str(out)]
    run = subprocess.run(cmd, env={**env, "STEREONAV_CACHE_DIR": str(tiny_maps)},
                         capture_output=True, text=True, timeout=1100)
    assert run.returncode == 0, run.stderr[-3000:]
    doc = json.loads(out.read_text())
    assert doc["ray_cluster"] == {"nodes": 2, "cpus": 2}
    assert doc["finished_trials"] == 2
    assert doc["validation"]["chosen"]["experiments"] == 2
    assert "recommended as the default" in run.stdout
