"""``python -m services.controller`` on a corrupt goal store: it stops naming the file, and with
``--reset-state`` moves the file aside and goes on; ``stereonav up --reset-state`` passes the
flag to the controller, and every child learns the state directory."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest

from services.cli.launcher import LocalSystem, SystemConfig
from tests.support.service_harness import PYTHON, REPO
from tests.support.wait import wait_until

GARBAGE = b"not a goal store " * 64


def _env(state_dir: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("STEREONAV_")}
    # a peer with nobody to talk to: the controller waits for a planner that never comes
    env.update(PYTHONPATH=str(REPO), STEREONAV_STATE_DIR=str(state_dir),
               STEREONAV_ZENOH_MODE="peer", STEREONAV_ZENOH_MULTICAST="off")
    return env


def test_a_corrupt_store_stops_the_controller_and_reset_state_moves_it_aside(
    tmp_path: Path,
) -> None:
    state = tmp_path / "state"
    state.mkdir()
    store = state / "goals.sqlite3"
    store.write_bytes(GARBAGE)
    refused = subprocess.run([PYTHON, "-m", "services.controller"], env=_env(state), cwd=REPO,
                             capture_output=True, text=True, timeout=60)
    assert refused.returncode == 1
    assert str(store) in refused.stderr and "--reset-state" in refused.stderr
    assert store.read_bytes() == GARBAGE

    proc = subprocess.Popen([PYTHON, "-m", "services.controller", "--reset-state"],
                            env=_env(state), cwd=REPO, stderr=subprocess.PIPE, text=True)
    try:
        def set_aside() -> list:
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            return list(state.glob("goals.sqlite3.corrupt-*"))

        (aside,) = wait_until(set_aside, 60, interval_s=0.1,
                              message="the corrupt store was not set aside")
        assert aside.read_bytes() == GARBAGE
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0


def test_up_passes_reset_state_and_the_state_dir_to_its_children(tmp_path: Path) -> None:
    config = SystemConfig(robots=2, state_dir=tmp_path / "st", reset_state=True)
    kids = LocalSystem(config, 4).plan_children()
    controller = next(k for k in kids if k.name == "controller")
    assert controller.args[-2:] == ["services.controller", "--reset-state"]
    # every service; the router keeps no state
    assert {k.env["STEREONAV_STATE_DIR"] for k in kids if k.name != "router"} == {
        str(tmp_path / "st")}
    plain = LocalSystem(SystemConfig(state_dir=tmp_path), 4).plan_children()
    assert next(k for k in plain if k.name == "controller").args[-1] == "services.controller"


def test_up_starts_every_service_with_one_blas_thread(tmp_path: Path) -> None:
    # OpenBLAS's default thread per core spins after each call: six processes on 2 cores
    # would wait on each other's spinning threads
    kids = LocalSystem(SystemConfig(robots=2, workers=2, state_dir=tmp_path), 4).plan_children()
    services = [k for k in kids if k.name != "router"]
    assert len(services) >= 7
    for k in services:
        assert k.env["OPENBLAS_NUM_THREADS"] == "1" and k.env["OMP_NUM_THREADS"] == "1", k.name


def test_up_starts_the_bases_in_an_unknown_frame_when_asked(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`stereonav up --start-unknown`, or STEREONAV_START_UNKNOWN=1 in its own environment
    (its children get none of its STEREONAV_ settings, so it must pass this one on): every
    base, and only the bases, starts with STEREONAV_START_UNKNOWN=1. Without either, none."""
    from services.cli.main import _system_config, build_parser

    def bases_unknown(argv: list[str]) -> list[str | None]:
        args = build_parser().parse_args(["up", "--robots", "2", "--state-dir", str(tmp_path),
                                          *argv])
        kids = LocalSystem(_system_config(args), 4).plan_children()
        assert all("STEREONAV_START_UNKNOWN" not in k.env for k in kids
                   if not k.name.startswith("base-"))
        return [k.env.get("STEREONAV_START_UNKNOWN") for k in kids if k.name.startswith("base-")]

    monkeypatch.setenv("STEREONAV_START_UNKNOWN", "0")
    assert bases_unknown([]) == [None, None]
    assert bases_unknown(["--start-unknown"]) == ["1", "1"]
    monkeypatch.setenv("STEREONAV_START_UNKNOWN", "1")
    assert bases_unknown([]) == ["1", "1"]
