"""One ROS 2 node on rmw_zenoh's keys: its publishers, tokens and attachments (DESIGN §13).

:class:`RosNodeSession` declares the node's liveliness token on a Zenoh session and, on
demand, a publisher per topic (``MP`` token, attachments with a sequence number, the source
time and the publisher's GID) or a subscription token (``MS``) for a topic the bridge listens
to. Everything it declares goes when it is closed.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from shared.bus import rmw_zenoh as rmw
from shared.bus.ros2_messages import RosDecodeError, deserialize, ros_type, serialize

log = logging.getLogger(__name__)


@dataclass
class RosPublisher:
    """A ROS 2 publisher of one topic: a Zenoh publisher on its key and its token."""

    topic: str
    msgtype: str
    publisher: Any
    token: Any
    gid: bytes
    _seq: itertools.count = field(default_factory=lambda: itertools.count(1))
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def publish(self, msg: Any) -> None:
        if msg.__msgtype__ != self.msgtype:
            raise TypeError(f"{self.topic} carries {self.msgtype}, not {msg.__msgtype__}")
        payload = serialize(msg)
        with self._lock:  # sequence numbers go out in order
            att = rmw.Attachment(next(self._seq), time.time_ns(), self.gid)
            self.publisher.put(payload, attachment=att.encode())

    def close(self) -> None:
        self.token.undeclare()
        self.publisher.undeclare()


class RosNodeSession:
    """The node ``name`` of ``domain_id`` on ``session``; publishers and subscription tokens
    are declared once per topic."""

    def __init__(self, session: zenoh.Session, domain_id: int, name: str) -> None:
        self.session = session
        self.node = rmw.RosNode(rmw.validate_domain(domain_id), str(session.info.zid()),
                                node_id=0, name=name)
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._publishers: dict[str, RosPublisher] = {}
        self._subscriptions: dict[str, Any] = {}
        self._token = session.liveliness().declare_token(self.node.token())

    @property
    def domain_id(self) -> int:
        return self.node.domain_id

    def publisher(self, topic: str, msgtype: str) -> RosPublisher:
        """The publisher of ``topic`` (declared on first use, with its token)."""
        with self._lock:
            pub = self._publishers.get(topic)
            if pub is None:
                rtype = ros_type(msgtype)
                token = self.node.entity_token(next(self._ids), rmw.PUBLISHER, topic, rtype)
                pub = RosPublisher(
                    topic, msgtype,
                    self.session.declare_publisher(rmw.topic_key(self.domain_id, topic, rtype)),
                    self.session.liveliness().declare_token(token), rmw.gid_of(token))
                self._publishers[topic] = pub
                log.info("publishing %s on %s", msgtype, topic)
            elif pub.msgtype != msgtype:
                raise TypeError(f"{topic} carries {pub.msgtype}, not {msgtype}")
            return pub

    def announce_subscription(self, topic: str, msgtype: str) -> None:
        """Declare the ``MS`` token of ``topic`` (the Zenoh subscriber is the caller's)."""
        with self._lock:
            if topic not in self._subscriptions:
                token = self.node.entity_token(next(self._ids), rmw.SUBSCRIPTION, topic,
                                               ros_type(msgtype))
                self._subscriptions[topic] = self.session.liveliness().declare_token(token)

    def close(self) -> None:
        with self._lock:
            for pub in self._publishers.values():
                pub.close()
            for token in self._subscriptions.values():
                token.undeclare()
            self._publishers.clear()
            self._subscriptions.clear()
            self._token.undeclare()


def read_message(key: str, payload: bytes, msgtype: str, what: str,
                 reject: Callable[..., None]) -> tuple[str, Any] | None:
    """(topic, message) of a sample on rmw_zenoh key ``key`` that must carry ``msgtype``;
    None, passed to ``reject(reason, where, message, *args)``, for a key that is not a topic
    key, another type on the topic, or CDR that does not decode. ``what``: the message in
    the logs ("a goal pose")."""
    expected = ros_type(msgtype)
    try:
        _, topic, type_name, type_hash = rmw.parse_topic_key(key)
    except rmw.RmwError as e:
        reject("key", key, f"dropping {what} on %s: %s", e)
        return None
    if (type_name, type_hash) != (expected.dds_name, expected.type_hash):
        reject("type", topic, "dropping a message on %s: %s %s is not %s %s", type_name,
               type_hash, expected.dds_name, expected.type_hash)
        return None
    try:
        return topic, deserialize(payload, msgtype)
    except RosDecodeError as e:
        reject("cdr", topic, f"dropping {what} on %s: %s", e)
        return None
