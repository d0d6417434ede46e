"""The event hub behind ``GET /api/v1/events``: numbered events, a bounded replay buffer and
one bounded queue per client.

Producers (the bus's callback threads, the robot poller) call `EventHub.publish`, which never
blocks: it numbers the event, keeps it in a ring buffer of the last ``buffer_size`` events and
appends it to every subscriber's queue. A subscriber whose queue is full (a client that reads
slower than events come) is cut off: its stream ends, the browser reconnects with
``Last-Event-ID`` and is served from the ring buffer, so a slow client costs the gateway one
queue of memory and never slows the others (the SSE reconnection model, as Mercure and
nginx-push-stream do it).

Ids are integers that only grow. They start from the wall clock in milliseconds at start-up,
so the ids of a restarted gateway are above those of its predecessor: a client whose
``Last-Event-ID`` the buffer cannot continue (too old, or from an earlier run) gets a
``resync`` event first, telling it to fetch the state afresh.

When the gateway stops, `EventHub.close` ends every stream: each client is sent what it still
had queued, then `SHUTDOWN_EVENT`, and its response completes, so the server is not held
open by streams that would otherwise never end (a browser reconnects by itself, to whichever
gateway answers next).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time
from collections import deque
from dataclasses import dataclass

log = logging.getLogger(__name__)

BUFFER_SIZE = 1024  #: events kept for clients that reconnect
CLIENT_QUEUE_SIZE = 256  #: events a client may lag behind before it is cut off

#: the last thing a stream sends when the gateway stops; without an ``id:`` so that a client's
#: Last-Event-ID stays that of the last real event
SHUTDOWN_EVENT = b'event: shutdown\ndata: {"reason": "the gateway is stopping"}\n\n'


@dataclass(frozen=True)
class Event:
    id: int
    kind: str  #: the SSE ``event:`` field ("goal", "robot", "resync")
    data: str  #: JSON, one line

    def encode(self) -> bytes:
        return f"id: {self.id}\nevent: {self.kind}\ndata: {self.data}\n\n".encode()


class ClientTooSlow(Exception):
    """The client's queue overflowed: end its stream (it resumes from the buffer)."""


class HubClosed(Exception):
    """The hub was closed (the gateway is stopping): end the stream with SHUTDOWN_EVENT."""


class Subscription:
    """One client's queue; filled by the hub's producers, drained by the client's stream."""

    def __init__(self, loop: asyncio.AbstractEventLoop, max_queue: int) -> None:
        self._loop = loop
        self._max = max_queue
        self._items: deque[Event] = deque()
        self._lock = threading.Lock()
        self._wake = asyncio.Event()
        self._signalled = False
        self._backlog = 0  #: replayed events not yet taken, allowed on top of the queue
        self.overflowed = False
        self.closed = False
        self.resync: Event | None = None  #: sent first when the backlog could not be replayed

    def _push(self, event: Event) -> None:
        """Called by producer threads; never blocks."""
        with self._lock:
            if self.overflowed:
                return
            if len(self._items) >= self._max + self._backlog:
                self.overflowed = True
                self._items.clear()
            else:
                self._items.append(event)
            if self._signalled:
                return
            self._signalled = True
        with contextlib.suppress(RuntimeError):  # the client's loop is gone (server stopping)
            self._loop.call_soon_threadsafe(self._wake.set)

    def _close(self) -> None:
        """Called once by `EventHub.close`, from any thread."""
        with self._lock:
            self.closed = True
            self._signalled = True
        with contextlib.suppress(RuntimeError):
            self._loop.call_soon_threadsafe(self._wake.set)

    def _extend(self, events: list[Event]) -> None:
        with self._lock:
            self._items.extend(events)
            self._backlog = len(events)

    async def next_batch(self, timeout_s: float) -> list[Event]:
        """The events queued so far, waiting up to ``timeout_s`` for one; [] on timeout.
        Raises ClientTooSlow once the queue has overflowed, HubClosed once the hub is closed
        and what was queued before has been taken."""
        with self._lock:
            if not self._items and not self.overflowed and not self.closed:
                self._wake.clear()
                self._signalled = False
                wait = True
            else:
                wait = False
        if wait:
            try:
                await asyncio.wait_for(self._wake.wait(), timeout_s)
            except TimeoutError:
                return []
        with self._lock:
            if self.overflowed:
                raise ClientTooSlow
            if self.closed and not self._items:
                raise HubClosed
            batch = list(self._items)
            self._items.clear()
            self._backlog = 0
            return batch


class EventHub:
    """Numbered events, a replay buffer, bounded per-client queues (see the module doc)."""

    def __init__(self, buffer_size: int = BUFFER_SIZE,
                 client_queue_size: int = CLIENT_QUEUE_SIZE,
                 first_id: int | None = None) -> None:
        self._lock = threading.Lock()
        self._buffer: deque[Event] = deque(maxlen=buffer_size)
        self._subs: set[Subscription] = set()
        self._client_queue_size = client_queue_size
        self._next_id = int(time.time() * 1000) if first_id is None else first_id
        self.published = 0
        self.dropped_clients = 0
        self._closed = False
        self._idle = threading.Condition(self._lock)

    @property
    def last_id(self) -> int:
        with self._lock:
            return self._next_id - 1

    def subscribers(self) -> int:
        with self._lock:
            return len(self._subs)

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Block until some client is subscribed (the robot poller idles without one)."""
        with self._idle:
            return self._idle.wait_for(lambda: bool(self._subs), timeout_s)

    def publish(self, kind: str, data: str) -> Event:
        """Number, keep and fan out one event; never blocks on a client.

        The fan-out happens under the hub's lock (a push only appends to a deque): numbered
        under the lock but pushed after it, two producer threads (the bus's goal callback and
        the robot poller) could queue event n + 1 before n, and a client would see ids go
        backwards."""
        with self._lock:
            event = Event(self._next_id, kind, data)
            self._next_id += 1
            self._buffer.append(event)
            self.published += 1
            for sub in self._subs:
                sub._push(event)
            slow = [sub for sub in self._subs if sub.overflowed]
        for sub in slow:
            self._drop(sub)
        return event

    def _drop(self, sub: Subscription) -> None:
        with self._lock:
            if sub in self._subs:
                self._subs.discard(sub)
                self.dropped_clients += 1
                log.info("an event stream client fell %d events behind: cut off",
                         self._client_queue_size)

    def subscribe(self, loop: asyncio.AbstractEventLoop,
                  last_event_id: int | None = None) -> Subscription:
        """A new client's queue, holding what it missed after ``last_event_id`` (if the
        buffer still has all of it; else ``resync`` is set and nothing is replayed)."""
        sub = Subscription(loop, self._client_queue_size)
        with self._lock:
            if last_event_id is not None:
                oldest = self._buffer[0].id if self._buffer else self._next_id
                if oldest - 1 <= last_event_id < self._next_id:
                    sub._extend([e for e in self._buffer if e.id > last_event_id])
                else:
                    why = ("older than the replay buffer" if last_event_id < oldest
                           else "not from this gateway run")
                    sub.resync = Event(self._next_id - 1, "resync",
                                       f'{{"last_event_id": {last_event_id}, '
                                       f'"reason": "{why}"}}')
            self._subs.add(sub)
            self._idle.notify_all()
            if self._closed:
                sub._close()
        return sub

    def close(self) -> None:
        """End every stream, now and for clients that subscribe after (see the module doc)."""
        with self._lock:
            self._closed = True
            for sub in self._subs:
                sub._close()

    def unsubscribe(self, sub: Subscription) -> None:
        with self._lock:
            self._subs.discard(sub)


def parse_event_id(raw: str | None) -> int | None:
    """A ``Last-Event-ID`` as sent back by a client; None when absent or not ours."""
    if raw is None:
        return None
    raw = raw.strip()
    if not raw.isascii() or not raw.isdigit() or len(raw) > 19:
        return None
    return int(raw)
