"""The goal store's SQLite file: its layout, opening it safely, and refusing what is unsound.

Tables (the layout's version is ``PRAGMA user_version``, :data:`SCHEMA_VERSION`; the layout is
built by :data:`MIGRATIONS`, each taking a store one version up):

  goals        seq (submission order), goal_id, robot_id, state, created_at, updated_at, and
               ``body``: the whole goal as JSON (`Goal.to_dict`: target, feedback, residuals,
               error). A new goal field (waypoints) or state (paused) needs no new column.
  robots       per robot, the anchor its next mission starts from (`records.RobotAnchor`)
  idempotency  an ``Idempotency-Key``, the request it came with and the goal it created
  schema_history  each version the file was brought to (from 2 on), when and by which release
  traffic_holds   per robot, the nodes the fleet's reservation table released to it (3 on)
  localisations   per robot, its latest relocalisation state (4 on)
  teach_jobs      per teach job, its robot, map, state and progress (4 on)

An older store is upgraded in place when it is opened: the migrations it lacks run in one
transaction, so the file is either upgraded or left as it was. A store of a newer schema than
this release knows is refused (`StateTooNew`) and left untouched, never treated as corrupt.

WAL journal and ``synchronous=FULL``: a transaction is on disk once committed. A lock file
beside the database keeps a second controller off it. Nothing here ever resets a file: a
corrupt one is moved aside, named with the time, only by `move_aside` (``--reset-state``).
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import sqlite3
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

from services.common.goals import robot_states, traffic_holds
from services.common.version import package_version

log = logging.getLogger(__name__)

STATE_FILE = "goals.sqlite3"

_V1 = (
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
_V2 = (
    """CREATE TABLE schema_history (
        version INTEGER PRIMARY KEY,
        applied_at REAL NOT NULL,
        release TEXT NOT NULL)""",
)

#: version 3: the fleet's reservations (issue #26), one row per robot
_V3 = (traffic_holds.SCHEMA_STEP,)

#: version 4: relocalisation states and teach jobs (issue #26), kept like goals
_V4 = robot_states.SCHEMA_STEP

#: the layout's upgrades, in order: MIGRATIONS[i] takes a store from version i to i + 1 (a new
#: file runs them all). To change the layout, append one; never edit one that has shipped.
MIGRATIONS: tuple[tuple[str, ...], ...] = (_V1, _V2, _V3, _V4)
SCHEMA_VERSION = len(MIGRATIONS)
_TABLES = {"goals", "robots", "idempotency", "schema_history"}
_RESET_HINT = "start with --reset-state to move it aside and begin with an empty store"


class StateError(RuntimeError):
    """The state file cannot be used; the message names it and says why."""

    def __init__(self, path: str | Path, reason: str) -> None:
        super().__init__(f"goal store {path}: {reason}")
        self.path, self.reason = str(path), reason


class StateCorrupt(StateError):
    """The file is not a goal store this version can read (``--reset-state`` moves it aside)."""

    def __init__(self, path: str | Path, reason: str) -> None:
        super().__init__(path, f"{reason}; {_RESET_HINT}")


class StateTooNew(StateError):
    """The file was written by a newer stereonav: refused and left as it is (not corrupt)."""

    def __init__(self, path: str | Path, version: int) -> None:
        super().__init__(path, f"written by a newer stereonav (schema {version}; this release "
                               f"reads schemas up to {SCHEMA_VERSION}): run that release or a "
                               "later one; the file is left untouched")
        self.version = version


class StateUnwritable(StateError):
    """The file or its directory cannot be written (or another controller holds it)."""


_UNWRITABLE_HINTS = ("readonly", "read-only", "unable to open", "permission", "disk i/o")


def classify(path: Path, e: sqlite3.Error) -> StateError:
    """What a SQLite error at opening says about the file."""
    text = str(e)
    if isinstance(e, sqlite3.OperationalError) and any(h in text.lower()
                                                       for h in _UNWRITABLE_HINTS):
        return StateUnwritable(path, f"cannot be written: {text}")
    return StateCorrupt(path, f"unreadable ({text})")


def check_place(path: Path) -> None:
    """The directory exists (created if need be) and the file may be written there."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise StateUnwritable(path, f"its directory cannot be created: {e}") from None
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise StateUnwritable(path, f"the directory {path.parent} is not writable")
    if path.exists() and not os.access(path, os.R_OK | os.W_OK):
        raise StateUnwritable(path, "the file is not readable and writable")


def move_aside(path: Path, clock: Callable[[], float]) -> Path:
    """Rename the file (and its WAL) to ``<name>.corrupt-<UTC time>``; returns the new name."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(clock()))
    aside = path.with_name(f"{path.name}.corrupt-{stamp}")
    for suffix in ("", "-wal", "-shm"):
        src = Path(f"{path}{suffix}")
        if src.exists():
            src.rename(Path(f"{aside}{suffix}"))
    return aside


def hold_lock(path: Path) -> IO[str]:
    """An exclusive lock beside the file, held while the returned file is open (the kernel
    drops it when the process dies, SIGKILL included)."""
    try:
        f = open(f"{path}.lock", "a+")  # noqa: SIM115 - held until the store closes
    except OSError as e:
        raise StateUnwritable(path, f"cannot create its lock file: {e}") from None
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise StateUnwritable(path, "another controller has it open") from None
    return f


@contextlib.contextmanager
def transaction(db: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """One write transaction, committed when the block ends (rolled back if it raises)."""
    db.execute("BEGIN IMMEDIATE")
    try:
        yield db
    except BaseException:
        db.execute("ROLLBACK")
        raise
    db.execute("COMMIT")


def connect(path: str) -> tuple[sqlite3.Connection, bool]:
    """The database at ``path`` (``":memory:"`` too) and whether it was new: created with the
    layout if new, else checked (this layout's version, its tables, SQLite's own quick check).
    Raises StateCorrupt / StateUnwritable (sqlite3 errors are classified)."""
    where = Path(path)
    db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
    try:
        created = _prepare(db, where, in_memory=path == ":memory:")
    except sqlite3.Error as e:
        db.close()
        raise classify(where, e) from None
    except StateError:
        db.close()
        raise
    return db, created


def _prepare(db: sqlite3.Connection, path: Path, *, in_memory: bool) -> bool:
    db.execute("PRAGMA busy_timeout = 5000")
    mode = db.execute("PRAGMA journal_mode = WAL").fetchone()[0]
    if not in_memory and mode != "wal":
        raise StateUnwritable(path, f"cannot use the WAL journal (got {mode!r})")
    db.execute("PRAGMA synchronous = FULL")
    version = db.execute("PRAGMA user_version").fetchone()[0]
    tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    created = version == 0 and not tables - {"sqlite_sequence"}
    if version > SCHEMA_VERSION:
        raise StateTooNew(path, version)
    if version <= 0 and not created:
        raise StateCorrupt(path, f"not a goal store (schema {version}, tables "
                                 f"{sorted(tables)})")
    if not created:  # never upgrade a damaged file
        check = db.execute("PRAGMA quick_check").fetchone()[0]
        if check != "ok":
            raise StateCorrupt(path, f"damaged ({check})")
    if version < SCHEMA_VERSION:
        _migrate(db, path, version)
        if not created:
            log.info("goal store %s: upgraded from schema %d to %d", path, version,
                     SCHEMA_VERSION)
    else:
        _check_tables(db, path, version)
    return created


def _check_tables(db: sqlite3.Connection, path: Path, version: int) -> None:
    tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    if not tables >= _TABLES:
        raise StateCorrupt(path, f"not a goal store (schema {version}, tables "
                                 f"{sorted(tables)})")


def _migrate(db: sqlite3.Connection, path: Path, version: int) -> None:
    """Run MIGRATIONS[version:] in one transaction: a failure leaves the file as it was."""
    with transaction(db):
        for to, statements in enumerate(MIGRATIONS[version:], start=version + 1):
            for statement in statements:
                db.execute(statement)
            if to >= 2:  # the history table exists from version 2 on
                db.execute("INSERT INTO schema_history VALUES (?, ?, ?)",
                           (to, time.time(), package_version()))
        # checked inside the transaction: a file that is not a store is not upgraded
        _check_tables(db, path, version)
        db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
