"""The goal store's migration ladder: a store of the previous schema (built here from the DDL
release 0.1.0 shipped) is upgraded in place with its goals, anchors and keys; a store of a
newer schema is refused with a clear error and left untouched, even with --reset-state."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest

from services.common.goals.records import RobotAnchor
from services.common.goals.statefile import SCHEMA_VERSION
from services.common.goals.store import GoalStore, StateCorrupt, StateTooNew, open_store
from shared.method.geometry import Pose2D

#: schema 1, exactly as 0.1.0 wrote it (statefile._V1): the test must not follow later edits
SCHEMA_1 = (
    """CREATE TABLE goals (
        seq INTEGER PRIMARY KEY AUTOINCREMENT,
        goal_id TEXT NOT NULL UNIQUE,
        robot_id TEXT NOT NULL,
        state TEXT NOT NULL,
        created_at REAL NOT NULL,
        updated_at REAL NOT NULL,
        body TEXT NOT NULL)""",
    "CREATE INDEX goals_by_robot ON goals (robot_id, state, seq)",
    "CREATE INDEX goals_by_state ON goals (state, seq)",
    """CREATE TABLE robots (
        robot_id TEXT PRIMARY KEY,
        updated_at REAL NOT NULL,
        body TEXT NOT NULL)""",
    """CREATE TABLE idempotency (
        key TEXT PRIMARY KEY,
        request TEXT NOT NULL,
        goal_id TEXT NOT NULL,
        created_at REAL NOT NULL)""",
    "CREATE INDEX idempotency_by_age ON idempotency (created_at)",
)
ANCHOR = RobotAnchor(2, 5, Pose2D(1.0, -0.5, 0.25), 0.3, "map-abc")


def _schema_1_store(path: Path) -> list[str]:
    """A schema-1 file holding two goals (one active) and an anchor; returns the goal ids."""
    source = GoalStore()  # the goals' JSON bodies, as the store writes them
    first = source.submit("r1", 3)
    source.activate("r1")
    second = source.submit("r1", 4)
    db = sqlite3.connect(path)
    for statement in SCHEMA_1:
        db.execute(statement)
    for goal in (source.find(first.goal_id), source.find(second.goal_id)):
        assert goal is not None
        db.execute("INSERT INTO goals (goal_id, robot_id, state, created_at, updated_at, body) "
                   "VALUES (?, ?, ?, ?, ?, ?)", (goal.goal_id, goal.robot_id, goal.state.value,
                                                 goal.created_at, goal.updated_at,
                                                 json.dumps(goal.to_dict())))
    db.execute("INSERT INTO robots VALUES (?, ?, ?)", ("r1", 1.0, json.dumps(ANCHOR.to_dict())))
    db.execute("PRAGMA user_version = 1")
    db.commit()
    db.close()
    source.close()
    return [first.goal_id, second.goal_id]


def _version(path: Path) -> int:
    db = sqlite3.connect(path)
    try:
        return db.execute("PRAGMA user_version").fetchone()[0]
    finally:
        db.close()


def test_a_schema_1_store_is_upgraded_in_place(tmp_path: Path) -> None:
    path = tmp_path / "goals.sqlite3"
    ids = _schema_1_store(path)
    assert SCHEMA_VERSION > 1
    store = open_store(path)  # no reset asked for: nothing may be moved aside
    try:
        assert [g.goal_id for g in store.goals()] == ids
        assert [g.state.value for g in store.goals()] == ["active", "queued"]
        assert store.anchor("r1") == ANCHOR
        assert store.submit("r2", 1).state.value == "queued"  # and it is writable
    finally:
        store.close()
    assert _version(path) == SCHEMA_VERSION
    assert not list(tmp_path.glob("*.corrupt-*"))
    db = sqlite3.connect(path)
    history = db.execute("SELECT version, release FROM schema_history").fetchall()
    db.close()
    assert [v for v, _ in history] == list(range(2, SCHEMA_VERSION + 1))
    reopened = open_store(path)  # a second open upgrades nothing more
    assert len(reopened.goals()) == 3
    reopened.close()


def test_a_schema_1_file_without_the_goal_tables_is_not_upgraded(tmp_path: Path) -> None:
    path = tmp_path / "goals.sqlite3"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE other (x)")
    db.execute("PRAGMA user_version = 1")
    db.commit()
    db.close()
    with pytest.raises(StateCorrupt, match="not a goal store"):
        open_store(path)
    db = sqlite3.connect(path)
    tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    db.close()
    assert tables == {"other"} and _version(path) == 1  # the upgrade was rolled back


def test_a_newer_store_is_refused_and_left_untouched(tmp_path: Path) -> None:
    path = tmp_path / "goals.sqlite3"
    store = open_store(path)
    store.submit("r1", 1)
    store.close()
    db = sqlite3.connect(path)
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    db.commit()
    db.close()
    before = path.read_bytes()
    for reset in (False, True):  # --reset-state moves corrupt files aside, never this one
        with pytest.raises(StateTooNew, match="newer stereonav") as e:
            open_store(path, reset_corrupt=reset)
        assert str(path) in str(e.value) and f"schema {SCHEMA_VERSION + 1}" in str(e.value)
    assert path.read_bytes() == before and not list(tmp_path.glob("*.corrupt-*"))
    db = sqlite3.connect(path)
    assert db.execute("SELECT count(*) FROM goals").fetchone()[0] == 1
    db.close()
