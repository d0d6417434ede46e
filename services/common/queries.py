"""Serving queries so that a bad payload never takes a service down, and asking another
service (:class:`QueryServer`, :func:`request`; see :mod:`services.common`)."""

from __future__ import annotations

import logging
import queue
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

import zenoh

from services.common.counters import MessageCounters
from services.common.entry import declare_service_token
from services.common.telemetry import server_metrics
from shared.bus.codec import MAX_PAYLOAD_BYTES, Message, WireError, decode, encode
from shared.bus.schemas import ErrorCode, ErrorReply

log = logging.getLogger(__name__)

class ServiceError(Exception):
    """Raised by a query handler: answered as ``ErrorReply(code, message)``."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"{code}: {message}")
        self.code, self.message = code, message



class StopFlag(Protocol):
    def is_set(self) -> bool: ...
    def wait(self, timeout: float | None = None) -> bool: ...



_M = TypeVar("_M", bound=Message)


def reply_error(query: zenoh.Query, code: str, message: str) -> None:
    """Answer ``query`` with ``ErrorReply`` (as a Zenoh error reply); never raises."""
    try:
        query.reply_err(encode(ErrorReply(code=code, message=message[:1000])))
    except (zenoh.ZError, WireError, ValueError) as e:
        log.warning("could not send an error reply: %s", e)


def decode_or_reject(payload: bytes | None, expected: type[_M] | None, **options: Any
                     ) -> _M | None:
    """The decoded message, or None after logging, counting and (for a query) answering
    ``ErrorReply(bad_request)``. ``expected=None``: the key takes no payload (None is then
    returned either way: use ``counters`` or :func:`accept_payload` to tell). ``options``:
    those of :func:`accept_payload` (``key`` and ``counters`` are required).
    """
    return accept_payload(payload, expected, **options)[1]


def accept_payload(
    payload: bytes | None,
    expected: type[_M] | None,
    *,
    key: str,
    counters: MessageCounters,
    query: zenoh.Query | None = None,
    max_bytes: int = MAX_PAYLOAD_BYTES,
) -> tuple[bool, _M | None]:
    """``(accepted, message)``: the verdict on ``payload`` (see :func:`decode_or_reject`) and
    the message, decoded as ``expected`` (at most ``max_bytes``) on ``key``."""
    try:
        if expected is None:
            if payload:
                raise WireError(f"{key} takes no payload, got {len(payload)} bytes")
            msg = None
        else:
            if payload is None:
                raise WireError(f"{key} needs a {expected.TYPE} payload")
            msg = decode(payload, expected=expected, max_bytes=max_bytes)
    except WireError as e:
        counters.count(key, rejected=True)
        log.warning("rejected a message on %s: %s", key, e)
        if query is not None:
            reply_error(query, ErrorCode.BAD_REQUEST, str(e))
        return False, None
    counters.count(key)
    return True, msg


# --- serving queries ------------------------------------------------------------------------

QueryHandler = Callable[[Any, str], Message]
"""(decoded request or None, the query's key expression) -> the reply message."""


@dataclass(frozen=True)
class _Route:
    key: str
    request: type[Message] | None
    handler: QueryHandler


class QueryServer:
    """Queryables whose queries are served, one at a time, by the thread that calls ``serve``.

    A handler returns the reply message, or raises ``ServiceError(code, message)`` (answered
    as ``ErrorReply``); any other exception is logged and answered as ``handler_error``.
    """

    def __init__(
        self, session: zenoh.Session, *, counters: MessageCounters | None = None,
        queue_size: int = 64, max_payload_bytes: int = MAX_PAYLOAD_BYTES,
    ) -> None:
        self._session = session
        self.counters = counters if counters is not None else MessageCounters()
        self._inbox: queue.Queue[tuple[_Route, zenoh.Query]] = queue.Queue(maxsize=queue_size)
        self._queryables: list[Any] = []
        self._max_bytes = max_payload_bytes

    def add(self, key: str, request: type[Message] | None, handler: QueryHandler) -> None:
        """Declare a queryable on ``key`` taking ``request`` (None: no payload)."""
        route = _Route(key, request, handler)

        def enqueue(query: zenoh.Query) -> None:  # zenoh's thread: never block it
            try:
                self._inbox.put_nowait((route, query))
            except queue.Full:
                with query:
                    reply_error(query, ErrorCode.UNAVAILABLE, f"{key}: service busy")

        self._queryables.append(self._session.declare_queryable(key, enqueue))

    def serve_one(self, timeout_s: float) -> bool:
        """Serve the next query, waiting up to ``timeout_s``; False when none came."""
        try:
            route, query = self._inbox.get(timeout=max(0.0, timeout_s))
        except queue.Empty:
            return False
        with query:
            self._serve(route, query)
        return True

    def serve(
        self, stop_event: StopFlag, *, tick: Callable[[], None] | None = None,
        tick_period_s: float = 0.1, poll_s: float = 0.1,
    ) -> None:
        """Serve until ``stop_event`` is set; call ``tick()`` every ``tick_period_s``."""
        next_tick = time.monotonic() + tick_period_s
        while not stop_event.is_set() and not self._session.is_closed():
            wait = poll_s if tick is None else min(poll_s, next_tick - time.monotonic())
            self.serve_one(wait)
            if tick is not None and time.monotonic() >= next_tick:
                tick()
                next_tick = max(next_tick + tick_period_s, time.monotonic())

    def _serve(self, route: _Route, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else None
        key = str(query.key_expr)
        accepted, msg = accept_payload(
            payload, route.request, key=route.key, counters=self.counters, query=query,
            max_bytes=self._max_bytes,
        )
        if not accepted:
            return
        try:
            reply = route.handler(msg, key)
            data = encode(reply, max_bytes=self._max_bytes)
        except ServiceError as e:
            reply_error(query, e.code, e.message)
            return
        except Exception as e:
            log.exception("handler of %s failed", route.key)
            reply_error(query, ErrorCode.HANDLER_ERROR, f"{type(e).__name__}: {e}")
            return
        try:
            query.reply(route.key if "*" not in route.key else key, data)
        except zenoh.ZError as e:
            log.warning("could not reply on %s: %s", key, e)

    def close(self) -> None:
        for q in self._queryables:
            q.undeclare()
        self._queryables.clear()
        while True:  # queries never started: end them unanswered
            try:
                self._inbox.get_nowait()[1].drop()
            except queue.Empty:
                break


@contextmanager
def serving(session: zenoh.Session, server: QueryServer, name: str, instance: str
            ) -> Iterator[None]:
    """The readiness token of ``name``/``instance`` for the ``with`` block: declared on entry
    (so enter once every queryable of ``server`` is up); on exit the token goes, the server
    closes and its counters are logged. Meanwhile the counters are published every second
    (``services.common.telemetry``: the gateway's /metrics)."""
    token = declare_service_token(session, name, instance)
    metrics = server_metrics(session, name, instance, server.counters)
    try:
        yield
    finally:
        metrics.close()
        token.undeclare()
        server.close()
        log.info("%s stopped, counters %s", name, server.counters.snapshot())


# --- asking another service -----------------------------------------------------------------


def request(
    session: zenoh.Session,
    key: str,
    message: Message | None,
    expected: type[_M],
    *,
    timeout_s: float = 5.0,
    max_bytes: int = MAX_PAYLOAD_BYTES,
) -> _M:
    """Query ``key`` and return its one reply as ``expected``.

    Raises ``ServiceError``: the service's ``ErrorReply`` (whether sent as an error or a normal
    reply), ``timeout`` when nothing answered, ``bad_reply`` when the reply did not decode.
    """
    payload = encode(message, max_bytes=max_bytes) if message is not None else None
    for reply in session.get(key, payload=payload, timeout=timeout_s):
        result = reply.result  # a Sample, or the ReplyError of a query answered with reply_err
        if isinstance(result, zenoh.Sample):
            data = result.payload.to_bytes()
            try:
                got = decode(data, expected=(expected, ErrorReply), max_bytes=max_bytes)
            except WireError as e:
                raise ServiceError("bad_reply", f"{key}: {e}") from None
        else:
            try:
                got = decode(result.payload.to_bytes(), expected=ErrorReply)
            except WireError as e:
                raise ServiceError("bad_reply", f"{key}: error reply: {e}") from None
        if isinstance(got, ErrorReply):
            raise ServiceError(got.code, got.message)
        return got  # type: ignore[return-value]
    raise ServiceError(ErrorCode.TIMEOUT, f"no reply on {key} within {timeout_s} s")
