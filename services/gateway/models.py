"""Request and response schemas of the REST API, one family per resource."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StringConstraints,
    model_validator,
)
from pydantic.json_schema import SkipJsonSchema

from services.common.goals.model import Goal, GoalErrorCode, GoalState
from shared.bus.map_schemas import TEACH_PATH_MAX
from shared.bus.schemas import GOAL_PAGE_MAX, WAYPOINTS_MAX

#: robot and goal ids: letters, digits, '_', '-', '.'; 1-64 characters.
ID_PATTERN = r"^[A-Za-z0-9_.\-]{1,64}$"
ID_MAX_LEN = 64
#: node ids are non-negative 32-bit ints.
NODE_ID_MAX = 2**31 - 1
#: goal listings: at most this many goals a page; a page's cursor is decimal digits.
PAGE_LIMIT_MAX = GOAL_PAGE_MAX
CURSOR_PATTERN = r"^[0-9]{1,18}$"
#: an Idempotency-Key header: 1-255 printable ASCII characters.
IDEMPOTENCY_KEY_PATTERN = r"^[\x20-\x7E]{1,255}$"

#: a stored map's name: an id that does not start with '.' (it names a file)
MAP_NAME_PATTERN = r"^[A-Za-z0-9_\-][A-Za-z0-9_.\-]{0,63}$"
MapName = Annotated[
    str, StringConstraints(strict=True, min_length=1, max_length=ID_MAX_LEN,
                           pattern=MAP_NAME_PATTERN)]

SafeId = Annotated[
    str, StringConstraints(strict=True, min_length=1, max_length=ID_MAX_LEN, pattern=ID_PATTERN)
]


def _integral_float_to_int(value: object) -> object:
    # JSON Schema's "integer" includes 3.0 (a number whose fraction is zero): accept it as the
    # schema says, while strict mode still refuses 1.5, "1" and true
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


NodeId = Annotated[int, Field(strict=True, ge=0, le=NODE_ID_MAX),
                   BeforeValidator(_integral_float_to_int)]


Waypoints = Annotated[list[NodeId], Field(min_length=1, max_length=WAYPOINTS_MAX)]


class _Public(BaseModel):
    model_config = ConfigDict(from_attributes=True)


# -- goals ---------------------------------------------------------------------------------------


class GoalCreate(BaseModel):
    """Send `robot_id` to map node `target_node`, or through the nodes `waypoints` in order
    (exactly one of the two)."""

    # the schema says "exactly one" too (oneOf of the two required keys; no nulls), so that a
    # client generated from it, or schemathesis, never builds a body the validator refuses
    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "oneOf": [{"required": ["target_node"]}, {"required": ["waypoints"]}]})

    robot_id: SafeId
    target_node: NodeId | SkipJsonSchema[None] = None
    waypoints: Waypoints | SkipJsonSchema[None] = Field(
        None,
        description="nodes visited in order; the goal succeeds at the last one")

    @model_validator(mode="after")
    def _one_destination(self) -> GoalCreate:
        if (self.target_node is None) == (self.waypoints is None):
            raise ValueError("give exactly one of target_node and waypoints")
        return self


class EdgePublic(BaseModel):
    a: int
    b: int


class ResidualPublic(_Public):
    node: int
    dx_cm: float
    dy_cm: float
    dtheta_deg: float


class GoalErrorPublic(_Public):
    code: GoalErrorCode
    message: str


class GoalPublic(_Public):
    goal_id: str
    robot_id: str
    target_node: int
    state: GoalState
    waypoints: list[int] = Field(description="nodes visited in order ([]: target_node alone)")
    waypoint_index: int | None = Field(
        description="index of the waypoint being driven to (len(waypoints) once all are "
                    "reached); null without waypoints")
    next_waypoint: int | None = Field(description="the waypoint being driven to")
    path: list[int] = Field(description="planned node ids, start to target")
    current_node: int | None = Field(description="last node reached")
    next_node: int | None = Field(description="node being approached")
    nodes_remaining: int | None
    distance_remaining_m: float | None
    eta_s: float | None
    residuals: list[ResidualPublic] = Field(description="pose residual at each approached node")
    recoveries: int = Field(0, description="times the robot backed off and relocalised after "
                                           "a node it did not reach")
    blocked_edges: list[EdgePublic] = Field(
        default_factory=list,
        description="edges the robot gave up on (tried twice) and re-planned around")
    error: GoalErrorPublic | None
    created_at: float = Field(description="unix time [s]")
    updated_at: float = Field(description="unix time [s]")
    revision: int = Field(description="bumped on every change")

    @classmethod
    def of(cls, goal: Goal) -> GoalPublic:
        return cls.model_validate({**goal.to_dict(), "next_waypoint": goal.next_waypoint,
                                   "blocked_edges": [{"a": a, "b": b}
                                                     for a, b in goal.blocked_edges]})


class GoalsPublic(BaseModel):
    """One page of a goal listing."""

    data: list[GoalPublic]
    count: int = Field(description="goals matching the filters, on every page")
    next_cursor: str | None = Field(
        default=None, description="pass as `cursor` for the next page; null on the last")


# -- robots --------------------------------------------------------------------------------------


class PosePublic(_Public):
    x_m: float
    y_m: float
    theta_rad: float


class LocalisationPublic(_Public):
    """The robot's latest relocalisation (issue 10): `localizing`, then `localized` on `node`
    (approached on model `view`) with `confidence` in [0, 1], or `lost` with the `error`."""

    state: Literal["localizing", "localized", "lost"]
    node: int | None = None
    view: int | None = None
    confidence: float = 0.0
    error: str | None = None


class RobotPublic(_Public):
    robot_id: str
    state: Literal["idle", "navigating", "offline", "localizing", "lost"]
    current_node: int | None
    pose: PosePublic | None
    localisation: LocalisationPublic | None = Field(
        default=None, description="the latest relocalisation; null if there was none")


class RobotsPublic(BaseModel):
    data: list[RobotPublic]
    count: int


# -- map -----------------------------------------------------------------------------------------


class NodePublic(_Public):
    id: int
    x_m: float
    y_m: float


class MapPublic(BaseModel):
    nodes: list[NodePublic]
    edges: list[EdgePublic]


class FloorPlanPublic(BaseModel):
    world_seed: int
    bounds_m: list[float] = Field(description="extent along x and y [m]")
    walls: list[list[float]] = Field(description="segments [x1, y1, x2, y2] in metres: where "
                                                 "the walls meet the floor")
    furniture: list[list[float]] = Field(description="segments [x1, y1, x2, y2] in metres: "
                                                     "furniture outlines from above")


def segments_public(seg_m) -> list[list[float]]:
    """(K, 2, 2) segments as [x1, y1, x2, y2] rows, to the millimetre."""
    return [[round(float(v), 3) for v in row] for row in seg_m.reshape(-1, 4)]


# -- stored maps and teaching -------------------------------------------------------------------


#: a point [x, y] of a teach path [m]
PathPoint = Annotated[list[Annotated[float, Field(strict=True, ge=-1e4, le=1e4)]],
                      Field(min_length=2, max_length=2)]
TeachPath = Annotated[list[PathPoint], Field(min_length=2, max_length=TEACH_PATH_MAX)]


class TeachCreate(BaseModel):
    """Teach map `name` with robot `robot_id`: it drives the predefined `path` and learns the 12
    stereo models at each of `n_nodes` nodes."""

    model_config = ConfigDict(extra="forbid")

    robot_id: SafeId
    name: MapName
    world_seed: Annotated[int, Field(strict=True, ge=0, le=2**31 - 1),
                          BeforeValidator(_integral_float_to_int)] | SkipJsonSchema[None] = Field(
        None, description="the world the robot is in (default: the system's)")
    n_nodes: Annotated[int, Field(strict=True, ge=2, le=1000),
                       BeforeValidator(_integral_float_to_int)] | SkipJsonSchema[None] = Field(
        None, description="nodes along the path (default 72)")
    path: TeachPath = Field(
        description="the predefined path as [x, y] points in metres, for the robot to drive "
                    "(`stereonav map path` prints a simulated world's exploration path)")

    @model_validator(mode="before")
    @classmethod
    def _no_nulls(cls, data: object) -> object:
        # the schema has no nulls (an optional field is left out), so a null is refused too
        if isinstance(data, dict):
            nulls = [k for k in ("world_seed", "n_nodes", "path") if k in data and data[k] is None]
            if nulls:
                raise ValueError(f"leave out {', '.join(nulls)} rather than send null")
        return data


class TeachPublic(BaseModel):
    job_id: str
    robot_id: str
    name: str = Field(description="the name the map is stored under")
    world_seed: int
    state: Literal["running", "succeeded", "failed", "canceled"]
    nodes_done: int
    nodes_total: int
    eta_s: float | None = Field(description="time left, from the time per node so far [s]")
    error: str | None
    created_at: float = Field(description="unix time [s]")
    updated_at: float = Field(description="unix time [s]")

    @classmethod
    def of(cls, msg) -> TeachPublic:
        return cls(job_id=msg.job_id, robot_id=msg.robot_id, name=msg.name,
                   world_seed=msg.world_seed, state=msg.state, nodes_done=msg.nodes_done,
                   nodes_total=msg.nodes_total, eta_s=msg.eta_s, error=msg.error,
                   created_at=msg.created_at_s, updated_at=msg.updated_at_s)


class StoredMapPublic(BaseModel):
    name: str
    active: bool = Field(description="the map the planner serves")
    nodes: int
    edges: int
    world_seed: int | None
    profile: str | None
    size_bytes: int
    modified_at: float = Field(description="unix time [s]")
    error: str | None = Field(description="why the file does not parse (it is never served)")

    @classmethod
    def of(cls, msg) -> StoredMapPublic:
        return cls(name=msg.name, active=msg.active, nodes=msg.n_nodes, edges=msg.n_edges,
                   world_seed=msg.world_seed, profile=msg.profile, size_bytes=msg.size_bytes,
                   modified_at=msg.modified_at_s, error=msg.error)


class StoredMapsPublic(BaseModel):
    data: list[StoredMapPublic]
    count: int
    active: str | None = Field(description="the stored map served; null: the map the planner "
                                           "started with")


# -- errors --------------------------------------------------------------------------------------


class Problem(BaseModel):
    """An error, as RFC 9457 problem details (served as `application/problem+json`)."""

    type: str = Field("about:blank", description="about:blank: the title is the HTTP status's")
    title: str = Field(description="the HTTP status phrase, e.g. Not Found")
    status: int = Field(ge=400, le=599, description="the HTTP status code")
    detail: str = Field(description="what went wrong, for a person")
    code: str = Field(
        max_length=64,
        description="machine-readable: the bus's error code (not_found, conflict, bad_request, "
                    "unavailable, timeout, handler_error, internal, unreachable) or, for what "
                    "HTTP alone refuses, unauthorized, forbidden, method_not_allowed, "
                    "invalid_request")


class ValidationProblem(Problem):
    """A request that failed validation (422): the problem, with each error found."""

    errors: list[dict[str, Any]] = Field(description="each error: loc, msg, type")


# -- health --------------------------------------------------------------------------------------


class HealthPublic(BaseModel):
    status: Literal["ok"] = "ok"


class ReadinessPublic(BaseModel):
    ready: bool
    services: dict[str, int] = Field(description="live instances of each service")
    expected: dict[str, int] = Field(description="instances of each service the system waits for")
    missing: list[str] = Field(description="services with fewer live instances than expected")
    gone: dict[str, list[str]] = Field(
        default_factory=dict,
        description="instances of each service seen live since the gateway started and gone "
                    "now (a dead worker, by its instance id)")


class NotReadyPublic(ReadinessPublic, Problem):
    """The system view when something is missing: a problem (503) with the view."""


class GatewayReadyPublic(BaseModel):
    """Readiness of the gateway itself: it sees the controller over the bus."""

    ready: bool
    controller: int = Field(description="live controller instances the gateway sees")


class GatewayNotReadyPublic(GatewayReadyPublic, Problem):
    """The gateway not ready: a problem (503) with what it sees."""


# -- traffic (issue #26) -------------------------------------------------------------------------


class TrafficHoldPublic(_Public):
    """What `robot_id` holds: the base released to it (`nodes`, the node it stands on first)
    as nodes and edges, and how long ago its controller last reported (its lease)."""

    robot_id: str
    nodes: list[int]
    resources: list[str]
    reported_s_ago: float


class TrafficWaitPublic(_Public):
    """`robot_id` was refused its base: the robots holding what it asked for."""

    robot_id: str
    waits_for: list[str]


class TrafficPublic(_Public):
    """The fleet's reservation table: who holds what, who waits for whom; `deadlock` names a
    cycle of waiting robots while there is one. `enabled` false: traffic control is off."""

    enabled: bool
    holds: list[TrafficHoldPublic]
    waits: list[TrafficWaitPublic]
    deadlock: list[str]
    waits_total: int
    wait_s_total: float
    deadlocks_total: int
