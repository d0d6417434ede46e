"""Bus messages of the stored maps (issue #10): teaching a map through the running system,
listing the planner's stored maps, and switching the planner to one of them.

A teach job runs in the controller (it owns the robots): the robot drives the exploration
path, the sensor triangulates the 12 stereo models at each node, and the finished map goes
to the planner in chunks (a default map is ~4 MB, the size limit of one message), which
stores it under its name. Activation goes through the controller too: it refuses while a goal
is active, paused or queued, or a teach job runs, asks the planner to switch, then takes the
new map itself.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np

from shared.bus.codec import ArraySpec, FieldError, MaxLen, Message, OneOf, Range
from shared.bus.schemas import Count, Id, Text

TEACH_STATES = ("running", "succeeded", "failed", "canceled")
#: bytes of one MapChunk's data (a message stays well under codec.MAX_PAYLOAD_BYTES)
MAP_CHUNK_BYTES = 1 << 20
#: chunks of one map upload (a 64 MiB map)
MAP_CHUNKS_MAX = 64
#: waypoints of a teach request's path
TEACH_PATH_MAX = 1000

Bytes = Annotated[np.ndarray, ArraySpec("uint8", (None,))]


class TeachRequest(Message, tag="teach_request"):
    """Teach map ``name`` with robot ``robot_id`` in the world it is in."""

    robot_id: Id
    name: Id
    world_seed: int | None = None
    """The world the robot is in (None: the one the controller is configured with)."""
    n_nodes: Annotated[int, Range(2, 1000)] | None = None
    """Nodes along the path (None: the paper's 72)."""
    path_m: Annotated[tuple[tuple[float, ...], ...], MaxLen(TEACH_PATH_MAX)] = ()
    """The predefined path as (x, y) points [m] the robot drives (required by a teach job;
    empty is refused with bad_request)."""

    def _check(self) -> None:
        if self.path_m and (len(self.path_m) < 2 or any(len(p) != 2 for p in self.path_m)):
            raise FieldError("teach_request.path_m must be two or more (x, y) points")


class TeachStatus(Message, tag="teach_status"):
    """A teach job and its progress."""

    job_id: Id
    robot_id: Id
    name: Id
    world_seed: int
    state: Annotated[str, OneOf(TEACH_STATES)]
    nodes_done: Count = 0
    nodes_total: Count = 0
    eta_s: Annotated[float, Range(0, None)] | None = None
    created_at_s: float = 0.0
    updated_at_s: float = 0.0
    error: Text | None = None
    """Why it failed (a message for people)."""


class TeachGetRequest(Message, tag="teach_get_request"):
    job_id: Id


class TeachCancelRequest(Message, tag="teach_cancel_request"):
    job_id: Id


class MapChunk(Message, tag="map_chunk"):
    """Chunk ``index`` of ``total`` of map file ``name`` (the map file format); the planner
    stores the map once every chunk of ``upload_id`` came."""

    upload_id: Id
    name: Id
    index: Count
    total: Annotated[int, Range(1, MAP_CHUNKS_MAX)]
    data: Bytes

    def _check(self) -> None:
        if self.index >= self.total or len(self.data) > MAP_CHUNK_BYTES:
            raise FieldError("map_chunk: index beyond total, or data over MAP_CHUNK_BYTES")


class StoredMap(Message, tag="stored_map"):
    """One map the planner keeps under its state directory; ``error`` for a file that does
    not parse (it is listed, never served)."""

    name: Id
    active: bool = False
    n_nodes: Count = 0
    n_edges: Count = 0
    world_seed: int | None = None
    profile: Annotated[str, MaxLen(64)] | None = None
    size_bytes: Count = 0
    modified_at_s: float = 0.0
    error: Text | None = None


class MapChunkReply(Message, tag="map_chunk_reply"):
    """``stored``: the map once its last chunk came (None before)."""

    upload_id: Id
    received: Count
    stored: StoredMap | None = None


class StoredMapList(Message, tag="stored_map_list"):
    maps: tuple[StoredMap, ...] = ()
    active: Id | None = None
    """The stored map the planner serves (None: the map it started with)."""


class MapActivateRequest(Message, tag="map_activate_request"):
    name: Id
