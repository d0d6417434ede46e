"""`stereonav soak` (issue #26 item 5): goals without pause while random services are SIGKILLed;
at the end every accepted goal is in the store and final, none duplicated, the file intact —
and the checker fails a store that lost or doubled a goal."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import pytest

from services.cli.launcher import LocalSystem, SystemConfig
from services.cli.soak import check_store, run_soak
from services.common.goals.statefile import STATE_FILE
from services.common.goals.store import open_store
from shared.bus.session import free_tcp_port
from tests.system.test_system import N_NODES, corridor_map

__all__ = ["corridor_map"]  # the fixture, shared with the system tests

ROBOTS = {"robot-1", "robot-2"}


def _store_with_goals(tmp_path: Path) -> tuple[Path, dict[str, str]]:
    """A goal store as a soak leaves it: three goals by key, two ended, one of them failed."""
    path = tmp_path / STATE_FILE
    store = open_store(path)
    accepted = {}
    for k, (robot, target) in enumerate((("robot-1", 2), ("robot-2", 1), ("robot-1", 3))):
        goal, created = store.submit_once(f"soak-{k}", robot, target)
        assert created
        accepted[f"soak-{k}"] = goal.goal_id
    for robot in ("robot-1", "robot-2"):
        goal = store.activate(robot)
        assert goal is not None
        store.succeed(goal.goal_id) if robot == "robot-1" else store.fail(
            goal.goal_id, "node_not_reached", "by the test")
    store.cancel(accepted["soak-2"])
    store.submit_once(None, "robot-2", 3, waypoints=(3,))  # traffic control's own goal
    store.cancel(store.queue("robot-2")[0].goal_id)
    store.close()
    return path, accepted


def _tampered(path: Path, name: str, sql: str, args: tuple) -> Path:
    copy = path.with_name(name)
    shutil.copy(path, copy)
    with sqlite3.connect(copy) as con:
        con.execute(sql, args)
    return copy


def test_the_checker_passes_a_whole_store_and_fails_a_tampered_one(tmp_path: Path) -> None:
    path, accepted = _store_with_goals(tmp_path)
    report = check_store(path, accepted, ROBOTS)
    assert report["ok"], report
    assert (report["accepted"], report["in_store"], report["traffic_goals"]) == (3, 4, 1)

    lost = _tampered(path, "lost.sqlite3", "DELETE FROM goals WHERE goal_id = ?",
                     (accepted["soak-1"],))
    report = check_store(lost, accepted, ROBOTS)
    assert not report["ok"] and report["lost"] == [accepted["soak-1"]]

    doubled = tmp_path / "doubled.sqlite3"
    shutil.copy(path, doubled)
    with sqlite3.connect(doubled) as con:  # a retry that made a second goal
        seq, goal_id, robot, state, created, updated, body = con.execute(
            "SELECT * FROM goals WHERE goal_id = ?", (accepted["soak-0"],)).fetchone()
        con.execute("INSERT INTO goals (goal_id, robot_id, state, created_at, updated_at, body)"
                    " VALUES (?, ?, ?, ?, ?, ?)", ("f" * 16, robot, state, created, updated,
                                                   body.replace(goal_id, "f" * 16)))
    report = check_store(doubled, accepted, ROBOTS)
    assert not report["ok"] and report["duplicated"] == [f"goal {'f' * 16}"]

    unfinished = _tampered(path, "unfinished.sqlite3",
                           "UPDATE goals SET state = 'active' WHERE goal_id = ?",
                           (accepted["soak-2"],))
    report = check_store(unfinished, accepted, ROBOTS)
    assert not report["ok"] and report["not_final"] == [accepted["soak-2"]]


def _system(corridor_map: Path, tmp_path: Path, robots: int) -> LocalSystem:
    config = SystemConfig(workers=2, robots=robots, port=free_tcp_port(),
                          zenoh_listen=f"tcp/127.0.0.1:{free_tcp_port()}",
                          map_path=str(corridor_map), log_dir=tmp_path / "logs",
                          profile="none", state_dir=tmp_path / "state")
    system = LocalSystem(config, N_NODES)
    system.start(ready_timeout_s=180)
    return system


@pytest.mark.timeout(900)
def test_a_short_soak_with_a_kill_every_few_seconds_loses_nothing(corridor_map, tmp_path):
    system = _system(corridor_map, tmp_path, robots=1)
    result = run_soak(system, minutes=0.75, kill_every_s=8.0, seed=1, drain_s=300.0,
                      say=lambda line: None)
    store = result["store"]
    assert result["ok"], json.dumps(result, indent=2)
    assert result["kills"] >= 4 and sum(result["restarts"].values()) >= 4
    assert store["accepted"] >= 1 and set(result["states"]) <= {"succeeded", "failed",
                                                                 "canceled"}
    assert store["lost"] == store["not_final"] == store["duplicated"] == []
    assert store["integrity"] == ["ok"]


@pytest.mark.slow
@pytest.mark.timeout(2400)
def test_a_ten_minute_soak_of_two_robots_loses_nothing(corridor_map, tmp_path):
    from services.cli.main import main

    out = tmp_path / "soak.json"
    code = main(["soak", "--minutes", "10", "--robots", "2", "--kill-every", "30",
                 "--map", str(corridor_map), "--profile", "none", "--port",
                 str(free_tcp_port()), "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}",
                 "--state-dir", str(tmp_path / "state"), "--log-dir", str(tmp_path / "logs"),
                 "--json", str(out)])
    result = json.loads(out.read_text())
    assert code == 0 and result["ok"], json.dumps(result, indent=2)
    assert result["kills"] >= 15 and result["store"]["accepted"] >= 2
