"""Putting a recording back on the bus (``stereonav replay FILE.mcap [--speed X]``).

Reads a recording with the ``mcap`` library alone: the bus channels (message encoding
``msgpack``, see :mod:`services.viz.recording`). Before the first message it declares a
queryable for every recorded reply (the planner's map, the models the view asked for), which
answers the recorded payload, so the viz service and the dashboard work without the planner
and without any simulation service. Then it puts every recorded publication on its key, in
log-time order, paced by the log times divided by ``speed``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import zenoh
from mcap.exceptions import McapError
from mcap.reader import make_reader

from services.viz.format import KIND_PUT, KIND_REPLY, MESSAGE_ENCODING, is_bus_topic

log = logging.getLogger(__name__)


class RecordingError(ValueError):
    """A file that is not a readable stereonav recording."""


@dataclass(frozen=True)
class RecordedMessage:
    topic: str
    kind: str
    type: str
    log_time_ns: int
    data: bytes


def read_bus_messages(path: str | Path) -> Iterator[RecordedMessage]:
    """The recorded bus messages of an MCAP file, in log-time order; RecordingError."""
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            for _schema, channel, message in reader.iter_messages(log_time_order=True):
                if channel.message_encoding != MESSAGE_ENCODING or not is_bus_topic(
                        channel.topic):
                    continue
                yield RecordedMessage(channel.topic,
                                      channel.metadata.get("stereonav.kind", KIND_PUT),
                                      channel.metadata.get("stereonav.type", ""),
                                      message.log_time, bytes(message.data))
    except (OSError, McapError, ValueError, EOFError) as e:
        raise RecordingError(f"{path}: not a readable MCAP recording: {e}") from None


@dataclass
class ReplayStats:
    published: int = 0
    replies_served: dict[str, int] = field(default_factory=dict)
    duration_s: float = 0.0


class Replay:
    """A recording on the bus: ``serve_replies`` first, then ``run`` (``close`` at the end)."""

    def __init__(self, session: zenoh.Session, path: str | Path, *, speed: float = 1.0) -> None:
        if not speed > 0.0:
            raise ValueError(f"replay speed {speed}: expected > 0")
        self.session, self.path, self.speed = session, Path(path), speed
        self.stats = ReplayStats()
        self._queryables: list[zenoh.Queryable] = []
        self._lock = threading.Lock()

    def serve_replies(self) -> int:
        """Declare a queryable per recorded reply key (answering its last recorded payload)."""
        replies: dict[str, bytes] = {}
        for m in read_bus_messages(self.path):
            if m.kind == KIND_REPLY:
                replies[m.topic] = m.data
        for key, data in replies.items():
            self._queryables.append(self.session.declare_queryable(
                key, partial(self._answer, key=key, data=data)))
        log.info("replay answers %d recorded queries", len(replies))
        return len(replies)

    def _answer(self, query: zenoh.Query, key: str, data: bytes) -> None:
        query.reply(key, data)
        with self._lock:
            self.stats.replies_served[key] = self.stats.replies_served.get(key, 0) + 1

    def run(self, stop_event: threading.Event | None = None) -> ReplayStats:
        """Publish the recorded messages paced by their log times; returns the stats."""
        publishers: dict[str, zenoh.Publisher] = {}
        t_wall0 = time.monotonic()
        t_log0: int | None = None
        try:
            for m in read_bus_messages(self.path):
                if m.kind != KIND_PUT:
                    continue
                if t_log0 is None:
                    t_log0 = m.log_time_ns
                due = t_wall0 + (m.log_time_ns - t_log0) / 1e9 / self.speed
                wait = due - time.monotonic()
                if wait > 0:
                    if stop_event is None:
                        time.sleep(wait)
                    elif stop_event.wait(wait):
                        break
                if stop_event is not None and stop_event.is_set():
                    break
                pub = publishers.get(m.topic)
                if pub is None:
                    pub = publishers[m.topic] = self.session.declare_publisher(m.topic)
                pub.put(m.data)
                self.stats.published += 1
        finally:
            for pub in publishers.values():
                pub.undeclare()
        self.stats.duration_s = time.monotonic() - t_wall0
        return self.stats

    def close(self) -> None:
        for q in self._queryables:
            q.undeclare()
        self._queryables.clear()
