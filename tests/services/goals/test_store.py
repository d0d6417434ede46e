"""The goal store on disk: what survives a restart (a SIGKILL included), files it refuses,
pagination and retention. The state machine itself: test_state_machine.py; idempotency keys:
test_idempotency.py; the goals on the wire: test_wire.py."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from services.common.goals.model import (
    GoalErrorCode,
    GoalState,
    Residual,
)
from services.common.goals.store import (
    RobotAnchor,
    StateCorrupt,
    StateUnwritable,
    open_store,
)
from shared.method.geometry import Pose2D
from tests.support.goals import Clock

REPO = Path(__file__).resolve().parents[3]


ANCHOR = RobotAnchor(2, 5, Pose2D(1.0, -0.5, 0.25), 0.3, "map-abc")


def test_restart_keeps_finished_queued_and_active_goals_and_the_anchor(tmp_path: Path) -> None:
    path = tmp_path / "state" / "goals.sqlite3"
    store = open_store(path)
    done = store.submit("r2", 1)
    store.activate("r2")
    store.update_feedback(done.goal_id, path=[0, 1], current_node=1,
                          residual=Residual(1, 1.5, -0.5, 0.1))
    done = store.succeed(done.goal_id)
    active, q1, q2 = (store.submit("r1", n) for n in (3, 1, 2))
    store.activate("r1")
    active = store.update_feedback(active.goal_id, path=[0, 2, 3], current_node=2,
                                   residual=Residual(2, 2.0, 1.0, -0.2), anchor=ANCHOR)
    failed = store.fail(store.submit("r3", 4).goal_id, GoalErrorCode.SERVICE_MISSING, "gone")
    store.close()

    again = open_store(path)
    assert again.get(done.goal_id) == done  # feedback and residuals kept
    assert again.get(failed.goal_id) == failed
    assert again.active("r1") == active
    assert [g.goal_id for g in again.queue("r1")] == [q1.goal_id, q2.goal_id]
    assert again.anchor("r1") == ANCHOR and again.anchor("r2") is None
    assert again.robots_with_work() == ["r1"]
    assert again.wait_for_work("r1", timeout=0) == active  # resumes the active goal first
    again.succeed(active.goal_id)
    assert again.wait_for_work("r1", timeout=0).goal_id == q1.goal_id
    again.close()


def test_a_sigkilled_writer_loses_nothing_it_returned(tmp_path: Path) -> None:
    path = tmp_path / "goals.sqlite3"
    script = textwrap.dedent(f"""
        import os, signal
        from services.common.goals.store import open_store
        s = open_store({str(path)!r})
        ids = [s.submit("r1", n).goal_id for n in range(5)]
        s.activate("r1")
        s.update_feedback(ids[0], current_node=3)
        s.cancel(ids[4])
        print(" ".join(ids), flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=REPO, timeout=60)
    assert proc.returncode == -9, proc.stderr
    ids = proc.stdout.split()
    store = open_store(path)  # the lock died with the process
    assert [g.goal_id for g in store.goals()] == ids
    assert store.active("r1").current_node == 3
    assert [g.goal_id for g in store.queue("r1")] == ids[1:4]
    assert store.get(ids[4]).state == GoalState.CANCELED
    store.close()


def test_a_corrupt_file_stops_the_store_naming_it_and_is_moved_aside_only_on_request(
    tmp_path: Path,
) -> None:
    path = tmp_path / "goals.sqlite3"
    garbage = b"this is not sqlite" * 100
    path.write_bytes(garbage)
    with pytest.raises(StateCorrupt) as e:
        open_store(path)
    assert str(path) in str(e.value) and "--reset-state" in str(e.value)
    assert path.read_bytes() == garbage  # never reset silently

    store = open_store(path, reset_corrupt=True, clock=Clock(1.7e9))
    aside = tmp_path / "goals.sqlite3.corrupt-20231114T221320Z"
    assert aside.read_bytes() == garbage
    assert store.goals() == []
    store.submit("r1", 1)
    store.close()
    kept = open_store(path, reset_corrupt=True)  # a sound file is never moved
    assert len(kept.goals()) == 1
    kept.close()


def _sqlite(path: Path, *statements: str) -> None:
    db = sqlite3.connect(path)
    for s in statements:
        db.execute(s)
    db.commit()
    db.close()


@pytest.mark.parametrize("damage, words", [
    (("CREATE TABLE other (x)",), "not a goal store"),
    (("UPDATE goals SET body = '{\"goal_id\": 1}'",), "does not parse"),
    (("UPDATE robots SET body = '[]'",), "anchor does not parse"),
])
def test_files_that_are_not_sound_goal_stores_are_refused(
    tmp_path: Path, damage: tuple[str, ...], words: str
) -> None:
    path = tmp_path / "goals.sqlite3"
    if damage[0].startswith("CREATE"):
        _sqlite(path, *damage)
    else:
        store = open_store(path)
        store.submit("r1", 1)
        store.set_anchor("r1", ANCHOR)
        store.close()
        _sqlite(path, *damage)
    with pytest.raises(StateCorrupt, match=words) as e:
        open_store(path)
    assert str(path) in str(e.value)


def test_an_unwritable_place_stops_the_store_naming_the_path(tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    with pytest.raises(StateUnwritable) as e:
        open_store(blocker / "state" / "goals.sqlite3")
    assert str(blocker / "state" / "goals.sqlite3") in str(e.value)
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        with pytest.raises(StateUnwritable, match="not writable"):
            open_store(locked / "goals.sqlite3")


def test_a_second_controller_cannot_open_a_held_store(tmp_path: Path) -> None:
    path = tmp_path / "goals.sqlite3"
    first = open_store(path)
    with pytest.raises(StateUnwritable, match="another controller"):
        open_store(path)
    first.close()
    open_store(path).close()


def test_pages_newest_first_with_a_cursor_that_survives_new_goals(tmp_path: Path) -> None:
    store = open_store(tmp_path / "goals.sqlite3")
    ids = [store.submit("r1" if k % 3 else "r2", k).goal_id for k in range(25)]
    first = store.page(limit=10)
    assert [g.goal_id for g in first.goals] == ids[::-1][:10]
    assert first.total == 25 and first.next_cursor is not None
    late = store.submit("r1", 99)  # submitted between two pages: not in the next one
    second = store.page(limit=10, cursor=first.next_cursor)
    third = store.page(limit=10, cursor=second.next_cursor)
    assert [g.goal_id for g in second.goals + third.goals] == ids[::-1][10:]
    assert third.next_cursor is None and third.total == 26
    assert late.goal_id == store.page(limit=1).goals[0].goal_id

    oldest = store.page(robot_id="r2", limit=4, order="oldest")
    r2 = [i for k, i in enumerate(ids) if k % 3 == 0]
    assert [g.goal_id for g in oldest.goals] == r2[:4] and oldest.total == len(r2)
    rest = store.page(robot_id="r2", limit=100, order="oldest", cursor=oldest.next_cursor)
    assert [g.goal_id for g in rest.goals] == r2[4:] and rest.next_cursor is None
    store.activate("r1")
    assert [g.goal_id for g in store.page(state="active").goals] == [ids[1]]
    for bad in ({"limit": 0}, {"limit": 501}, {"limit": True}, {"cursor": "-1"},
                {"cursor": "x"}, {"order": "sideways"}, {"state": "bogus"}):
        with pytest.raises(ValueError):
            store.page(**bad)
    store.close()


def test_retention_keeps_the_newest_finished_goals_and_every_unfinished_one(
    tmp_path: Path,
) -> None:
    path = tmp_path / "goals.sqlite3"
    store = open_store(path, keep_finished=3)
    queued = store.submit("r2", 7)
    finished = []
    for k in range(6):
        g = store.submit("r1", k)
        store.activate("r1")
        finished.append(store.succeed(g.goal_id).goal_id if k % 2 else
                        store.fail(g.goal_id, "unreachable", "no path").goal_id)
    active = store.submit("r1", 9)
    store.activate("r1")
    store.close()
    store = open_store(path, keep_finished=3)
    kept = [g.goal_id for g in store.goals()]
    assert kept == [queued.goal_id, *finished[3:], active.goal_id]
    store.close()
