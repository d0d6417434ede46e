"""The controller's goals on disk (DESIGN §8 "State"): one SQLite file, a transaction per change.

Every change is committed before the method returns and before the listeners hear of it: what
the controller answers or publishes is on disk, and a SIGKILL loses nothing it said. Goals follow
the state machine of :mod:`services.common.goals.model`: at most one active goal per robot, later ones queued
in submission order; the store never activates a goal by itself, the controller pulls the next
one (`activate` / `wait_for_work`). Besides goals it keeps each robot's anchor (where its next
mission starts, `records.RobotAnchor`) and the Idempotency-Keys of submissions (`idempotency`);
the file's layout: `statefile`.

`open_store` refuses a file it cannot read or write (`StateError`, naming the path) and never
resets one silently: with ``reset_corrupt`` a corrupt file is moved aside, named with the time,
and an empty store takes its place. ``GoalStore()`` is the same store in memory (tests, the
gateway's in-process backend).
"""

from __future__ import annotations

import json
import logging
import sqlite3
import threading
import time
import uuid
from collections.abc import Callable, Iterable
from dataclasses import replace
from pathlib import Path
from typing import Any

from services.common.goals import idempotency, robot_states, traffic_holds
from services.common.goals.idempotency import (
    IDEMPOTENCY_TTL_S,
    IdempotencyConflict,
    check_idempotency_key,
)
from services.common.goals.model import (
    FINAL_STATES,
    Goal,
    GoalError,
    GoalErrorCode,
    GoalFinalError,
    GoalNotFound,
    GoalState,
    InvalidTransition,
    MissionError,
    Residual,
    RobotBusy,
)
from services.common.goals.records import GoalPage, Order, RobotAnchor, parse_cursor
from services.common.goals.statefile import (
    STATE_FILE,
    StateCorrupt,
    StateError,
    StateTooNew,
    StateUnwritable,
    check_place,
    classify,
    connect,
    hold_lock,
    move_aside,
    transaction,
)
from shared.bus.schemas import GOAL_PAGE_MAX

log = logging.getLogger(__name__)

# the records and the key's conflict are named here too: the store's callers meet them through it
__all__ = ["IDEMPOTENCY_TTL_S", "KEEP_FINISHED", "STATE_FILE", "GoalPage", "GoalStore",
           "IdempotencyConflict", "Order", "RobotAnchor", "StateCorrupt", "StateError",
           "StateTooNew", "StateUnwritable", "open_store"]

KEEP_FINISHED = 10_000  #: finished goals kept, newest first; older ones are deleted
PAGE_LIMIT_MAX = GOAL_PAGE_MAX

_FINAL = tuple(s.value for s in FINAL_STATES)
_UNSET: Any = object()
_UNENDED = {GoalState.QUEUED, GoalState.ACTIVE, GoalState.PAUSED}
Listener = Callable[[Goal], None]


# --- opening the file -----------------------------------------------------------------------

def open_store(
    path: str | Path, *, reset_corrupt: bool = False, clock: Callable[[], float] = time.time,
    **options: Any,
) -> GoalStore:
    """The store in file ``path`` (created with its directory if missing).

    Raises StateUnwritable (the directory or file cannot be written, or another controller has
    the file open), StateTooNew (a newer release's store: left untouched, even with
    ``reset_corrupt``) or StateCorrupt (not a goal store, or one whose rows do not parse); with
    ``reset_corrupt`` a corrupt file is renamed ``<name>.corrupt-<UTC time>`` and a new, empty
    store is opened instead. ``options``: those of :class:`GoalStore`.
    """
    path = Path(path)
    check_place(path)
    try:
        return GoalStore(path, clock=clock, **options)
    except StateCorrupt as e:
        if not reset_corrupt:
            raise
        aside = move_aside(path, clock)
        log.warning("%s; moved it to %s and starting with an empty goal store", e, aside)
        return GoalStore(path, clock=clock, **options)


# --- the store ------------------------------------------------------------------------------


class GoalStore:
    """Goals, robot anchors and idempotency keys in one SQLite database; thread-safe.

    clock: unix seconds (timestamps, key expiry; injected in tests). id_factory: a fresh goal
    id (default uuid4 hex). keep_finished: finished goals kept. idempotency_ttl_s: key life.
    Listeners get every changed Goal after its commit, in the thread that made the change,
    outside the store's lock; an exception in a listener is logged and does not undo it.
    Use `open_store` for a file (it checks the directory and handles corrupt files).
    """

    def __init__(
        self,
        path: str | Path = ":memory:",
        *,
        clock: Callable[[], float] = time.time,
        id_factory: Callable[[], str] = lambda: uuid.uuid4().hex,
        keep_finished: int = KEEP_FINISHED,
        idempotency_ttl_s: float = IDEMPOTENCY_TTL_S,
    ) -> None:
        if keep_finished < 0 or idempotency_ttl_s <= 0:
            raise ValueError("keep_finished must be >= 0 and idempotency_ttl_s > 0")
        self.path = str(path)
        self._clock, self._new_id = clock, id_factory
        self.keep_finished, self.idempotency_ttl_s = keep_finished, idempotency_ttl_s
        self._lock = threading.RLock()
        self._changed = threading.Condition(self._lock)
        self._listeners: list[Listener] = []
        self._lockfile = None if self.path == ":memory:" else hold_lock(Path(self.path))
        try:
            self._db, created = connect(self.path)
        except StateError:
            self._release()
            raise
        if not created:
            try:
                self._check_rows()
                with self._tx():  # proves the file writable now, not at the first goal
                    idempotency.expire(self._db, self._clock(), self.idempotency_ttl_s)
            except (StateError, sqlite3.Error) as e:
                self.close()
                raise e if isinstance(e, StateError) else classify(Path(self.path), e) from None

    def _release(self) -> None:
        if self._lockfile is not None:
            self._lockfile.close()
            self._lockfile = None

    def _tx(self):
        """One write transaction (call with the lock held)."""
        return transaction(self._db)

    def _check_rows(self) -> None:
        path = Path(self.path)
        for (body,) in self._db.execute("SELECT body FROM goals"):
            try:
                Goal.from_dict(json.loads(body))
            except (ValueError, KeyError, TypeError, AttributeError) as e:
                raise StateCorrupt(path, f"a goal does not parse ({e!r})") from None
        for (body,) in self._db.execute("SELECT body FROM robots"):
            try:
                RobotAnchor.from_dict(json.loads(body))
            except (ValueError, KeyError, TypeError, AttributeError) as e:
                raise StateCorrupt(path, f"a robot anchor does not parse ({e!r})") from None
        try:
            traffic_holds.load(self._db)
        except ValueError as e:
            raise StateCorrupt(path, f"a reservation does not parse ({e})") from None
        try:
            robot_states.load_localisations(self._db)
            robot_states.load_teach_jobs(self._db)
        except ValueError as e:
            raise StateCorrupt(path, f"a kept robot state does not parse ({e})") from None

    def close(self) -> None:
        with self._lock:
            self._db.close()
            self._release()

    # -- listeners --------------------------------------------------------------------------

    def subscribe(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener(goal)`` after every change; returns a function that unsubscribes."""
        with self._lock:
            self._listeners.append(listener)

        def unsubscribe() -> None:
            with self._lock:
                if listener in self._listeners:
                    self._listeners.remove(listener)

        return unsubscribe

    def _notify(self, goals: Iterable[Goal]) -> None:
        """Tell the listeners of committed changes; called with the lock held, so that they
        hear the changes in the order they were committed (two threads that each changed a
        goal and then notified outside the lock could publish revision 5 after revision 6,
        and an event stream would show the older state last). Listeners must be quick and
        must not wait on another thread that needs the store (the controller's only puts a
        Zenoh sample)."""
        listeners = list(self._listeners)
        for goal in goals:
            for listener in listeners:
                try:
                    listener(goal)
                except Exception:
                    log.exception("goal listener failed on goal %s", goal.goal_id)

    # -- rows (call with the lock held) -----------------------------------------------------

    def _find(self, goal_id: str) -> Goal | None:
        row = self._db.execute("SELECT body FROM goals WHERE goal_id = ?", (goal_id,)).fetchone()
        return None if row is None else Goal.from_dict(json.loads(row[0]))

    def _get(self, goal_id: str) -> Goal:
        goal = self._find(goal_id)
        if goal is None:
            raise GoalNotFound(goal_id)
        return goal

    def _select(self, where: str = "", args: tuple = (), tail: str = "ORDER BY seq") -> list[Goal]:
        sql = f"SELECT body FROM goals {'WHERE ' + where if where else ''} {tail}"
        return [Goal.from_dict(json.loads(b)) for (b,) in self._db.execute(sql, args)]

    def _write(self, goal: Goal) -> None:
        self._db.execute(
            "UPDATE goals SET state = ?, updated_at = ?, body = ? WHERE goal_id = ?",
            (goal.state.value, goal.updated_at, json.dumps(goal.to_dict()), goal.goal_id))

    def _put(self, old: Goal, **changes: Any) -> Goal:
        new = replace(old, updated_at=self._clock(), revision=old.revision + 1, **changes)
        self._write(new)
        return new

    @staticmethod
    def _require(goal: Goal, allowed: frozenset[GoalState], action: str) -> None:
        if goal.state in allowed:
            return
        cls = GoalFinalError if goal.state.is_final else InvalidTransition
        raise cls(goal.goal_id, goal.state, action)

    def _active_of(self, robot_id: str) -> Goal | None:
        goals = self._select("robot_id = ? AND state = 'active'", (robot_id,))
        return goals[0] if goals else None

    def _holding(self, robot_id: str) -> Goal | None:
        """The robot's active or paused goal: while there is one, its queue waits."""
        goals = self._select("robot_id = ? AND state IN ('active', 'paused')", (robot_id,))
        return goals[0] if goals else None

    def _next_of(self, robot_id: str) -> Goal | None:
        goals = self._select("robot_id = ? AND state = 'queued'", (robot_id,),
                             "ORDER BY seq LIMIT 1")
        return goals[0] if goals else None

    # -- transitions ------------------------------------------------------------------------

    def submit(self, robot_id: str, target_node: int) -> Goal:
        """Queue a new goal for ``robot_id`` (whether robot and node exist is the caller's
        business)."""
        return self.submit_once(None, robot_id, target_node)[0]

    def submit_once(
        self, idempotency_key: str | None, robot_id: str, target_node: int,
        waypoints: Iterable[int] = (),
    ) -> tuple[Goal, bool]:
        """``(goal, created)``: a new queued goal, or — when ``idempotency_key`` came with the
        same request within ``idempotency_ttl_s`` — the goal that request created, as it is
        now. Raises IdempotencyConflict when the key came with another request.
        ``waypoints``: the nodes to visit in order, the last one ``target_node``."""
        if not isinstance(robot_id, str) or not robot_id:
            raise ValueError("robot_id must be a non-empty string")
        if isinstance(target_node, bool) or not isinstance(target_node, int) or target_node < 0:
            raise ValueError(f"target_node must be an int >= 0, got {target_node!r}")
        if idempotency_key is not None:
            check_idempotency_key(idempotency_key)
        waypoints = tuple(waypoints)
        if waypoints and (waypoints[-1] != target_node or any(
                isinstance(n, bool) or not isinstance(n, int) or n < 0 for n in waypoints)):
            raise ValueError(f"waypoints must be ints >= 0 ending at target_node, got "
                             f"{waypoints!r}")
        request = idempotency.request_of(robot_id, target_node, waypoints)
        with self._lock:
            now = self._clock()
            with self._tx() as db:
                if idempotency_key is not None:
                    earlier = idempotency.replay(db, idempotency_key, request, now,
                                                 self.idempotency_ttl_s, self._find)
                    if earlier is not None:
                        return earlier, False
                goal_id = self._new_id()
                if self._find(goal_id) is not None:
                    raise MissionError(f"id_factory returned a duplicate id {goal_id!r}")
                goal = Goal(goal_id, robot_id, target_node, GoalState.QUEUED, now, now,
                            waypoints=waypoints, waypoint_index=0 if waypoints else None)
                db.execute(
                    "INSERT INTO goals (goal_id, robot_id, state, created_at, updated_at, body)"
                    " VALUES (?, ?, ?, ?, ?, ?)",
                    (goal_id, robot_id, goal.state.value, now, now, json.dumps(goal.to_dict())))
                if idempotency_key is not None:
                    idempotency.remember(db, idempotency_key, request, goal_id, now)
            self._changed.notify_all()
            self._notify([goal])
        return goal, True

    def activate(self, robot_id: str) -> Goal | None:
        """Make the robot's oldest queued goal active; None when it has none queued.

        Raises RobotBusy if the robot already has an active goal.
        """
        with self._lock:
            goal = self._activate_locked(robot_id)
            if goal is not None:
                self._notify([goal])
        return goal

    def _activate_locked(self, robot_id: str) -> Goal | None:
        active = self._holding(robot_id)
        if active is not None:
            raise RobotBusy(robot_id, active.goal_id)
        nxt = self._next_of(robot_id)
        if nxt is None:
            return None
        with self._tx():
            goal = self._put(nxt, state=GoalState.ACTIVE)
        self._changed.notify_all()
        return goal

    def wait_for_work(self, robot_id: str, timeout: float | None = None,
                      held: Callable[[], bool] | None = None) -> Goal | None:
        """Block until the robot has an active goal or a queued one (activated here); return
        it, or None after ``timeout`` seconds without work. An already active goal (one a
        restarted controller left) is returned at once. While ``held()`` the queue is not work
        (the robot relocalises first); it is asked again on every change and at the timeout."""
        with self._lock:
            # a paused goal holds the robot: neither it nor the queue is work until resumed
            ok = self._changed.wait_for(
                lambda: self._active_of(robot_id) is not None or (
                    self._holding(robot_id) is None and self._next_of(robot_id) is not None
                    and not (held is not None and held())),
                timeout)
            if not ok:
                return None
            active = self._active_of(robot_id)
            if active is not None:
                return active
            goal = self._activate_locked(robot_id)
            assert goal is not None
            self._notify([goal])
        return goal

    def update_feedback(
        self,
        goal_id: str,
        *,
        path: Iterable[int] = _UNSET,
        current_node: int | None = _UNSET,
        next_node: int | None = _UNSET,
        nodes_remaining: int | None = _UNSET,
        distance_remaining_m: float | None = _UNSET,
        eta_s: float | None = _UNSET,
        waypoint_index: int | None = _UNSET,
        recoveries: int = _UNSET,
        blocked_edges: Iterable[tuple[int, int]] = _UNSET,
        residual: Residual | None = None,
        anchor: RobotAnchor | None = None,
    ) -> Goal:
        """Set the given feedback fields of an active goal (others stay as they are).

        ``residual`` is appended to the goal's residuals; ``anchor`` becomes the robot's anchor
        in the same transaction. Raises GoalFinalError if the goal ended meanwhile (e.g. it was
        canceled: the controller should stop the robot).
        """
        changes: dict[str, Any] = {
            k: v for k, v in {
                "current_node": current_node, "next_node": next_node,
                "nodes_remaining": nodes_remaining,
                "distance_remaining_m": distance_remaining_m, "eta_s": eta_s,
                "waypoint_index": waypoint_index, "recoveries": recoveries,
            }.items() if v is not _UNSET
        }
        if path is not _UNSET:
            changes["path"] = tuple(int(n) for n in path)
        if blocked_edges is not _UNSET:
            changes["blocked_edges"] = tuple((int(a), int(b)) for a, b in blocked_edges)
        with self._lock:
            goal = self._get(goal_id)
            self._require(goal, frozenset({GoalState.ACTIVE}), "update feedback of")
            if residual is not None:
                changes["residuals"] = (*goal.residuals, residual)
            with self._tx():
                goal = self._put(goal, **changes)
                if anchor is not None:
                    self._set_anchor(goal.robot_id, anchor)
            self._changed.notify_all()
            self._notify([goal])
        return goal

    def succeed(self, goal_id: str) -> Goal:
        """Active -> succeeded. Frees the robot for its next goal."""
        return self._finish(goal_id, {GoalState.ACTIVE}, "succeed", GoalState.SUCCEEDED, None)

    def fail(self, goal_id: str, code: GoalErrorCode | str, message: str) -> Goal:
        """Queued, active or paused -> failed with an error; ``code``: a GoalErrorCode value."""
        error = GoalError(GoalErrorCode(code), str(message))
        return self._finish(goal_id, _UNENDED, "fail", GoalState.FAILED, error)

    def cancel(self, goal_id: str, reason: str = "canceled by request") -> Goal:
        """Queued, active or paused -> canceled. Raises GoalFinalError if the goal already ended.

        Canceling the active goal frees the robot at once; the controller learns of it from a
        listener, from ``get(goal_id).is_final`` or from GoalFinalError on its next update.
        """
        return self._finish(goal_id, _UNENDED, "cancel", GoalState.CANCELED, GoalError(GoalErrorCode.CANCELED, reason))

    def pause(self, goal_id: str) -> Goal:
        """Active -> paused: the mission stops (its next check sees it) and the robot's queue
        waits. GoalFinalError if the goal ended, InvalidTransition if it is not active."""
        return self._move(goal_id, {GoalState.ACTIVE}, "pause", GoalState.PAUSED)

    def resume(self, goal_id: str) -> Goal:
        """Paused -> active: the controller's loop picks it up and goes on from the robot's
        anchor. GoalFinalError if the goal ended, InvalidTransition if it is not paused."""
        return self._move(goal_id, {GoalState.PAUSED}, "resume", GoalState.ACTIVE)

    def _move(self, goal_id: str, allowed: set[GoalState], action: str, state: GoalState,
              error: GoalError | None = None, prune: bool = False) -> Goal:
        with self._lock:
            goal = self._get(goal_id)
            self._require(goal, frozenset(allowed), action)
            with self._tx():
                goal = self._put(goal, state=state, error=error)
                if prune:
                    self._prune()
            self._changed.notify_all()
            self._notify([goal])
        return goal

    def _finish(self, goal_id: str, allowed: set[GoalState], action: str, state: GoalState,
                error: GoalError | None) -> Goal:
        return self._move(goal_id, allowed, action, state, error, prune=True)

    def _prune(self) -> None:
        """Delete the finished goals beyond the newest ``keep_finished``."""
        marks = ",".join("?" * len(_FINAL))
        old = [r[0] for r in self._db.execute(
            f"SELECT goal_id FROM goals WHERE state IN ({marks}) ORDER BY seq DESC "
            "LIMIT -1 OFFSET ?", (*_FINAL, self.keep_finished))]
        if old:
            # their idempotency keys stay until they expire: a retry then gets a conflict,
            # never a second goal
            self._db.executemany("DELETE FROM goals WHERE goal_id = ?", [(g,) for g in old])

    # -- robots -----------------------------------------------------------------------------

    def _set_anchor(self, robot_id: str, anchor: RobotAnchor) -> None:
        self._db.execute(
            "INSERT INTO robots (robot_id, updated_at, body) VALUES (?, ?, ?) ON CONFLICT "
            "(robot_id) DO UPDATE SET updated_at = excluded.updated_at, body = excluded.body",
            (robot_id, self._clock(), json.dumps(anchor.to_dict())))

    def set_anchor(self, robot_id: str, anchor: RobotAnchor) -> None:
        """Record where the robot's next mission starts (committed on return)."""
        with self._lock, self._tx():
            self._set_anchor(robot_id, anchor)

    def anchor(self, robot_id: str) -> RobotAnchor | None:
        with self._lock:
            row = self._db.execute("SELECT body FROM robots WHERE robot_id = ?",
                                   (robot_id,)).fetchone()
        return None if row is None else RobotAnchor.from_dict(json.loads(row[0]))

    def set_traffic_hold(self, robot_id: str, route: tuple[int, ...] | None) -> None:
        """Keep what the robot holds of the map (None: nothing); committed on return."""
        with self._lock, self._tx():
            traffic_holds.save(self._db, robot_id, route, self._clock())

    def traffic_holds(self) -> dict[str, tuple[int, ...]]:
        """What every robot held when last kept (robot id -> route, its node first)."""
        with self._lock:
            return traffic_holds.load(self._db)

    def set_localisation(self, body: dict[str, Any]) -> None:
        """Keep a robot's relocalisation state (`body["robot_id"]`'s); committed on return."""
        with self._lock, self._tx():
            robot_states.save_localisation(self._db, body, self._clock())

    def localisations(self) -> list[dict[str, Any]]:
        """Every robot's kept relocalisation state, by robot id."""
        with self._lock:
            return robot_states.load_localisations(self._db)

    def set_teach_job(self, body: dict[str, Any]) -> None:
        """Keep a teach job (`body["job_id"]`'s) as it is now; committed on return."""
        with self._lock, self._tx():
            robot_states.save_teach_job(self._db, body, self._clock())

    def drop_teach_job(self, job_id: str) -> None:
        with self._lock, self._tx():
            robot_states.delete_teach_job(self._db, job_id)

    def teach_jobs(self) -> list[dict[str, Any]]:
        """Every kept teach job, oldest first."""
        with self._lock:
            return robot_states.load_teach_jobs(self._db)

    def robots_with_work(self) -> list[str]:
        """Robots with an active, paused or queued goal, in the order of their oldest such goal."""
        with self._lock:
            rows = self._db.execute(
                "SELECT robot_id, MIN(seq) AS first FROM goals WHERE state IN "
                "('active', 'paused', 'queued') GROUP BY robot_id ORDER BY first").fetchall()
        return [r[0] for r in rows]

    # -- queries ----------------------------------------------------------------------------

    def get(self, goal_id: str) -> Goal:
        """The goal with this id; raises GoalNotFound."""
        with self._lock:
            return self._get(goal_id)

    def find(self, goal_id: str) -> Goal | None:
        """The goal with this id, or None."""
        with self._lock:
            return self._find(goal_id)

    @staticmethod
    def _filters(state: GoalState | str | None, robot_id: str | None) -> tuple[str, tuple]:
        parts, args = [], []
        if state is not None:
            parts.append("state = ?")
            args.append(GoalState(state).value)
        if robot_id is not None:
            parts.append("robot_id = ?")
            args.append(robot_id)
        return " AND ".join(parts), tuple(args)

    def goals(
        self, state: GoalState | str | None = None, robot_id: str | None = None
    ) -> list[Goal]:
        """Every kept goal in submission order, optionally filtered by state and robot."""
        where, args = self._filters(state, robot_id)
        with self._lock:
            return self._select(where, args)

    def page(
        self, state: GoalState | str | None = None, robot_id: str | None = None, *,
        limit: int = 100, cursor: str | None = None, order: Order | str = Order.NEWEST,
    ) -> GoalPage:
        """Up to ``limit`` (1..PAGE_LIMIT_MAX) goals matching the filters, newest or oldest
        first, after ``cursor`` (a previous page's ``next_cursor``). ValueError on bad bounds."""
        order = Order(order)
        if isinstance(limit, bool) or not isinstance(limit, int) or not 1 <= limit <= \
                PAGE_LIMIT_MAX:
            raise ValueError(f"limit must be an int in 1..{PAGE_LIMIT_MAX}, got {limit!r}")
        where, args = self._filters(state, robot_id)
        page_where, page_args = where, args
        if cursor is not None:
            after = parse_cursor(cursor)
            cond = "seq < ?" if order is Order.NEWEST else "seq > ?"
            page_where = f"{where} AND {cond}" if where else cond
            page_args = (*args, after)
        direction = "DESC" if order is Order.NEWEST else "ASC"
        sql = (f"SELECT seq, body FROM goals {'WHERE ' + page_where if page_where else ''} "
               f"ORDER BY seq {direction} LIMIT ?")
        with self._lock:
            rows = self._db.execute(sql, (*page_args, limit + 1)).fetchall()
            total = self._db.execute(
                f"SELECT COUNT(*) FROM goals {'WHERE ' + where if where else ''}",
                args).fetchone()[0]
        more = len(rows) > limit
        rows = rows[:limit]
        return GoalPage(tuple(Goal.from_dict(json.loads(b)) for _, b in rows), int(total),
                        str(rows[-1][0]) if more else None)

    def active(self, robot_id: str) -> Goal | None:
        """The robot's active goal, or None."""
        with self._lock:
            return self._active_of(robot_id)

    def queue(self, robot_id: str) -> list[Goal]:
        """The robot's queued goals, next first."""
        with self._lock:
            return self._select("robot_id = ? AND state = 'queued'", (robot_id,))

    def next_for(self, robot_id: str) -> Goal | None:
        """The goal `activate` would start next (peek; changes nothing)."""
        with self._lock:
            return self._next_of(robot_id)

    def wait_for_change(self, goal_id: str, revision: int, timeout: float | None = None) -> Goal:
        """Block until the goal's revision exceeds ``revision`` (or timeout); its latest state."""
        with self._lock:
            self._get(goal_id)
            self._changed.wait_for(lambda: self._get(goal_id).revision > revision, timeout)
            return self._get(goal_id)

    def wait_until_final(self, goal_id: str, timeout: float | None = None) -> Goal:
        """Block until the goal ended (or timeout); return its latest state."""
        with self._lock:
            self._get(goal_id)
            self._changed.wait_for(lambda: self._get(goal_id).is_final, timeout)
            return self._get(goal_id)

