"""The keys, attachments and liveliness tokens of ROS 2's Zenoh middleware, rmw_zenoh
(DESIGN §13), so that a ROS 2 node on the same Zenoh network sees stereonav's topics.

Sources: rmw_zenoh's design document, ``docs/design.md`` of ros2/rmw_zenoh at commit
bfc065f8c80cc3bc4d1963dc44ac5a472460903a (liveliness tokens under ``@ros2_lv/<domain>/``, the
entity kinds ``NN``/``MP``/``MS``, ``%`` for an empty namespace, CDR payloads), and, for what
that document leaves out, rmw_zenoh_cpp 0.4.0's ``liveliness_utils.cpp`` (codebot/rmw_zenoh
at ce92cb21be8bab2fd247a2f4180b008edcf246d1, a fork of ros2/rmw_zenoh): the topic key, the
token's chunks and its QoS chunk. The attachment follows DESIGN §13: sequence number (int64
LE), source timestamp (int64 LE, ns), the 16-byte GID after its length byte, i.e. zenoh-ext's
serialisation of ``(int64, int64, bytes)``. rmw_zenoh 0.4.0 still put a field name before each
of the three values; later releases send the values alone, as here.

A topic ``/robot_1/odom`` of ``nav_msgs/msg/Odometry`` in domain 0 is the key
``0/robot_1/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_<hex>``; its publisher's token is
``@ros2_lv/0/<zid>/<node id>/<entity id>/MP/%/%/<node>/%robot_1%odom/<type>/<hash>/<qos>``.
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass

from shared.bus.ros2_messages import RosType

ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION = "NN", "MP", "MS"
GID_SIZE = 16  #: RMW_GID_STORAGE_SIZE
MAX_DOMAIN_ID = 232  #: ROS 2's highest domain id (the DDS port arithmetic's limit)

# rmw's QoS enums (rmw/types.h) and rmw_zenoh's defaults, which its token leaves empty
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2
_DEFAULT_QOS = (RELIABLE, TRANSIENT_LOCAL, KEEP_LAST, 42)

_ATTACHMENT = struct.Struct("<qqB")


class RmwError(ValueError):
    """A key, attachment or name that is not rmw_zenoh's."""


def validate_domain(domain_id: int) -> int:
    if isinstance(domain_id, bool) or not isinstance(domain_id, int) or not (
            0 <= domain_id <= MAX_DOMAIN_ID):
        raise RmwError(f"ROS domain id {domain_id!r}: expected an integer 0..{MAX_DOMAIN_ID}")
    return domain_id


def _strip_slashes(name: str) -> str:
    return name.strip("/")


def mangle(name: str) -> str:
    """A ROS name as one key chunk: every ``/`` becomes ``%`` (``/`` alone: ``%``)."""
    return name.replace("/", "%")


def topic_key(domain_id: int, topic: str, rtype: RosType) -> str:
    """``<domain>/<topic without its outer slashes>/<dds type name>/<type hash>``."""
    return f"{validate_domain(domain_id)}/{_strip_slashes(topic)}/{rtype.dds_name}/" \
           f"{rtype.type_hash}"


def every_robot_key(domain_id: int, leaf: str, rtype: RosType) -> str:
    """The key expression of topic ``/<any robot>/<leaf>`` (one namespace chunk)."""
    return topic_key(domain_id, f"*/{leaf}", rtype)


def every_robot_key_any_type(domain_id: int, leaf: str) -> str:
    """The key expression of topic ``/<any robot>/<leaf>`` of any type (to refuse the
    wrong ones with a log rather than never see them)."""
    return f"{validate_domain(domain_id)}/*/{_strip_slashes(leaf)}/*/*"


def parse_topic_key(key: str) -> tuple[int, str, str, str]:
    """(domain, topic with its leading ``/``, dds type name, type hash) of a topic key."""
    parts = key.split("/")
    if len(parts) < 4 or not parts[0].isdigit():
        raise RmwError(f"not an rmw_zenoh topic key: {key!r}")
    return int(parts[0]), "/" + "/".join(parts[1:-2]), parts[-2], parts[-1]


def qos_chunk(reliability: int = RELIABLE, durability: int = VOLATILE,
              history: int = KEEP_LAST, depth: int = 10) -> str:
    """The token's QoS chunk: ``rel:dur:hist,depth:deadline:lifespan:liveliness``, a value
    left empty where it is rmw_zenoh's default (deadline, lifespan and liveliness are)."""

    def value(v: int, default: int) -> str:
        return "" if v == default else str(v)

    rel, dur, hist, dep = (value(v, d) for v, d in zip(
        (reliability, durability, history, depth), _DEFAULT_QOS, strict=True))
    return f"{rel}:{dur}:{hist},{dep}:,:,:,,"


@dataclass(frozen=True)
class RosNode:
    """A ROS 2 node as rmw_zenoh announces it: which session, its id, name and namespace."""

    domain_id: int
    zid: str
    """the Zenoh session's id, as ``str(session.info.zid())``"""
    node_id: int
    name: str
    namespace: str = "/"
    enclave: str = "/"

    def _prefix(self, entity_id: int, kind: str) -> str:
        return "/".join((ADMIN_SPACE, str(validate_domain(self.domain_id)), self.zid,
                         str(self.node_id), str(entity_id), kind, mangle(self.enclave),
                         mangle(self.namespace), mangle(self.name)))

    def token(self) -> str:
        """The node's own liveliness token (``NN``; its entity id is its node id)."""
        return self._prefix(self.node_id, NODE)

    def entity_token(self, entity_id: int, kind: str, topic: str, rtype: RosType,
                     qos: str | None = None) -> str:
        """The token of a publisher (``MP``) or subscription (``MS``) of ``topic``."""
        if kind not in (PUBLISHER, SUBSCRIPTION):
            raise RmwError(f"entity kind {kind!r}: expected {PUBLISHER} or {SUBSCRIPTION}")
        return "/".join((self._prefix(entity_id, kind), mangle(topic), rtype.dds_name,
                         rtype.type_hash, qos_chunk() if qos is None else qos))


def gid_of(token: str) -> bytes:
    """A 16-byte GID for the entity of ``token``.

    rmw_zenoh takes XXH3-128 of the token; only uniqueness matters to a receiver (it compares
    GIDs, never recomputes them), so a BLAKE2b digest of the token serves as well."""
    return hashlib.blake2b(token.encode(), digest_size=GID_SIZE).digest()


@dataclass(frozen=True)
class Attachment:
    """What rmw_zenoh attaches to every sample: who sent it, when, and its rank."""

    sequence_number: int
    source_timestamp_ns: int
    gid: bytes

    def encode(self) -> bytes:
        if len(self.gid) != GID_SIZE:
            raise RmwError(f"a GID has {GID_SIZE} bytes, not {len(self.gid)}")
        return _ATTACHMENT.pack(self.sequence_number, self.source_timestamp_ns,
                                GID_SIZE) + self.gid

    @classmethod
    def decode(cls, data: bytes) -> Attachment:
        if len(data) != _ATTACHMENT.size + GID_SIZE or data[_ATTACHMENT.size - 1] != GID_SIZE:
            raise RmwError(f"not an rmw_zenoh attachment: {len(data)} bytes {data[:20].hex()}")
        seq, ts, _ = _ATTACHMENT.unpack_from(data)
        return cls(seq, ts, bytes(data[_ATTACHMENT.size:]))
