"""Test data and independent readers for the ros2 bridge's tests.

The readers are not the bridge's code: rmw_zenoh's token and key layouts re-stated from its
sources (the versions cited in ``shared.bus.rmw_zenoh``), zenoh-python's own zenoh-ext
deserialiser for attachments, and mcap-ros2-support's CDR decoder built from a ``ros2msg``
definition alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import zenoh
import zenoh.ext as zext
from mcap_ros2._dynamic import generate_dynamic

from shared.bus.ros2_messages import TYPESTORE
from shared.bus.schemas import NavigationStepReport

#: ros2/rmw_zenoh's design document, as read for these tests
RMW_ZENOH_DESIGN = "ros2/rmw_zenoh docs/design.md @ bfc065f8c80cc3bc4d1963dc44ac5a472460903a"
#: rmw_zenoh_cpp 0.4.0's liveliness_utils.cpp (the token's full layout, the topic key)
RMW_ZENOH_SOURCE = ("codebot/rmw_zenoh rmw_zenoh_cpp/src/detail/liveliness_utils.cpp @ "
                    "ce92cb21be8bab2fd247a2f4180b008edcf246d1")


def step_report(**changes) -> NavigationStepReport:
    values = dict(
        robot_id="robot-1", goal_id="g1", step=3, stamp_s=12.5, node_id=2, view=1,
        scene_lines_px=np.array([[10, 20, 300, 40], [5, 400, 600, 420]], np.float32),
        trusted=True, reached=False, scale_error=0.1, out_of_plane_deg=2.0,
        position_error_px=-4.0, u_x_mps=0.2, u_y_mps=-0.05, u_theta_radps=0.1,
        angle_deg=0.0, scale=1.1, position_x_px=330.0, position_y_px=250.0,
        model_ref_x_px=320.0, model_ref_y_px=240.0, confidence=0.8)
    values.update(changes)
    return NavigationStepReport(**values)


@dataclass(frozen=True)
class Token:
    """An rmw_zenoh liveliness token, split as rmw_zenoh_cpp's ``Entity::make`` splits it."""

    domain_id: int
    zid: str
    node_id: str
    entity_id: str
    kind: str
    enclave: str
    namespace: str
    node_name: str
    topic: str | None = None
    type_name: str | None = None
    type_hash: str | None = None
    qos: str | None = None


def parse_token(key: str) -> Token:
    """``@ros2_lv/<domain>/<zid>/<nid>/<id>/<kind>/<enclave>/<ns>/<node>[/<topic>/<type>/
    <hash>/<qos>]``, each name with ``%`` for ``/``."""
    parts = key.split("/")
    assert parts[0] == "@ros2_lv", key
    assert len(parts) in (9, 13), f"{len(parts)} chunks: {key}"
    assert all(parts), f"an empty chunk: {key}"

    def name(s: str) -> str:
        return s.replace("%", "/")

    common = (int(parts[1]), parts[2], parts[3], parts[4], parts[5], name(parts[6]),
              name(parts[7]), name(parts[8]))
    if len(parts) == 9:
        return Token(*common)
    return Token(*common, name(parts[9]), parts[10], parts[11], parts[12])


def parse_attachment(data: bytes) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp ns, GID) by zenoh-ext's own deserialiser."""
    seq, ts, gid = zext.z_deserialize(tuple[zext.Int64, zext.Int64, bytes], zenoh.ZBytes(data))
    return int(seq), int(ts), gid


def mcap_ros2_decode(schema_name: str, msgdef: str, cdr: bytes):
    """The message in ``cdr`` decoded by mcap-ros2-support from its definition alone."""
    return generate_dynamic(schema_name, msgdef)[schema_name](cdr)


def plain(msg, msgtype: str):
    """A message of ``msgtype`` as nested dicts and lists, read field by field from the ROS 2
    definition: rosbags' and mcap-ros2-support's messages compare equal this way."""
    from rosbags.interfaces import Nodetype

    def value(v, desc):
        node, detail = desc
        if node == Nodetype.NAME:
            return plain(v, detail)
        if node in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            sub = detail[0]
            return [value(x, sub) for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
        return v

    _, fields = TYPESTORE.fielddefs[msgtype]
    return {name: value(getattr(msg, name), desc) for name, desc in fields}
