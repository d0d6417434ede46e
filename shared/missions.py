"""Navigation goals and their bookkeeping (DESIGN §5: controller runs missions, gateway shows them).

A goal asks one robot to reach one node of the topological map. Its life:

    queued ──activate──▶ active ──succeed──▶ succeeded
      │                    │ ├────fail────▶ failed
      │                    │ └───cancel───▶ canceled
      ├──────cancel────────┼─────────────▶ canceled
      └──────fail──────────┘ (e.g. service missing before it started)

At most one goal per robot is active; later goals wait in a FIFO queue per robot. The store never
activates a goal by itself: the controller pulls the next one (`activate` / `wait_for_work`) when
it is free, so a cancel of the active goal does not start the next one behind the controller's
back.

Timestamps (`created_at`, `updated_at`) are unix seconds as floats from the injected `clock`
(default `time.time`). Every change bumps the goal's `revision`, so a subscriber that receives
updates out of order (listeners run outside the store's lock) keeps the highest revision.

No I/O here; the store is thread-safe (one re-entrant lock and a condition over it).
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field, replace
from enum import StrEnum
from typing import Any

logger = logging.getLogger(__name__)


class GoalState(StrEnum):
    QUEUED = "queued"
    ACTIVE = "active"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELED = "canceled"

    @property
    def is_final(self) -> bool:
        return self in FINAL_STATES


FINAL_STATES = frozenset({GoalState.SUCCEEDED, GoalState.FAILED, GoalState.CANCELED})


class GoalErrorCode(StrEnum):
    UNREACHABLE = "unreachable"  # no path in the topological map from where the robot is
    NODE_NOT_REACHED = "node_not_reached"  # local navigation gave up on a node of the path
    SERVICE_MISSING = "service_missing"  # planner / sensor / base / recognition not present
    CANCELED = "canceled"  # canceled on request (set by `cancel`)
    INTERNAL = "internal"  # anything else the controller could not handle


# ---------------------------------------------------------------------------------------------
# errors


class MissionError(Exception):
    """Base of every error the store raises."""


class GoalNotFound(MissionError):
    def __init__(self, goal_id: str) -> None:
        super().__init__(f"unknown goal {goal_id!r}")
        self.goal_id = goal_id


class InvalidTransition(MissionError):
    """The goal's current state does not allow the requested change."""

    def __init__(self, goal_id: str, state: GoalState, action: str) -> None:
        super().__init__(f"cannot {action} goal {goal_id!r}: it is {state.value}")
        self.goal_id = goal_id
        self.state = state
        self.action = action


class GoalFinalError(InvalidTransition):
    """The goal already ended (succeeded, failed or canceled); the gateway maps this to 409."""


class RobotBusy(MissionError):
    """`activate` was called for a robot that already has an active goal."""

    def __init__(self, robot_id: str, goal_id: str) -> None:
        super().__init__(f"robot {robot_id!r} already has active goal {goal_id!r}")
        self.robot_id = robot_id
        self.goal_id = goal_id


# ---------------------------------------------------------------------------------------------
# records


@dataclass(frozen=True)
class Residual:
    """Pose residual at an approached node (paper Table 1), in report units."""

    node: int
    dx_cm: float
    dy_cm: float
    dtheta_deg: float


@dataclass(frozen=True)
class GoalError:
    code: GoalErrorCode
    message: str


@dataclass(frozen=True)
class Goal:
    """One navigation goal and its latest feedback. Immutable: the store replaces it on change."""

    goal_id: str
    robot_id: str
    target_node: int
    state: GoalState
    created_at: float  #: unix time [s]
    updated_at: float  #: unix time [s]
    revision: int = 0  #: bumped on every change
    # feedback, filled by the controller
    path: tuple[int, ...] = ()  #: planned node ids, start to target
    current_node: int | None = None  #: last node reached
    next_node: int | None = None  #: node being approached
    nodes_remaining: int | None = None
    distance_remaining_m: float | None = None
    eta_s: float | None = None
    residuals: tuple[Residual, ...] = ()
    error: GoalError | None = None

    @property
    def is_final(self) -> bool:
        return self.state.is_final

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON/msgpack-ready dict (enums as strings, tuples as lists)."""
        d = asdict(self)
        d["state"] = self.state.value
        d["path"] = list(self.path)
        d["residuals"] = [asdict(r) for r in self.residuals]
        d["error"] = (
            None
            if self.error is None
            else {"code": self.error.code.value, "message": self.error.message}
        )
        return d

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> Goal:
        """Inverse of `to_dict`; raises ValueError/KeyError/TypeError on malformed input."""
        err = d.get("error")
        return Goal(
            goal_id=str(d["goal_id"]),
            robot_id=str(d["robot_id"]),
            target_node=int(d["target_node"]),
            state=GoalState(d["state"]),
            created_at=float(d["created_at"]),
            updated_at=float(d["updated_at"]),
            revision=int(d.get("revision", 0)),
            path=tuple(int(n) for n in d.get("path", ())),
            current_node=_opt(int, d.get("current_node")),
            next_node=_opt(int, d.get("next_node")),
            nodes_remaining=_opt(int, d.get("nodes_remaining")),
            distance_remaining_m=_opt(float, d.get("distance_remaining_m")),
            eta_s=_opt(float, d.get("eta_s")),
            residuals=tuple(
                Residual(
                    int(r["node"]), float(r["dx_cm"]), float(r["dy_cm"]), float(r["dtheta_deg"])
                )
                for r in d.get("residuals", ())
            ),
            error=None
            if err is None
            else GoalError(GoalErrorCode(err["code"]), str(err["message"])),
        )


def _opt(cast: Callable[[Any], Any], value: Any) -> Any:
    return None if value is None else cast(value)


_UNSET: Any = object()
Listener = Callable[[Goal], None]


# ---------------------------------------------------------------------------------------------
# store


@dataclass
class _RobotQueue:
    active: str | None = None
    queued: deque[str] = field(default_factory=deque)


class MissionStore:
    """Thread-safe goal bookkeeping: one active goal per robot, FIFO queue behind it.

    clock: returns unix seconds (injected for tests). id_factory: returns a fresh goal id
    (default: uuid4 hex, 32 chars). Listeners get every changed Goal, called synchronously in the
    thread that made the change, after the store's lock is released; an exception in a listener
    is logged and does not undo the change.
    """

    def __init__(
        self,
        clock: Callable[[], float] = time.time,
        id_factory: Callable[[], str] = lambda: uuid.uuid4().hex,
    ) -> None:
        self._clock = clock
        self._new_id = id_factory
        self._lock = threading.RLock()
        self._changed = threading.Condition(self._lock)
        self._goals: dict[str, Goal] = {}  # insertion order = submission order
        self._robots: dict[str, _RobotQueue] = {}
        self._listeners: list[Listener] = []

    # -- listeners ------------------------------------------------------------------------------

    def subscribe(self, listener: Listener) -> Callable[[], None]:
        """Call `listener(goal)` after every change; returns a function that unsubscribes."""
        with self._lock:
            self._listeners.append(listener)

        def unsubscribe() -> None:
            with self._lock:
                if listener in self._listeners:
                    self._listeners.remove(listener)

        return unsubscribe

    def _notify(self, goals: Iterable[Goal]) -> None:
        with self._lock:
            listeners = list(self._listeners)
        for goal in goals:
            for listener in listeners:
                try:
                    listener(goal)
                except Exception:
                    logger.exception("mission listener failed on goal %s", goal.goal_id)

    # -- internal helpers (call with the lock held) ---------------------------------------------

    def _get(self, goal_id: str) -> Goal:
        try:
            return self._goals[goal_id]
        except KeyError:
            raise GoalNotFound(goal_id) from None

    def _put(self, old: Goal, **changes: Any) -> Goal:
        new = replace(old, updated_at=self._clock(), revision=old.revision + 1, **changes)
        self._goals[new.goal_id] = new
        self._changed.notify_all()
        return new

    def _require(self, goal: Goal, allowed: frozenset[GoalState], action: str) -> None:
        if goal.state in allowed:
            return
        cls = GoalFinalError if goal.state.is_final else InvalidTransition
        raise cls(goal.goal_id, goal.state, action)

    def _queue(self, robot_id: str) -> _RobotQueue:
        return self._robots.setdefault(robot_id, _RobotQueue())

    # -- transitions ----------------------------------------------------------------------------

    def submit(self, robot_id: str, target_node: int) -> Goal:
        """Queue a new goal for `robot_id` (map validity is the caller's business)."""
        if not isinstance(robot_id, str) or not robot_id:
            raise ValueError("robot_id must be a non-empty string")
        if isinstance(target_node, bool) or not isinstance(target_node, int) or target_node < 0:
            raise ValueError(f"target_node must be an int >= 0, got {target_node!r}")
        with self._lock:
            goal_id = self._new_id()
            if goal_id in self._goals:
                raise MissionError(f"id_factory returned a duplicate id {goal_id!r}")
            now = self._clock()
            goal = Goal(goal_id, robot_id, target_node, GoalState.QUEUED, now, now)
            self._goals[goal_id] = goal
            self._queue(robot_id).queued.append(goal_id)
            self._changed.notify_all()
        self._notify([goal])
        return goal

    def activate(self, robot_id: str) -> Goal | None:
        """Make the robot's oldest queued goal active; None when its queue is empty.

        Raises RobotBusy if the robot already has an active goal.
        """
        with self._lock:
            goal = self._activate_locked(robot_id)
        if goal is not None:
            self._notify([goal])
        return goal

    def _activate_locked(self, robot_id: str) -> Goal | None:
        q = self._queue(robot_id)
        if q.active is not None:
            raise RobotBusy(robot_id, q.active)
        if not q.queued:
            return None
        goal_id = q.queued.popleft()
        q.active = goal_id
        return self._put(self._goals[goal_id], state=GoalState.ACTIVE)

    def wait_for_work(self, robot_id: str, timeout: float | None = None) -> Goal | None:
        """Block until the robot has a queued goal and none active, activate it and return it.

        Returns the already active goal at once if there is one (a restarted controller picks up
        where it left), or None after `timeout` seconds without work.
        """
        with self._lock:
            q = self._queue(robot_id)
            ok = self._changed.wait_for(lambda: q.active is not None or bool(q.queued), timeout)
            if not ok:
                return None
            if q.active is not None:
                return self._goals[q.active]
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
        residual: Residual | None = None,
    ) -> Goal:
        """Set the given feedback fields of an active goal (others are left as they are).

        `residual`, when given, is appended to the goal's residual list. Raises GoalFinalError if
        the goal ended meanwhile (e.g. it was canceled: the controller should stop the robot).
        """
        changes: dict[str, Any] = {
            k: v
            for k, v in {
                "current_node": current_node,
                "next_node": next_node,
                "nodes_remaining": nodes_remaining,
                "distance_remaining_m": distance_remaining_m,
                "eta_s": eta_s,
            }.items()
            if v is not _UNSET
        }
        if path is not _UNSET:
            changes["path"] = tuple(int(n) for n in path)
        with self._lock:
            goal = self._get(goal_id)
            self._require(goal, frozenset({GoalState.ACTIVE}), "update feedback of")
            if residual is not None:
                changes["residuals"] = (*goal.residuals, residual)
            goal = self._put(goal, **changes)
        self._notify([goal])
        return goal

    def succeed(self, goal_id: str) -> Goal:
        """Active → succeeded. Frees the robot for its next goal."""
        with self._lock:
            goal = self._get(goal_id)
            self._require(goal, frozenset({GoalState.ACTIVE}), "succeed")
            goal = self._finish(goal, GoalState.SUCCEEDED, None)
        self._notify([goal])
        return goal

    def fail(self, goal_id: str, code: GoalErrorCode | str, message: str) -> Goal:
        """Queued or active → failed with an error; `code` must be a GoalErrorCode value."""
        error = GoalError(GoalErrorCode(code), str(message))
        with self._lock:
            goal = self._get(goal_id)
            self._require(goal, frozenset({GoalState.QUEUED, GoalState.ACTIVE}), "fail")
            goal = self._finish(goal, GoalState.FAILED, error)
        self._notify([goal])
        return goal

    def cancel(self, goal_id: str, reason: str = "canceled by request") -> Goal:
        """Queued or active → canceled. Raises GoalFinalError if the goal already ended.

        Canceling the active goal frees the robot at once; the controller learns of it from a
        listener, from `get(goal_id).is_final`, or from GoalFinalError on its next update.
        """
        with self._lock:
            goal = self._get(goal_id)
            self._require(goal, frozenset({GoalState.QUEUED, GoalState.ACTIVE}), "cancel")
            goal = self._finish(goal, GoalState.CANCELED, GoalError(GoalErrorCode.CANCELED, reason))
        self._notify([goal])
        return goal

    def _finish(self, goal: Goal, state: GoalState, error: GoalError | None) -> Goal:
        q = self._queue(goal.robot_id)
        if q.active == goal.goal_id:
            q.active = None
        else:
            q.queued.remove(goal.goal_id)
        return self._put(goal, state=state, error=error)

    # -- queries --------------------------------------------------------------------------------

    def get(self, goal_id: str) -> Goal:
        """The goal with this id; raises GoalNotFound."""
        with self._lock:
            return self._get(goal_id)

    def find(self, goal_id: str) -> Goal | None:
        """The goal with this id, or None."""
        with self._lock:
            return self._goals.get(goal_id)

    def goals(
        self, state: GoalState | str | None = None, robot_id: str | None = None
    ) -> list[Goal]:
        """All goals in submission order, optionally filtered by state and robot."""
        want = None if state is None else GoalState(state)
        with self._lock:
            return [
                g
                for g in self._goals.values()
                if (want is None or g.state == want)
                and (robot_id is None or g.robot_id == robot_id)
            ]

    def active(self, robot_id: str) -> Goal | None:
        """The robot's active goal, or None."""
        with self._lock:
            q = self._robots.get(robot_id)
            return None if q is None or q.active is None else self._goals[q.active]

    def queue(self, robot_id: str) -> list[Goal]:
        """The robot's queued goals, next first."""
        with self._lock:
            q = self._robots.get(robot_id)
            return [] if q is None else [self._goals[i] for i in q.queued]

    def next_for(self, robot_id: str) -> Goal | None:
        """The goal `activate` would start next (peek; changes nothing)."""
        with self._lock:
            q = self._robots.get(robot_id)
            return None if q is None or not q.queued else self._goals[q.queued[0]]

    def wait_for_change(self, goal_id: str, revision: int, timeout: float | None = None) -> Goal:
        """Block until the goal's revision exceeds `revision` (or timeout); return its latest state."""
        with self._lock:
            self._get(goal_id)
            self._changed.wait_for(lambda: self._goals[goal_id].revision > revision, timeout)
            return self._goals[goal_id]

    def wait_until_final(self, goal_id: str, timeout: float | None = None) -> Goal:
        """Block until the goal ended (or timeout); return its latest state."""
        with self._lock:
            self._get(goal_id)
            self._changed.wait_for(lambda: self._goals[goal_id].is_final, timeout)
            return self._goals[goal_id]
