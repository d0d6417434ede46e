"""Navigation goals and their bookkeeping (DESIGN §5: controller runs missions, gateway shows them).

A goal asks one robot to reach one node of the topological map. Its life:

    queued ──activate──▶ active ──succeed──▶ succeeded
      │                 pause│▲resume
      │                      ▼│
      │                    paused (the robot stands; fail / cancel as from active)
      │                    │ ├────fail────▶ failed
      │                    │ └───cancel───▶ canceled
      ├──────cancel────────┼─────────────▶ canceled
      └──────fail──────────┘ (e.g. service missing before it started)

At most one goal per robot is active or paused (a paused goal holds its robot: the robot's
other goals wait until it is resumed and ends); later goals wait in a FIFO queue per robot. The store
(`services.common.goals.store.GoalStore`, which keeps goals on disk) never activates a goal by
itself: the controller pulls the next one when it is free, so a cancel of the active goal does
not start the next one behind the controller's back.

Timestamps (`created_at`, `updated_at`) are unix seconds as floats. Every change bumps the goal's
`revision`, so a subscriber that receives updates out of order keeps the highest revision.

No I/O here: the records, states and errors only.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from enum import StrEnum
from typing import Any


class GoalState(StrEnum):
    QUEUED = "queued"
    ACTIVE = "active"
    PAUSED = "paused"  #: stopped on request; `resume` makes it active again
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
    CONTROLLER_RESTARTED = "controller_restarted"  # active across a restart, and not resumable
    LOST = "lost"  # relocalisation could not say where the robot is (issue 10)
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
    #: the nodes to visit in order, the last one ``target_node``; () for a goal to one node
    waypoints: tuple[int, ...] = ()
    #: the waypoint being driven to (len(waypoints) once all are reached); None: no waypoints
    waypoint_index: int | None = None
    # feedback, filled by the controller
    path: tuple[int, ...] = ()  #: planned node ids, start to target
    current_node: int | None = None  #: last node reached
    next_node: int | None = None  #: node being approached
    nodes_remaining: int | None = None
    distance_remaining_m: float | None = None
    eta_s: float | None = None
    residuals: tuple[Residual, ...] = ()
    #: times the mission backed off and relocalised after a node it did not reach
    recoveries: int = 0
    #: edges given up on for this goal (sorted pairs), re-planned around
    blocked_edges: tuple[tuple[int, int], ...] = ()
    error: GoalError | None = None

    @property
    def is_final(self) -> bool:
        return self.state.is_final

    @property
    def route(self) -> tuple[int, ...]:
        """The nodes the goal visits in order: its waypoints, or its target alone."""
        return self.waypoints or (self.target_node,)

    @property
    def next_waypoint(self) -> int | None:
        i = self.waypoint_index
        return self.waypoints[i] if i is not None and i < len(self.waypoints) else None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON/msgpack-ready dict (enums as strings, tuples as lists)."""
        d = asdict(self)
        d["state"] = self.state.value
        d["path"] = list(self.path)
        d["waypoints"] = list(self.waypoints)
        d["residuals"] = [asdict(r) for r in self.residuals]
        d["blocked_edges"] = [list(e) for e in self.blocked_edges]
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
            waypoints=tuple(int(n) for n in d.get("waypoints", ())),
            waypoint_index=_opt(int, d.get("waypoint_index")),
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
            recoveries=int(d.get("recoveries", 0)),
            blocked_edges=tuple((int(a), int(b)) for a, b in d.get("blocked_edges", ())),
            error=None
            if err is None
            else GoalError(GoalErrorCode(err["code"]), str(err["message"])),
        )


def _opt(cast: Callable[[Any], Any], value: Any) -> Any:
    return None if value is None else cast(value)
