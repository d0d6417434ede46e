"""What the gateway needs from the rest of the system.

The routes only see `GatewayBackend`. The bus-backed implementation
(`services.gateway.zenoh_backend`: Zenoh queries to the planner and controller) serves it;
the tests serve it in process (`tests.support.in_process_backend`).

The operator console (events, metrics, floor plan) adds three calls: ``watch_goals`` (a
listener called with every new revision of any goal), ``floorplan`` and ``telemetry`` (the
services' latest MetricsReports and the live worker count).

Errors a backend raises: `NotFound` (unknown robot, node or goal → 404), `Conflict` (goal already
final, or an idempotency key reused for another request → 409), `BackendUnavailable` (a service
did not answer in time → 503). Lookups that simply find nothing (`robot`, `goal`) return None
instead.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from services.common.goals.model import Goal, GoalState
from services.common.goals.store import GoalPage
from shared.bus.map_schemas import StoredMap, StoredMapList, TeachRequest, TeachStatus
from shared.bus.schemas import ErrorCode, MetricsReport, StereoView, TrafficState
from shared.method.geometry import Pose2D

#: services the system view (`/api/v1/system`) waits for (one instance each unless told
#: more); "recognition" counts the live recognition workers.
REQUIRED_SERVICES: tuple[str, ...] = ("planner", "controller", "sensor", "base", "recognition")
#: services only some systems run, waited for when STEREONAV_EXPECTED_SERVICES names them:
#: the front ends of sensor mode images (issue #24)
OPTIONAL_SERVICES: tuple[str, ...] = ("frontend",)


class BackendError(Exception):
    """Base of the errors a backend may raise; ``code``: the bus's ErrorCode behind it (the
    problem details' ``code``)."""

    code: str = ErrorCode.INTERNAL

    def __init__(self, message: str = "", code: str | None = None) -> None:
        super().__init__(message)
        if code is not None:
            self.code = code


class BackendUnavailable(BackendError):
    """A service behind the gateway is unreachable or timed out."""

    code = ErrorCode.UNAVAILABLE


class NotFound(BackendError):
    """An unknown robot, node or goal was named."""

    code = ErrorCode.NOT_FOUND


class Conflict(BackendError):
    """The request is valid but the resource's state forbids it (e.g. cancel a final goal)."""

    code = ErrorCode.CONFLICT


class BadRequest(BackendError):
    """A service refused the request as unusable (e.g. activate a stored map that does not
    parse)."""

    code = ErrorCode.BAD_REQUEST


@dataclass(frozen=True)
class LocalisationInfo:
    """A robot's latest relocalisation: state "localizing" | "localized" | "lost"."""

    state: str
    node: int | None = None
    view: int | None = None
    confidence: float = 0.0
    error: str | None = None
    updated_at_s: float = 0.0


@dataclass(frozen=True)
class RobotInfo:
    robot_id: str
    state: str  #: "idle" | "navigating" | "offline" | "localizing" | "lost"
    current_node: int | None
    pose: Pose2D | None  #: None when the robot's pose is not known (offline)
    localisation: LocalisationInfo | None = None


def robot_state(alive: bool, navigating: bool, localisation: LocalisationInfo | None) -> str:
    """A robot's state from its base's presence, its goals and its relocalisation: a goal
    being driven wins, then a relocalisation running or lost."""
    if not alive:
        return "offline"
    if navigating:
        return "navigating"
    if localisation is not None and localisation.state in ("localizing", "lost"):
        return localisation.state
    return "idle"


@dataclass(frozen=True)
class MapNode:
    id: int
    x_m: float
    y_m: float


@dataclass(frozen=True)
class MapInfo:
    """The topological map as the gateway shows it: node positions and undirected edges."""

    nodes: tuple[MapNode, ...]
    edges: tuple[tuple[int, int], ...]

    def __post_init__(self) -> None:
        ids = [n.id for n in self.nodes]
        if len(set(ids)) != len(ids):
            raise ValueError("duplicate node ids in map")
        known = set(ids)
        bad = [e for e in self.edges if e[0] not in known or e[1] not in known]
        if bad:
            raise ValueError(f"edges name unknown nodes: {bad[:5]}")

    @staticmethod
    def build(
        nodes: Iterable[tuple[int, float, float] | MapNode], edges: Iterable[tuple[int, int]]
    ) -> MapInfo:
        """From `(id, x_m, y_m)` triples (or MapNodes) and `(a, b)` pairs."""
        ns = tuple(
            n if isinstance(n, MapNode) else MapNode(int(n[0]), float(n[1]), float(n[2]))
            for n in nodes
        )
        return MapInfo(ns, tuple((int(a), int(b)) for a, b in edges))


@dataclass(frozen=True, eq=False)
class FloorPlanInfo:
    """The map's world from above (shared.sim.floorplan): (K, 2, 2) segments in metres."""

    world_seed: int
    bounds_m: tuple[float, ...]
    walls_m: np.ndarray
    furniture_m: np.ndarray


@dataclass(frozen=True)
class Telemetry:
    """What the services report on the bus, for /metrics."""

    reports: tuple[MetricsReport, ...] = ()  #: the latest of each (service, instance)
    recognition_workers: int = 0  #: live worker tokens
    received_messages: int = 0  #: by the gateway itself (odometry, status, reports)
    rejected_messages: int = 0


@dataclass(frozen=True, eq=False)  # arrays
class CameraPicture:
    """What the console's camera shows: the front end's view and, when at hand, the reference
    model placed over it at the step's alignment ((K, 4) px)."""

    view: StereoView
    model_lines_px: np.ndarray | None = None
    model_label: str = ""


#: called with each new revision of a goal, from whatever thread the backend learns it on
GoalListener = Callable[[Goal], None]


class GatewayBackend(Protocol):
    def robots(self) -> list[RobotInfo]: ...

    def robot(self, robot_id: str) -> RobotInfo | None: ...

    def map(self) -> MapInfo: ...

    def submit_goal(self, robot_id: str, target_node: int | None,
                    idempotency_key: str | None = None, waypoints: tuple[int, ...] = ()) -> Goal:
        """With ``waypoints`` (then ``target_node`` is None) the goal visits them in order.
        Queue a goal, or return the one ``idempotency_key`` created for the same request;
        raises NotFound for an unknown robot or node, Conflict for a key reused otherwise."""
        ...

    def goals(self, state: GoalState | None = None, robot_id: str | None = None, *,
              limit: int = 100, cursor: str | None = None, order: str = "newest") -> GoalPage:
        """One page of the goals matching the filters (see `GoalStore.page`)."""
        ...

    def goal(self, goal_id: str) -> Goal | None: ...

    def cancel_goal(self, goal_id: str) -> Goal:
        """Cancel a queued, active or paused goal; NotFound if unknown, Conflict if already
        final."""
        ...

    def localize(self, robot_id: str) -> RobotInfo:
        """Relocalise the robot (it turns on the spot and approaches the node it names);
        NotFound for an unknown robot, Conflict while it drives a goal."""
        ...

    def pause_goal(self, goal_id: str) -> Goal:
        """Stop an active goal's robot, the goal paused; NotFound if unknown, Conflict if it
        is not active (queued, paused or final)."""
        ...

    def resume_goal(self, goal_id: str) -> Goal:
        """Make a paused goal active again; NotFound if unknown, Conflict if not paused."""
        ...

    def readiness(self) -> dict[str, int]:
        """Live instances of each service in REQUIRED_SERVICES (extra keys are shown, not
        required)."""
        ...

    def gone_instances(self) -> dict[str, list[str]]:
        """Instance ids of each service seen live while the gateway listened and gone since
        (not back): what the system view names as dead."""
        ...

    def watch_goals(self, listener: GoalListener) -> Callable[[], None]:
        """Call ``listener`` on every change of any goal; returns the unsubscribe call."""
        ...

    def floorplan(self) -> FloorPlanInfo:
        """The floor plan of the map's world; NotFound if the map has none."""
        ...

    def telemetry(self) -> Telemetry: ...

    def camera_view(self, robot_id: str) -> CameraPicture:
        """The robot's latest left image with its segments (sensor mode images, issue #24)
        and, when its last control step recognised that very scene, the matched model's
        lines; NotFound when no front end has one."""
        ...

    def traffic(self) -> TrafficState:
        """The fleet's reservations (issue #26); BackendUnavailable when the controller does
        not answer."""
        ...

    # stored maps (the messages of shared.bus.map_schemas)
    def teach_map(self, request: TeachRequest) -> TeachStatus:
        """Start teaching a map; NotFound (robot), Conflict (it has goals or teaches)."""
        ...

    def teach_job(self, job_id: str) -> TeachStatus:
        """A teach job's progress; NotFound if unknown."""
        ...

    def cancel_teach(self, job_id: str) -> TeachStatus:
        """Cancel a running teach job; NotFound if unknown, Conflict if it ended."""
        ...

    def stored_maps(self) -> StoredMapList: ...

    def activate_map(self, name: str) -> StoredMap:
        """Serve stored map ``name``; NotFound, Conflict (goals or a teach job running),
        BadRequest (the file does not parse, or is of another world)."""
        ...
