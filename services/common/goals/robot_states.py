"""The robots' relocalisation states and the teach jobs on disk (issue #26 item 6), kept with
the goals so that a restarted controller still shows them.

Two tables, each row a JSON body as the controller gives it (its field names): `localisations`
(per robot: state, node, view, confidence, error, updated_at_s) and `teach_jobs` (per job:
robot, map name, world, state, progress, times, error). They are the store's schema version 4
(`SCHEMA_STEP`, a rung of `statefile.MIGRATIONS`). A body that does not parse, or lacks a field
the controller needs, raises ValueError naming the row: the store reports the file corrupt
rather than guess. The functions run inside the store's transaction, with its lock held.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Mapping
from typing import Any

LOCALISATIONS = "localisations"
TEACH_JOBS = "teach_jobs"
SCHEMA_STEP = (
    f"""CREATE TABLE IF NOT EXISTS {LOCALISATIONS} (
        robot_id TEXT PRIMARY KEY,
        updated_at REAL NOT NULL,
        body TEXT NOT NULL)""",
    f"""CREATE TABLE IF NOT EXISTS {TEACH_JOBS} (
        job_id TEXT PRIMARY KEY,
        robot_id TEXT NOT NULL,
        updated_at REAL NOT NULL,
        body TEXT NOT NULL)""",
)

#: the fields (and their JSON types) a kept row must have
_LOCALISATION_FIELDS: dict[str, type] = {"robot_id": str, "state": str}
_TEACH_FIELDS: dict[str, type] = {"job_id": str, "robot_id": str, "name": str, "world_seed": int, "state": str,
                 "nodes_done": int, "nodes_total": int}


def _parsed(raw: str, fields: Mapping[str, type], what: str) -> dict[str, Any]:
    try:
        body = json.loads(raw)
    except ValueError:
        raise ValueError(f"{what} {raw[:80]!r} is not JSON") from None
    if not isinstance(body, dict):
        raise ValueError(f"{what} {raw[:80]!r} is not an object")
    for name, kind in fields.items():
        if not isinstance(body.get(name), kind) or isinstance(body.get(name), bool):
            raise ValueError(f"{what} {raw[:80]!r} lacks its {name}")
    return body


def save_localisation(db: sqlite3.Connection, body: dict[str, Any], now: float) -> None:
    db.execute(f"INSERT INTO {LOCALISATIONS} (robot_id, updated_at, body) VALUES (?, ?, ?) "
               "ON CONFLICT (robot_id) DO UPDATE SET updated_at = excluded.updated_at, "
               "body = excluded.body", (body["robot_id"], now, json.dumps(body)))


def load_localisations(db: sqlite3.Connection) -> list[dict[str, Any]]:
    return [_parsed(raw, _LOCALISATION_FIELDS, f"robot {robot!r}'s relocalisation")
            for robot, raw in db.execute(
                f"SELECT robot_id, body FROM {LOCALISATIONS} ORDER BY robot_id")]


def save_teach_job(db: sqlite3.Connection, body: dict[str, Any], now: float) -> None:
    db.execute(f"INSERT INTO {TEACH_JOBS} (job_id, robot_id, updated_at, body) "
               "VALUES (?, ?, ?, ?) ON CONFLICT (job_id) DO UPDATE SET "
               "updated_at = excluded.updated_at, body = excluded.body",
               (body["job_id"], body["robot_id"], now, json.dumps(body)))


def delete_teach_job(db: sqlite3.Connection, job_id: str) -> None:
    db.execute(f"DELETE FROM {TEACH_JOBS} WHERE job_id = ?", (job_id,))


def load_teach_jobs(db: sqlite3.Connection) -> list[dict[str, Any]]:
    """Oldest first."""
    return [_parsed(raw, _TEACH_FIELDS, f"teach job {job!r}") for job, raw in db.execute(
        f"SELECT job_id, body FROM {TEACH_JOBS} ORDER BY updated_at, job_id")]
