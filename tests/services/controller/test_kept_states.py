"""Relocalisation states and teach jobs are kept in the goal store (issue #26 item 6): a
restarted controller shows them; a teach job the restart cut short shows failed, saying why; a
kept row that does not parse makes the store corrupt, named, not a crash."""

from __future__ import annotations

import sqlite3
import threading
from pathlib import Path

import pytest

from services.common.goals.store import StateCorrupt, open_store
from services.controller.localize import LOCALIZED, LOCALIZING, LOST
from services.controller.teach import Teacher, TeachJob
from shared.bus import keys
from shared.bus.map_schemas import TeachGetRequest, TeachRequest, TeachStatus
from shared.bus.schemas import LocalisationList
from tests.support.scripted_system import FAST, ROBOT, System

#: the path the kept job's robot is told to drive (a teach job's path is the request's)
KEPT_PATH_M = ((1.0, 1.0), (2.0, 1.0), (3.0, 1.0))


def test_relocalisation_states_and_teach_jobs_survive_a_controller_restart(
        tmp_path: Path) -> None:
    s = System(tmp_path, params=FAST, state_dir=tmp_path / "state")
    try:
        assert s.controller is not None
        states = s.controller.missions.localizer.states
        states.set(ROBOT, LOCALIZED, node=2, view=5, confidence=0.8)
        states.set("robot-9", LOST, confidence=0.1, error="no node matched")
        states.set("robot-9", LOCALIZING)  # cut short by the restart: never kept
        # a teach job, running (the scripted robot drives it) as the controller stops
        job = s.ask(keys.CONTROLLER_TEACH_START, TeachRequest(robot_id=ROBOT, name="kept",
                                                              n_nodes=3, path_m=KEPT_PATH_M),
                     TeachStatus)
        s.ctl.stop()
        s.start_controller(FAST)

        kept = s.ask(keys.CONTROLLER_ROBOT_LOCALISATIONS, None, LocalisationList)
        by_robot = {r.robot_id: r for r in kept.robots}
        assert (by_robot[ROBOT].state, by_robot[ROBOT].node, by_robot[ROBOT].view) == (
            LOCALIZED, 2, 5)
        assert by_robot[ROBOT].confidence == pytest.approx(0.8)
        assert (by_robot["robot-9"].state, by_robot["robot-9"].error) == (
            LOST, "no node matched")

        after = s.ask(keys.CONTROLLER_TEACH_GET, TeachGetRequest(job_id=job.job_id),
                      TeachStatus)
        assert (after.robot_id, after.name, after.nodes_total) == (ROBOT, "kept", 3)
        # a clean stop cancels a running job (unless it ended before)
        assert after.state in ("succeeded", "failed", "canceled"), after
    finally:
        s.close()


def test_a_teach_job_a_killed_controller_left_running_shows_failed(tmp_path: Path) -> None:
    path = tmp_path / "goals.sqlite3"
    store = open_store(path)
    left = TeachJob("job-1", ROBOT, "half", 0, 72, nodes_done=30, eta_s=50.0)
    store.set_teach_job(left.to_dict())  # as a SIGKILLed controller leaves it
    store.set_teach_job(TeachJob("job-0", ROBOT, "done", 0, 4, state="succeeded",
                                 nodes_done=4).to_dict())
    teacher = Teacher(None, world_seed=0, profile="paper", realtime=False, period_s=0.1,
                      timeout_s=1.0, counters=None, stop=threading.Event(), store=store)
    half = teacher.get("job-1")
    assert (half.state, half.nodes_done, half.eta_s) == ("failed", 30, None)
    assert half.error is not None and "node 30 of 72" in half.error
    assert teacher.get("job-0").state == "succeeded"
    assert teacher.running(ROBOT) is None  # the robot may teach (or drive) again
    store.close()
    again = open_store(path)  # the failure is kept: a second restart says the same
    assert {j["job_id"]: j["state"] for j in again.teach_jobs()} == {
        "job-0": "succeeded", "job-1": "failed"}
    again.close()


@pytest.mark.parametrize(("table", "key", "row", "says"), [
    ("localisations", "robot-1", '{"robot_id": "robot-1"}', "relocalisation"),
    ("localisations", "robot-1", "not json", "relocalisation"),
    ("teach_jobs", "job-1", '{"job_id": "job-1", "robot_id": "robot-1"}', "teach job"),
])
def test_a_kept_state_that_does_not_parse_is_a_corrupt_store(
        tmp_path: Path, table: str, key: str, row: str, says: str) -> None:
    path = tmp_path / "goals.sqlite3"
    store = open_store(path)
    store.set_localisation({"robot_id": "robot-2", "state": LOCALIZED, "node": 1})
    store.close()
    column = "job_id, robot_id" if table == "teach_jobs" else "robot_id"
    values = "?, 'robot-1'" if table == "teach_jobs" else "?"
    with sqlite3.connect(path) as con:
        con.execute(f"INSERT INTO {table} ({column}, updated_at, body) VALUES ({values}, 0, ?)",
                    (key, row))
    with pytest.raises(StateCorrupt, match=says) as e:
        open_store(path)
    assert str(path) in str(e.value) and "--reset-state" in str(e.value)
