"""Every Zenoh key expression of stereonav, in one place (DESIGN §5).

Services never build keys with f-strings of their own: they call these functions, which
validate the ids they splice in. An id is 1-64 characters of ``[A-Za-z0-9_.-]``, not starting
with ``.``: no ``/`` (a chunk separator), no ``*``/``$``/``#``/``?``/``@`` (wildcards, DSL and
selector syntax, verbatim chunks), so an id can never widen a key into a wildcard.

Kinds of key (what is declared on it):
  queryable   request/reply (``session.get``)
  publisher   a stream (``put``/subscribe)
  liveliness  a token whose presence says "I am alive"
"""

from __future__ import annotations

import re

ROOT = "stereonav"

_ID_RE = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]{0,63}")


class InvalidIdError(ValueError):
    """An id that may not be spliced into a key expression."""


def validate_id(value: str, what: str = "id") -> str:
    """Return ``value`` if it is a safe key chunk, else raise :class:`InvalidIdError`."""
    if not isinstance(value, str) or _ID_RE.fullmatch(value) is None:
        raise InvalidIdError(
            f"invalid {what} {value!r}: use 1-64 characters of A-Z a-z 0-9 _ . - "
            "(not starting with '.')"
        )
    return value


def _index(value: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InvalidIdError(f"invalid {what} {value!r}: expected a non-negative int")
    return value


# --- robot: simulated sensor and base (one set per robot) ---------------------------------


def robot_capture(robot_id: str) -> str:
    """Queryable (sensor): CaptureRequest -> CaptureReply."""
    return f"{ROOT}/robot/{validate_id(robot_id, 'robot id')}/sensor/capture"


def robot_cmd(robot_id: str) -> str:
    """Queryable (base): VelocityCommand -> Odometry once applied (with compass and cmd_seq)."""
    return f"{ROOT}/robot/{validate_id(robot_id, 'robot id')}/base/cmd"


def robot_odom(robot_id: str) -> str:
    """Publisher (base): Odometry."""
    return f"{ROOT}/robot/{validate_id(robot_id, 'robot id')}/base/odom"


def robot_compass(robot_id: str) -> str:
    """Publisher (base): Compass."""
    return f"{ROOT}/robot/{validate_id(robot_id, 'robot id')}/base/compass"


def robot_stereo_frames(robot_id: str) -> str:
    """Publisher (camera): StereoFrame, the rectified pairs of the robot's stereo head."""
    return f"{ROOT}/robot/{validate_id(robot_id, 'robot id')}/camera/stereo"


ROBOT_STEREO_FRAMES_ALL = f"{ROOT}/robot/*/camera/stereo"
"""Subscriber key expression for every robot's StereoFrames."""


def robot_stereo_render(robot_id: str) -> str:
    """Queryable (simulated sensor, ``images`` mode): CaptureRequest -> RenderedFrame, a
    pair rendered at the robot's true pose and the request's pan."""
    return f"{ROOT}/robot/{validate_id(robot_id, 'robot id')}/camera/render"


def robot_stereo_view(robot_id: str) -> str:
    """Queryable (front end): no payload -> StereoView, the latest frame's left image and
    segments."""
    return f"{ROOT}/robot/{validate_id(robot_id, 'robot id')}/frontend/view"


def camera_calibration(calibration_id: str) -> str:
    """Queryable (every camera): no payload -> CameraCalibration of its frames' id."""
    return f"{ROOT}/camera/calibration/{validate_id(calibration_id, 'calibration id')}"


def sim_truth(robot_id: str) -> str:
    """Publisher and queryable (base): TruthPose, the current true pose.

    Simulation and evaluation only (the sensor renders from it); no controller reads it.
    """
    return f"{ROOT}/sim/{validate_id(robot_id, 'robot id')}/truth"


SIM_CAPTURE_TRUTH = f"{ROOT}/sim/capture_truth"
"""Queryable (base, when it has the map's truth sidecar): CaptureTruths, the true capture pose
of every node. Simulation and evaluation only (the controller's residuals); a robot's own
map never holds them."""


# --- recognition worker pool ----------------------------------------------------------------


def recognition_job(worker_id: str) -> str:
    """Queryable (one per worker): RecognitionJob -> RecognitionReply | ErrorReply."""
    return f"{ROOT}/recognition/worker/{validate_id(worker_id, 'worker id')}/job"


def recognition_alive(worker_id: str) -> str:
    """Liveliness token of one worker."""
    return f"{ROOT}/recognition/alive/{validate_id(worker_id, 'worker id')}"


RECOGNITION_ALIVE_ALL = f"{ROOT}/recognition/alive/*"
"""Liveliness key expression matching every worker's token."""


def worker_id_from_alive_key(key: str) -> str:
    """Inverse of :func:`recognition_alive`; raises :class:`InvalidIdError` on other keys."""
    prefix = f"{ROOT}/recognition/alive/"
    if not key.startswith(prefix):
        raise InvalidIdError(f"not a worker liveliness key: {key!r}")
    return validate_id(key[len(prefix) :], "worker id")


# --- planner / topological map --------------------------------------------------------------

PLANNER_MAP = f"{ROOT}/planner/map"
"""Queryable: no payload -> MapSummary."""

PLANNER_NODES = f"{ROOT}/planner/nodes"
"""Queryable: no payload -> MapNodes (every node's poses, views, neighbours; the edges)."""

PLANNER_PLAN = f"{ROOT}/planner/plan"
"""Queryable: PlanRequest -> Plan | ErrorReply (A*, fewest nodes)."""

PLANNER_MAPS = f"{ROOT}/planner/maps/list"
"""Queryable: no payload -> StoredMapList (the maps kept under the planner's state dir)."""

PLANNER_MAP_STORE = f"{ROOT}/planner/maps/store"
"""Queryable: MapChunk -> MapChunkReply (a taught map, in chunks; the controller's)."""

PLANNER_MAP_ACTIVATE = f"{ROOT}/planner/maps/activate"
"""Queryable: MapActivateRequest -> StoredMap | ErrorReply (serve that map from now on;
the controller asks, once it made sure no goal runs)."""

PLANNER_MODEL_ALL = f"{ROOT}/planner/model/*/*"
"""The planner's queryable for every stored stereo model."""


def planner_node(node_id: int) -> str:
    """Queryable key of one node (no payload) -> NodeInfo | ErrorReply(not_found)."""
    return f"{ROOT}/planner/node/{_index(node_id, 'node id')}"


PLANNER_NODE_ALL = f"{ROOT}/planner/node/*"
"""The planner's queryable for every node."""


def _parse_indices(key: str, kind: str, count: int) -> tuple[int, ...]:
    """The ``count`` decimal chunks after ``ROOT/planner/<kind>/`` in ``key``."""
    parts = key.split("/")
    if len(parts) != 3 + count or parts[:3] != [ROOT, "planner", kind] or not all(
            p.isascii() and p.isdigit() for p in parts[3:]):
        raise InvalidIdError(f"not a planner {kind} key: {key!r}")
    return tuple(int(p) for p in parts[3:])


def parse_planner_node(key: str) -> int:
    """Inverse of :func:`planner_node`."""
    return _parse_indices(key, "node", 1)[0]


def planner_model(node_id: int, view: int) -> str:
    """Queryable key of one stored model (no payload) -> StereoModel | ErrorReply."""
    return f"{ROOT}/planner/model/{_index(node_id, 'node id')}/{_index(view, 'view')}"


def parse_planner_model(key: str) -> tuple[int, int]:
    """Inverse of :func:`planner_model`: ``(node_id, view)``."""
    node, view = _parse_indices(key, "model", 2)
    return node, view


# --- controller (missions) ------------------------------------------------------------------

CONTROLLER_GOAL_SUBMIT = f"{ROOT}/controller/goals/submit"
"""Queryable: GoalRequest -> GoalStatus | ErrorReply."""

CONTROLLER_GOAL_CANCEL = f"{ROOT}/controller/goals/cancel"
"""Queryable: CancelRequest -> GoalStatus | ErrorReply."""

CONTROLLER_GOAL_PAUSE = f"{ROOT}/controller/goals/pause"
"""Queryable: PauseRequest -> GoalStatus (paused) | ErrorReply not_found | conflict."""

CONTROLLER_GOAL_RESUME = f"{ROOT}/controller/goals/resume"
"""Queryable: ResumeRequest -> GoalStatus (active) | ErrorReply not_found | conflict."""

CONTROLLER_ROBOT_LOCALIZE = f"{ROOT}/controller/robots/localize"
"""Queryable: LocalizeRequest -> LocalisationStatus (localizing) | ErrorReply not_found
(robot never announced) | conflict (the robot is navigating a goal)."""

CONTROLLER_ROBOT_LOCALISATIONS = f"{ROOT}/controller/robots/localisations"
"""Queryable: None -> LocalisationList (every robot relocalised since the controller
started)."""

CONTROLLER_TRAFFIC = f"{ROOT}/controller/traffic"
"""Queryable: None -> TrafficState (the fleet's reservations: who holds what, who waits for
whom; issue #26)."""

CONTROLLER_GOAL_LIST = f"{ROOT}/controller/goals/list"
"""Queryable: GoalListRequest -> GoalStatusList."""


def controller_status(goal_id: str) -> str:
    """Publisher (controller): GoalStatus, on every state or feedback change."""
    return f"{ROOT}/controller/status/{validate_id(goal_id, 'goal id')}"


CONTROLLER_STATUS_ALL = f"{ROOT}/controller/status/*"
"""Subscriber key expression for every goal's status stream."""


# --- service readiness ----------------------------------------------------------------------


def service_alive(name: str, instance: str) -> str:
    """Liveliness token a service declares once it is ready to serve."""
    return (
        f"{ROOT}/service/{validate_id(name, 'service name')}/"
        f"{validate_id(instance, 'service instance')}"
    )


def service_alive_prefixed(name: str, prefix: str) -> str:
    """Liveliness key expression for the instances of ``name`` whose id starts with
    ``prefix`` (``<host>-``: the instances of one container, whatever their pid)."""
    return (f"{ROOT}/service/{validate_id(name, 'service name')}/"
            f"{validate_id(prefix, 'instance prefix')}$*")


def service_alive_all(name: str | None = None) -> str:
    """Liveliness key expression for every instance of ``name`` (or of every service)."""
    if name is None:
        return f"{ROOT}/service/*/*"
    return f"{ROOT}/service/{validate_id(name, 'service name')}/*"


CONTROLLER_GOAL_GET = f"{ROOT}/controller/goals/get"
"""Queryable: GoalGetRequest -> GoalStatus | ErrorReply."""

CONTROLLER_TEACH_START = f"{ROOT}/controller/teach/start"
"""Queryable: TeachRequest -> TeachStatus (running) | ErrorReply (conflict: the robot has
goals or is teaching; not_found: unknown robot)."""

CONTROLLER_TEACH_GET = f"{ROOT}/controller/teach/get"
"""Queryable: TeachGetRequest -> TeachStatus | ErrorReply(not_found)."""

CONTROLLER_TEACH_CANCEL = f"{ROOT}/controller/teach/cancel"
"""Queryable: TeachCancelRequest -> TeachStatus | ErrorReply (not_found; conflict: ended)."""

CONTROLLER_MAP_ACTIVATE = f"{ROOT}/controller/maps/activate"
"""Queryable: MapActivateRequest -> StoredMap | ErrorReply (conflict while a goal is active,
paused or queued, or a map is being taught; not_found; bad_request: the file is broken)."""


ROBOT_ODOM_ALL = f"{ROOT}/robot/*/base/odom"
"""Subscriber key expression for every robot's Odometry."""


def robot_id_from_odom_key(key: str) -> str:
    """Inverse of :func:`robot_odom`; raises :class:`InvalidIdError` on other keys."""
    parts = key.split("/")
    if len(parts) != 5 or parts[:2] != [ROOT, "robot"] or parts[3:] != ["base", "odom"]:
        raise InvalidIdError(f"not an odometry key: {key!r}")
    return validate_id(parts[2], "robot id")



# --- viewers (the viz service, recordings) --------------------------------------------------


def controller_step(robot_id: str) -> str:
    """Publisher (controller): NavigationStepReport, one per control step of local navigation
    (the scene, the estimates and the alignment the controller worked on), sent only while
    something subscribes to it."""
    return f"{ROOT}/controller/step/{validate_id(robot_id, 'robot id')}"


CONTROLLER_STEP_ALL = f"{ROOT}/controller/step/*"
"""Subscriber key expression for every robot's step reports."""

SIM_TRUTH_ALL = f"{ROOT}/sim/*/truth"
"""Subscriber key expression for every robot's TruthPose (viewers; sensors render the other
robots)."""


def robot_id_from_truth_key(key: str) -> str:
    """Inverse of :func:`sim_truth`; raises :class:`InvalidIdError` on other keys."""
    parts = key.split("/")
    if len(parts) != 4 or parts[:2] != [ROOT, "sim"] or parts[3] != "truth":
        raise InvalidIdError(f"not a truth key: {key!r}")
    return validate_id(parts[2], "robot id")

ALL = f"{ROOT}/**"
"""Every stereonav key (what a recording subscribes to)."""

# --- the operator console: floor plan and service metrics -----------------------------------

PLANNER_FLOORPLAN = f"{ROOT}/planner/floorplan"
"""Queryable: no payload -> FloorPlan (wall and furniture outlines of the map's world)."""


def service_metrics(name: str, instance: str) -> str:
    """Publisher (every service): MetricsReport, its counters and histograms, every second."""
    return (
        f"{ROOT}/metrics/{validate_id(name, 'service name')}/"
        f"{validate_id(instance, 'service instance')}"
    )


SERVICE_METRICS_ALL = f"{ROOT}/metrics/*/*"
"""Subscriber key expression for every service's MetricsReport."""


def parse_service_metrics(key: str) -> tuple[str, str]:
    """Inverse of :func:`service_metrics`: ``(service, instance)``."""
    parts = key.split("/")
    if len(parts) != 4 or parts[:2] != [ROOT, "metrics"]:
        raise InvalidIdError(f"not a service metrics key: {key!r}")
    return validate_id(parts[2], "service name"), validate_id(parts[3], "service instance")
