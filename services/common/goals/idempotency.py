"""Idempotency-Keys of goal submissions (issue #7): a retried POST gets the goal it created.

A key is remembered with the request it came with (its canonical JSON) and the goal it created,
in the goal store's ``idempotency`` table, for ``IDEMPOTENCY_TTL_S``; the same key with the same
request replays that goal, with another request it is a conflict (409 at the gateway). The
functions here run inside the store's transaction, with its lock held.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Callable, Iterable

from services.common.goals.model import Goal, MissionError

IDEMPOTENCY_TTL_S = 24 * 3600.0  #: how long an Idempotency-Key is remembered [s]
IDEMPOTENCY_KEY_MAX_LEN = 255


class IdempotencyConflict(MissionError):
    """The Idempotency-Key was used before with another request (the gateway answers 409)."""


def check_idempotency_key(key: str) -> str:
    """1..255 printable ASCII characters; ValueError otherwise."""
    if not isinstance(key, str) or not 1 <= len(key) <= IDEMPOTENCY_KEY_MAX_LEN or not all(
            " " <= c <= "~" for c in key):
        raise ValueError(f"an Idempotency-Key is 1..{IDEMPOTENCY_KEY_MAX_LEN} printable ASCII "
                         "characters")
    return key


def request_of(robot_id: str, target_node: int, waypoints: Iterable[int]) -> str:
    """The canonical form of a submission, as its key remembers it."""
    asked: dict[str, object] = {"robot_id": robot_id, "target_node": target_node}
    waypoints = list(waypoints)
    if waypoints:  # a key from before waypoints existed still matches its request
        asked["waypoints"] = waypoints
    return json.dumps(asked, sort_keys=True)


def expire(db: sqlite3.Connection, now: float, ttl_s: float) -> None:
    """Forget the keys older than ``ttl_s``."""
    db.execute("DELETE FROM idempotency WHERE created_at <= ?", (now - ttl_s,))


def replay(
    db: sqlite3.Connection, key: str, request: str, now: float, ttl_s: float,
    find: Callable[[str], Goal | None],
) -> Goal | None:
    """The goal ``key`` created with this ``request`` (``find`` looks it up), or None for a key
    not seen within ``ttl_s``. Raises IdempotencyConflict when the key came with another
    request, or when its goal is no longer kept."""
    expire(db, now, ttl_s)
    row = db.execute("SELECT request, goal_id FROM idempotency WHERE key = ?",
                     (key,)).fetchone()
    if row is None:
        return None
    if row[0] != request:
        raise IdempotencyConflict(
            f"Idempotency-Key {key!r} was used with another request: {row[0]}")
    goal = find(row[1])
    if goal is None:  # deleted by retention meanwhile: a new goal would drive twice
        raise IdempotencyConflict(
            f"Idempotency-Key {key!r} created goal {row[1]}, which is no longer kept")
    return goal


def remember(db: sqlite3.Connection, key: str, request: str, goal_id: str, now: float) -> None:
    """Keep ``key`` for the goal its request created."""
    db.execute("INSERT INTO idempotency (key, request, goal_id, created_at) VALUES (?, ?, ?, ?)",
               (key, request, goal_id, now))
