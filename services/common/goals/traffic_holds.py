"""The fleet's reservations on disk (issue #26, DESIGN §12): what each robot holds of the map,
kept with the goals so that a restarted controller gives no robot's floor to another.

A row per robot: the base released to it (its nodes in driving order, the node it stands on
first: `shared.method.traffic.Hold.route`). Leases are not kept: they are the controller's
clock, and a restarted controller gives every robot a fresh one.

The table is the store's schema version 3 (`SCHEMA_STEP`, a rung of
`statefile.MIGRATIONS`): an older file gains it when it is opened, and nothing else changes.
The functions run inside the store's transaction, with its lock held.
"""

from __future__ import annotations

import json
import sqlite3

TABLE = "traffic_holds"
SCHEMA_STEP = f"""CREATE TABLE IF NOT EXISTS {TABLE} (
    robot_id TEXT PRIMARY KEY,
    updated_at REAL NOT NULL,
    route TEXT NOT NULL)"""


def save(db: sqlite3.Connection, robot_id: str, route: tuple[int, ...] | None,
         now: float) -> None:
    """Keep `route` as what `robot_id` holds (None: it holds nothing)."""
    if route is None:
        db.execute(f"DELETE FROM {TABLE} WHERE robot_id = ?", (robot_id,))
        return
    db.execute(f"INSERT INTO {TABLE} (robot_id, updated_at, route) VALUES (?, ?, ?) "
               "ON CONFLICT (robot_id) DO UPDATE SET updated_at = excluded.updated_at, "
               "route = excluded.route", (robot_id, now, json.dumps([int(n) for n in route])))


def load(db: sqlite3.Connection) -> dict[str, tuple[int, ...]]:
    """Every robot's holding. A row that does not parse raises ValueError (the store reports
    the file corrupt rather than guess)."""
    out = {}
    for robot_id, raw in db.execute(f"SELECT robot_id, route FROM {TABLE} ORDER BY robot_id"):
        route = json.loads(raw)
        if not isinstance(route, list) or not route or not all(
                isinstance(n, int) and not isinstance(n, bool) for n in route):
            raise ValueError(f"robot {robot_id!r}'s reservation {raw!r} is not a list of nodes")
        out[str(robot_id)] = tuple(route)
    return out
