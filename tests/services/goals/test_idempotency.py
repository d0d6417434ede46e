"""Idempotency-Keys of goal submissions (issue #7): a retried request gets the goal it created,
another request under the same key is a conflict, and keys survive restarts until they expire."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.common.goals.model import (
    GoalState,
)
from services.common.goals.store import GoalStore, IdempotencyConflict, open_store
from tests.support.goals import Clock


def test_idempotency_keys_replay_conflict_survive_restarts_and_expire(tmp_path: Path) -> None:
    path = tmp_path / "goals.sqlite3"
    clock = Clock()
    store = open_store(path, clock=clock)
    goal, created = store.submit_once("key-1", "r1", 3)
    assert created
    store.activate("r1")
    clock.t += 60
    again, created = store.submit_once("key-1", "r1", 3)
    assert not created and again.goal_id == goal.goal_id and again.state == GoalState.ACTIVE
    with pytest.raises(IdempotencyConflict, match="another request"):
        store.submit_once("key-1", "r1", 4)
    with pytest.raises(IdempotencyConflict):
        store.submit_once("key-1", "r2", 3)
    other, created = store.submit_once("key-2", "r1", 3)  # another key: another goal
    assert created and other.goal_id != goal.goal_id
    store.close()

    clock.t += 23 * 3600  # a day has not passed since key-1
    store = open_store(path, clock=clock)
    assert store.submit_once("key-1", "r1", 3) == (store.get(goal.goal_id), False)
    clock.t += 3600  # now it has: the key is forgotten, the request makes a new goal
    fresh, created = store.submit_once("key-1", "r1", 4)
    assert created and len(store.goals()) == 3
    for bad in ("", "x" * 256, "tab\there", "é"):
        with pytest.raises(ValueError):
            store.submit_once(bad, "r1", 1)
    store.close()


def test_a_key_whose_goal_retention_deleted_is_a_conflict_not_a_second_goal() -> None:
    store = GoalStore(keep_finished=0)
    goal, _ = store.submit_once("k", "r1", 1)
    store.cancel(goal.goal_id)
    with pytest.raises(IdempotencyConflict, match="no longer kept"):
        store.submit_once("k", "r1", 1)
