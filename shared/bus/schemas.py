"""The messages the services exchange (DESIGN §5), one frozen dataclass per type tag.

Field names carry units (``_m``, ``_rad``, ``_s``, ``_mps``, ``_radps``, ``_px``); annotations
say what the codec accepts. Arrays travel as float32 to keep scenes compact; consumers cast to
float64 where they compute. Poses are REP-103 (DESIGN §2). Times ``stamp_s`` are seconds on the
clock of the publishing service (simulated time in lockstep mode); ``created_at_s`` /
``updated_at_s`` are wall-clock Unix seconds.

To extend a message, add a field with a default at the end (see codec's compatibility rule).
"""

from __future__ import annotations

from dataclasses import field
from typing import Annotated

import numpy as np

from shared.bus.codec import (
    AllowNonFinite,
    ArraySpec,
    FieldError,
    IdCheck,
    MaxLen,
    Message,
    OneOf,
    Range,
)

# --- annotated field types ------------------------------------------------------------------

Id = Annotated[str, IdCheck()]
"""robot / worker / job / goal id: a safe key chunk (keys.validate_id)."""
NodeId = Annotated[int, Range(0, None)]
ViewIndex = Annotated[int, Range(0, None)]
Count = Annotated[int, Range(0, None)]
Text = Annotated[str, MaxLen(2000)]
IdempotencyKey = Annotated[str, MaxLen(255)]
"""1-255 printable ASCII characters (an HTTP ``Idempotency-Key`` header)."""
PageCursor = Annotated[str, MaxLen(18)]
"""Decimal digits: where a page of a listing ends."""
GOAL_PAGE_MAX = 500  #: goals a page: 500 long goals (72 nodes, 72 residuals) stay well under the size limit
Lines2D = Annotated[np.ndarray, ArraySpec("float32", (None, 4))]
"""(K, 4) float32 image lines x1, y1, x2, y2 in pixels (origin top-left)."""
Segments3D = Annotated[np.ndarray, ArraySpec("float32", (None, 2, 3))]
"""(N, 2, 3) float32 3D segments in metres."""
ResultValue = bool | int | float | np.ndarray
"""A value of a recognition result: a scalar or an array of any allowed dtype/shape."""



class ErrorCode:
    """Values of ErrorReply.code."""

    BAD_REQUEST = "bad_request"  # the request did not decode or failed validation
    NOT_FOUND = "not_found"
    CONFLICT = "conflict"  # e.g. cancelling a finished goal
    UNAVAILABLE = "unavailable"  # a dependency is missing (no map, no workers)
    TIMEOUT = "timeout"
    HANDLER_ERROR = "handler_error"  # the service's own code raised
    INTERNAL = "internal"
    UNREACHABLE = "unreachable"  # no path between two existing map nodes


class ErrorReply(Message, tag="error_reply"):
    """What any queryable answers instead of its normal reply when it cannot serve."""

    code: Annotated[str, MaxLen(64)]
    message: Text


# --- sensor ---------------------------------------------------------------------------------


class CaptureRequest(Message, tag="capture_request"):
    """Ask the sensor for a view of ``robot_id`` at its current true pose."""

    robot_id: Id
    pan_rad: float
    """Stereo-head pan relative to the robot x axis (CCW)."""
    want_model: bool = False
    """Also reconstruct the stereo 3D model (exploration)."""


class Scene(Message, tag="scene"):
    """The perturbed 2D edge lines of the left camera (DESIGN §3 sources 1-5)."""

    robot_id: Id
    stamp_s: float
    pan_rad: float
    lines_px: Lines2D


class StereoModel(Message, tag="stereo_model"):
    """A 3D stereo edge model in the capture camera frame (OpenCV axes). Where it was captured
    is the map's believed node pose (NodeInfo); no true pose travels on the bus (DESIGN §9)."""

    robot_id: Id
    stamp_s: float
    pan_rad: float
    segments_cam_m: Segments3D
    node_id: NodeId | None = None
    """Set once the model is stored in the map."""
    view: ViewIndex | None = None


class CaptureReply(Message, tag="capture_reply"):
    """The sensor's answer to CaptureRequest; ``model`` only when it was asked for."""

    scene: Scene
    model: StereoModel | None = None


# --- base -----------------------------------------------------------------------------------


class VelocityCommand(Message, tag="velocity_command"):
    """Robot-frame velocity (holonomic); the base saturates it (DESIGN §3)."""

    vx_mps: float
    vy_mps: float
    omega_radps: float
    stamp_s: float
    seq: Count


class Odometry(Message, tag="odometry"):
    """The base's believed pose (integrated commands, with actuation noise)."""

    x_m: float
    y_m: float
    theta_rad: float
    stamp_s: float
    cmd_seq: Count | None = None
    """seq of the last VelocityCommand applied (lockstep: the step this pose follows)."""
    compass_theta_rad: float | None = None
    """A compass reading taken with this pose (the base's reply to a command carries one)."""
    frame_unknown: bool = False
    """The odometry started in an arbitrary frame (STEREONAV_START_UNKNOWN): the controller
    must relocalise the robot before it can say which node it is on (issue 10)."""


class Compass(Message, tag="compass"):
    """Absolute heading with compass noise."""

    theta_rad: float
    stamp_s: float


class TruthPose(Message, tag="truth_pose"):
    """Ground truth of the simulation; for the sensor and evaluation, never the controller."""

    x_m: float
    y_m: float
    theta_rad: float
    stamp_s: float


class CaptureTruths(Message, tag="capture_truths"):
    """The simulator's true capture pose of every node of the map it simulates (node k at
    index k), for evaluation only (Table 1's residuals): served on the simulator's key
    (``keys.SIM_CAPTURE_TRUTH``), only while a simulator runs with the map's truth."""

    x_m: Annotated[tuple[float, ...], MaxLen(100_000)]
    y_m: Annotated[tuple[float, ...], MaxLen(100_000)]
    theta_rad: Annotated[tuple[float, ...], MaxLen(100_000)]
    map_fingerprint: Annotated[str, MaxLen(64)] = ""
    """The map these are the truth of (``shared.method.topomap.map_fingerprint``): a
    controller driving another map (one taught since) must not take them for its own."""

    def _check(self) -> None:
        if not len(self.x_m) == len(self.y_m) == len(self.theta_rad):
            raise FieldError("capture_truths: x_m, y_m and theta_rad differ in length")


# --- recognition ----------------------------------------------------------------------------


class RecognitionJob(Message, tag="recognition_job"):
    """Match one scene against the model (node_id, view) rotated to ``angle_rad`` (and to
    each of ``more_angles_rad``: the scene travels once for all of a step's angles)."""

    job_id: Id
    scene_lines_px: Lines2D
    node_id: NodeId
    view: ViewIndex
    angle_rad: float
    """Out-of-plane view angle of the model about the vertical axis (a-, a0, a+)."""
    params: dict[str, float] = field(default_factory=dict)
    more_angles_rad: Annotated[tuple[float, ...], MaxLen(8)] = ()
    """Further view angles of the same scene; their results come in ``more_results``."""
    scale_range: Annotated[tuple[Annotated[float, Range(0, None)], ...], MaxLen(2)] = ()
    """(lo, hi): label against the scale entries in this range only (temporal coherence);
    empty: every entry."""
    locate_best_only: bool = False
    """Run position and scale only for the best-scoring of the job's angles."""
    scores_only: bool = False
    """Run position and scale for none of them: scores and labels only (the angles another
    worker of the step does not locate)."""
    map_id: Annotated[str, MaxLen(64)] = ""
    """The map the model belongs to (the controller's map fingerprint): a worker keeps its
    models and databases per map, so a map switched to is never matched with another's
    cached models. Older controllers send none."""

    def _check(self) -> None:
        if len(self.scale_range) not in (0, 2) or (
            self.scale_range and not 0 < self.scale_range[0] <= self.scale_range[1]
        ):
            raise FieldError("recognition_job.scale_range must be empty or (lo, hi), 0 < lo <= hi")


class RecognitionReply(Message, tag="recognition_reply"):
    """What the recognition library returned for a job (scores, labels, position, scale)."""

    job_id: Id
    worker_id: Id
    result: dict[str, ResultValue]
    elapsed_s: Annotated[float, Range(0, None)] = 0.0
    more_results: Annotated[tuple[dict[str, ResultValue], ...], MaxLen(8)] = ()
    """The results at the job's ``more_angles_rad``, in order."""


# --- planner --------------------------------------------------------------------------------


BLOCKED_EDGES_MAX = 256  #: edges one plan request (or one goal) may leave out

#: undirected edges (pairs of node ids) a plan must not use
BlockedEdges = Annotated[tuple[tuple[NodeId, ...], ...], MaxLen(BLOCKED_EDGES_MAX)]


def _check_pairs(name: str, edges: tuple[tuple[int, ...], ...]) -> None:
    for e in edges:
        if len(e) != 2 or e[0] == e[1]:
            raise FieldError(f"{name}: {e} is not a pair of two node ids")


class PlanRequest(Message, tag="plan_request"):
    start_node: NodeId
    target_node: NodeId
    blocked_edges: BlockedEdges = ()
    """Edges the path must not use, in either direction (a mission re-planning around an
    edge it could not drive); each must be an edge of the map. Older requests omit it."""

    def _check(self) -> None:
        _check_pairs("plan_request.blocked_edges", self.blocked_edges)


class Plan(Message, tag="plan"):
    """The path with the fewest nodes, both ends included."""

    start_node: NodeId
    target_node: NodeId
    path_nodes: tuple[NodeId, ...]

    def _check(self) -> None:
        if self.path_nodes and (
            self.path_nodes[0] != self.start_node or self.path_nodes[-1] != self.target_node
        ):
            raise FieldError("plan.path_nodes must run from start_node to target_node")


# --- controller / goals ---------------------------------------------------------------------


class GoalRequest(Message, tag="goal_request"):
    """Send the robot to ``target_node``, or through ``waypoints`` in order (exactly one)."""

    robot_id: Id
    target_node: NodeId | None = None
    waypoints: tuple[NodeId, ...] = ()
    idempotency_key: IdempotencyKey | None = None
    """A repeat with the same key and request gets the goal the first created (kept 24 h);
    the same key with another request is answered ``conflict``."""

    def _check(self) -> None:
        if (self.target_node is None) == (not self.waypoints):
            raise FieldError("goal_request needs exactly one of target_node and waypoints")
        if len(self.waypoints) > WAYPOINTS_MAX:
            raise FieldError(f"goal_request.waypoints has more than {WAYPOINTS_MAX} nodes")
        key = self.idempotency_key
        if key is not None and not (key and all(" " <= c <= "~" for c in key)):
            raise FieldError("goal_request.idempotency_key must be 1-255 printable ASCII "
                             "characters")


class CancelRequest(Message, tag="cancel_request"):
    goal_id: Id


class PauseRequest(Message, tag="pause_request"):
    goal_id: Id


class ResumeRequest(Message, tag="resume_request"):
    goal_id: Id


# --- controller: relocalisation (issue 10) ---------------------------------------------------

LOCALISATION_STATES = ("localizing", "localized", "lost")


class LocalizeRequest(Message, tag="localize_request"):
    """Relocalise the robot: it turns on the spot, names its node and servos onto it."""

    robot_id: Id


class LocalisationStatus(Message, tag="localisation_status"):
    """A robot's relocalisation: ``localizing``, then ``localized`` (node, view, confidence)
    or ``lost`` (the error says why); ``updated_at_s`` wall-clock Unix seconds."""

    robot_id: Id
    state: Annotated[str, OneOf(LOCALISATION_STATES)]
    node: NodeId | None = None
    view: ViewIndex | None = None
    confidence: Annotated[float, Range(0, 1)] = 0.0
    error: Text | None = None
    updated_at_s: float = 0.0


class LocalisationList(Message, tag="localisation_list"):
    """Every robot the controller relocalised (or is relocalising)."""

    robots: Annotated[tuple[LocalisationStatus, ...], MaxLen(1000)] = ()


TRAFFIC_ROBOTS_MAX = 1000  #: robots in one TrafficState
RESOURCES_MAX = 2000  #: nodes and edges one robot holds


class TrafficHold(Message, tag="traffic_hold"):
    """What one robot holds: the base released to it (`nodes`, the one it stands on first),
    as resources (``node 3``, ``edge 3-4``), and how long ago its controller reported."""

    robot_id: Id
    nodes: Annotated[tuple[NodeId, ...], MaxLen(RESOURCES_MAX)]
    resources: Annotated[tuple[Text, ...], MaxLen(RESOURCES_MAX)] = ()
    reported_s_ago: Annotated[float, Range(0, None)] = 0.0


class TrafficWait(Message, tag="traffic_wait"):
    """A robot refused its base, and the robots holding what it asked for."""

    robot_id: Id
    waits_for: Annotated[tuple[Id, ...], MaxLen(TRAFFIC_ROBOTS_MAX)]


class TrafficState(Message, tag="traffic_state"):
    """The fleet's reservation table (issue #26); `enabled` False: traffic control is off.
    `deadlock`: a cycle of robots waiting for each other, if there is one now."""

    enabled: bool = True
    holds: Annotated[tuple[TrafficHold, ...], MaxLen(TRAFFIC_ROBOTS_MAX)] = ()
    waits: Annotated[tuple[TrafficWait, ...], MaxLen(TRAFFIC_ROBOTS_MAX)] = ()
    deadlock: Annotated[tuple[Id, ...], MaxLen(TRAFFIC_ROBOTS_MAX)] = ()
    waits_total: Count = 0
    wait_s_total: Annotated[float, Range(0, None)] = 0.0
    deadlocks_total: Count = 0


# --- controller / missions: services.common.goals.model.Goal on the wire --------------------------------
# The controller's goals follow services.common.goals.model (queued → active ⇄ paused; → succeeded |
# failed | canceled).

WAYPOINTS_MAX = 100  #: nodes in one goal's waypoints

MISSION_STATES = ("queued", "active", "paused", "succeeded", "failed", "canceled")


class GoalResidual(Message, tag="goal_residual"):
    """Pose residual at an approached node (paper Table 1, from the simulation truth)."""

    node: NodeId
    dx_cm: float
    dy_cm: float
    dtheta_deg: float


class GoalStatus(Message, tag="goal_status"):
    """A goal and its feedback as the controller's MissionStore holds it (one revision)."""

    goal_id: Id
    robot_id: Id
    target_node: NodeId
    state: Annotated[str, OneOf(MISSION_STATES)]
    created_at_s: float
    updated_at_s: float
    revision: Count = 0
    waypoints: tuple[NodeId, ...] = ()
    waypoint_index: Count | None = None
    path_nodes: tuple[NodeId, ...] = ()
    current_node: NodeId | None = None
    next_node: NodeId | None = None
    nodes_remaining: Count | None = None
    distance_remaining_m: Annotated[float, Range(0, None)] | None = None
    eta_s: Annotated[float, Range(0, None)] | None = None
    residuals: tuple[GoalResidual, ...] = ()
    recoveries: Count = 0
    """Times the mission backed off and relocalised after a node it did not reach."""
    blocked_edges: BlockedEdges = ()
    """Edges the mission gave up on (tried twice) and re-planned around, for this goal."""
    error: ErrorReply | None = None
    """Why it failed or was canceled: code unreachable | node_not_reached | service_missing
    | canceled | internal."""

    def _check(self) -> None:
        _check_pairs("goal_status.blocked_edges", self.blocked_edges)


class GoalGetRequest(Message, tag="goal_get_request"):
    goal_id: Id


class GoalListRequest(Message, tag="goal_list_request"):
    """One page of a goal listing: filters (None: any), size, order, and where it starts."""

    state: Annotated[str, OneOf(MISSION_STATES)] | None = None
    robot_id: Id | None = None
    limit: Annotated[int, Range(1, GOAL_PAGE_MAX)] = 100
    cursor: PageCursor | None = None
    """A previous page's ``next_cursor``: the page goes on after that page's last goal."""
    order: Annotated[str, OneOf(("newest", "oldest"))] = "newest"

    def _check(self) -> None:
        if self.cursor is not None and not (self.cursor and all("0" <= c <= "9" for c in self.cursor)):
            raise FieldError("goal_list_request.cursor must be decimal digits")


class GoalStatusList(Message, tag="goal_status_list"):
    goals: tuple[GoalStatus, ...]
    total: Count = 0
    """Goals matching the filters, on every page."""
    next_cursor: PageCursor | None = None
    """The cursor of the next page; None on the last."""


# --- planner: map summary and nodes ---------------------------------------------------------


class MapSummary(Message, tag="map_summary"):
    """What PLANNER_MAP answers: the size and provenance of the topological map."""

    n_nodes: Count
    n_edges: Count
    models_per_node: Count
    model_segments_total: Count
    world_segments: Count = 0
    bounds_m: tuple[float, ...] = ()
    """World extent (x, y, z) [m]."""
    world_seed: int | None = None
    profile: Annotated[str, MaxLen(64)] | None = None
    format_version: Count = 0


class NodeInfo(Message, tag="node_info"):
    """One map node: the believed pose the robot stored at exploration (what the robot knows;
    the true capture pose is the simulator's, :class:`CaptureTruths`)."""

    node_id: NodeId
    x_m: float
    y_m: float
    theta_rad: float
    view_pans_rad: tuple[float, ...] = ()
    """Head pan of each stored model, relative to the node heading (view k at index k)."""
    neighbours: tuple[NodeId, ...] = ()


class MapNodes(Message, tag="map_nodes"):
    """What PLANNER_NODES answers: every node and the undirected edges (pairs of node ids)."""

    nodes: tuple[NodeInfo, ...]
    edges: tuple[tuple[NodeId, ...], ...] = ()

    def _check(self) -> None:
        ids = {n.node_id for n in self.nodes}
        if len(ids) != len(self.nodes):
            raise FieldError("map_nodes.nodes holds duplicate node ids")
        for e in self.edges:
            if len(e) != 2 or e[0] not in ids or e[1] not in ids:
                raise FieldError(f"map_nodes.edges: {e} is not a pair of known node ids")


# --- viewers: what the controller worked on, one control step at a time --------------------

MaybeNaN = Annotated[float, AllowNonFinite()]


class NavigationStepReport(Message, tag="navigation_step"):
    """One control step of local navigation as the controller ran it, for viewers (the viz
    service, recordings): the sampled scene, the three estimates and control signals, and the
    alignment of the best-scoring job, which places the reference model over the scene
    (paper Fig. 8): model line point p lands at ``position_px + scale · (p − model_ref_px)``
    once the model ``(node_id, view)`` is rotated out of plane by ``angle_deg`` and
    reprojected."""

    robot_id: Id
    goal_id: Id
    step: Count
    """Control steps of this goal so far (this one included)."""
    stamp_s: float
    """Wall-clock Unix seconds."""
    node_id: NodeId
    """The node being approached; its model ``view`` is the reference."""
    view: ViewIndex
    scene_lines_px: Lines2D
    trusted: bool
    reached: bool
    scale_error: MaybeNaN
    """a_p − 1 of the best job (-> U_X)."""
    out_of_plane_deg: MaybeNaN
    """The out-of-plane estimate (-> U_Y)."""
    position_error_px: MaybeNaN
    """x_m − x_s of the best job (-> U_theta)."""
    u_x_mps: float
    u_y_mps: float
    u_theta_radps: float
    angle_deg: MaybeNaN
    """The best job's out-of-plane view angle of the model."""
    scale: MaybeNaN
    position_x_px: MaybeNaN
    position_y_px: MaybeNaN
    model_ref_x_px: MaybeNaN
    model_ref_y_px: MaybeNaN
    confidence: MaybeNaN = 0.0
# --- the operator console: floor plan and service metrics -----------------------------------

Segments2D = Annotated[np.ndarray, ArraySpec("float32", (None, 2, 2))]
"""(K, 2, 2) float32 2D segments (x, y) in metres, world frame."""


class FloorPlan(Message, tag="floor_plan"):
    """What PLANNER_FLOORPLAN answers: the map's world seen from above (shared.sim.floorplan)."""

    world_seed: int
    bounds_m: tuple[float, ...]
    """Extent along x and y [m]."""
    walls_m: Segments2D
    furniture_m: Segments2D


HISTOGRAM_NAMES = ("control_step", "recognition_job", "traffic_wait")
"""Histograms a MetricsReport may carry (exported as ``stereonav_<name>_seconds``)."""


class HistogramSnapshot(Message, tag="histogram_snapshot"):
    """A histogram of durations since the service started: counts per bucket (not
    cumulative), the last bucket for values above every bound."""

    name: Annotated[str, OneOf(HISTOGRAM_NAMES)]
    upper_bounds_s: Annotated[tuple[Annotated[float, Range(0, None)], ...], MaxLen(64)]
    bucket_counts: Annotated[tuple[Count, ...], MaxLen(65)]
    sum_s: Annotated[float, Range(0, None)]

    def _check(self) -> None:
        b = self.upper_bounds_s
        if len(self.bucket_counts) != len(b) + 1:
            raise FieldError("histogram_snapshot needs one count per bound and one above them")
        if any(x >= y for x, y in zip(b, b[1:], strict=False)):
            raise FieldError("histogram_snapshot.upper_bounds_s must increase")


class MetricsReport(Message, tag="metrics_report"):
    """A service's counters since it started, published on ``service_metrics`` (cumulative:
    a lost report costs nothing, the next one carries everything)."""

    service: Id
    instance: Id
    received_messages: Count = 0
    rejected_messages: Count = 0
    """Messages and queries that did not decode (answered bad_request, logged, dropped)."""
    histograms: Annotated[tuple[HistogramSnapshot, ...], MaxLen(8)] = ()


# --- camera (issue #24) ---------------------------------------------------------------------

GreyImage = Annotated[np.ndarray, ArraySpec("uint8", (None, None))]
"""(H, W) uint8: one rectified 8-bit grey image, row-major, origin top-left."""
STEREO_SYNC_TOLERANCE_S = 0.005
"""Left and right exposures further apart than this are not one stereo pair."""
STEREO_IMAGE_MAX_PX = 1_600_000
"""Pixels of one image of a StereoFrame: two of them stay under codec.MAX_PAYLOAD_BYTES."""


class StereoFrame(Message, tag="stereo_frame"):
    """A rectified grey stereo pair as a camera delivers it, published on
    ``keys.robot_stereo_frames``; the front end (``shared.method.stereo``) takes it with the
    calibration named ``calibration_id``. ``stamp_s``: the left exposure; ``right_stamp_s``:
    the right one, within STEREO_SYNC_TOLERANCE_S of it."""

    robot_id: Id
    seq: Count
    stamp_s: float
    right_stamp_s: float
    calibration_id: Id
    left: GreyImage
    right: GreyImage
    pan_rad: float = 0.0
    """The stereo head's pan relative to the robot x axis (CCW) when it took the pair; 0 for
    a head fixed looking forward."""

    def _check(self) -> None:
        if self.left.shape != self.right.shape:
            raise FieldError(f"stereo_frame: the left image is {self.left.shape[1]} x "
                             f"{self.left.shape[0]} px but the right one "
                             f"{self.right.shape[1]} x {self.right.shape[0]} px")
        h, w = self.left.shape
        if min(h, w) < 8 or h * w > STEREO_IMAGE_MAX_PX:
            raise FieldError(f"stereo_frame: an image of {w} x {h} px; at least 8 x 8 and at "
                             f"most {STEREO_IMAGE_MAX_PX} px")
        skew_s = abs(self.stamp_s - self.right_stamp_s)
        if not skew_s <= STEREO_SYNC_TOLERANCE_S:
            raise FieldError(f"stereo_frame: left and right are {skew_s * 1e3:.1f} ms apart, "
                             f"out of sync (at most {STEREO_SYNC_TOLERANCE_S * 1e3:.0f} ms)")


class CameraCalibration(Message, tag="camera_calibration"):
    """The rectified rig (``shared.method.stereo.RigCalibration``) of the frames stamped
    ``calibration_id``: the camera that publishes them answers it on
    ``keys.camera_calibration``."""

    calibration_id: Id
    focal_px: float
    cx_px: float
    cy_px: float
    baseline_m: float
    doffs_px: float
    width_px: Annotated[int, Range(8, None)]
    height_px: Annotated[int, Range(8, None)]

    def _check(self) -> None:
        if not (self.focal_px > 0 and self.baseline_m > 0):
            raise FieldError(f"camera_calibration: focal_px and baseline_m must be > 0, got "
                             f"{self.focal_px} px and {self.baseline_m} m")


class RenderedFrame(Message, tag="rendered_frame"):
    """The simulated camera's answer to a CaptureRequest on ``keys.robot_stereo_render``: the
    pair it rendered (at the robot's true pose, which stays with the simulator: DESIGN §9)."""

    frame: StereoFrame


class StereoView(Message, tag="stereo_view"):
    """What the front end last made of a robot's camera (the console shows it): the left
    image of the latest frame, its segments and which of them stereo lifted."""

    robot_id: Id
    seq: Count
    stamp_s: float
    left: GreyImage
    lines_px: Lines2D
    lifted: Annotated[np.ndarray, ArraySpec("bool", (None,))]

    def _check(self) -> None:
        if len(self.lifted) != len(self.lines_px):
            raise FieldError(f"stereo_view: {len(self.lines_px)} segments but "
                             f"{len(self.lifted)} lifted flags")
