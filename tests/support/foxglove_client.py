"""A minimal Foxglove WebSocket client for the tests (the `websockets` package, in a thread).

It speaks the Foxglove WebSocket protocol: JSON control messages (``serverInfo``,
``advertise``, ``subscribe``) and binary message data (opcode 1, uint32 subscription id,
uint64 log time in ns, then the payload). The installed SDK's server negotiates the
subprotocol ``foxglove.sdk.v1``, the successor of ``foxglove.websocket.v1``; the client
offers both, as the Foxglove app does.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import struct
import threading
from collections.abc import Callable
from typing import Any

import websockets

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
WAIT_S = 30.0


class FoxgloveClient:
    """Connects to ``ws://host:port``; collects what the server sends. Thread-safe reads."""

    def __init__(self, port: int, host: str = "127.0.0.1") -> None:
        self.url = f"ws://{host}:{port}"
        self.cond = threading.Condition()
        self.server_info: dict[str, Any] | None = None
        self.subprotocol: str | None = None
        self.closed: str | None = None
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> advertised channel
        self.messages: dict[str, list[tuple[int, bytes]]] = {}  # topic -> (log time, data)
        self._subs: dict[int, str] = {}
        self._next_sub = 1
        self._loop = asyncio.new_event_loop()
        self._ws: Any = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self._loop.run_until_complete(self._main())
        except BaseException as e:  # surfaced by wait()
            with self.cond:
                self._error = e
                self.cond.notify_all()

    async def _main(self) -> None:
        async with websockets.connect(self.url, subprotocols=SUBPROTOCOLS, proxy=None,
                                      max_size=None, close_timeout=2) as ws:
            self._ws = ws
            with self.cond:
                self.subprotocol = ws.subprotocol
            async for frame in ws:
                with self.cond:
                    self._on_frame(frame)
                    self.cond.notify_all()
            with self.cond:
                self.closed = f"closed by the server: {ws.close_code} {ws.close_reason}"
                self.cond.notify_all()

    def _on_frame(self, frame: str | bytes) -> None:
        if isinstance(frame, bytes):
            if frame[0] == 1:
                sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                topic = self._subs.get(sub_id)
                if topic is not None:
                    self.messages.setdefault(topic, []).append((log_time, frame[13:]))
            return
        msg = json.loads(frame)
        if msg.get("op") == "serverInfo":
            self.server_info = msg
        elif msg.get("op") == "advertise":
            for ch in msg["channels"]:
                self.channels[ch["topic"]] = ch

    def wait(self, predicate: Callable[[FoxgloveClient], bool], timeout_s: float = WAIT_S,
             what: str | Callable[[], str] = "") -> None:
        with self.cond:
            ok = self.cond.wait_for(lambda: self._error is not None or predicate(self), timeout_s)
            if self._error is not None:
                raise AssertionError(f"websocket client failed: {self._error!r}")
            assert ok, (f"timed out waiting for {what() if callable(what) else what}"
                        + (f" ({self.closed})" if self.closed else ""))

    def subscribe(self, *topics: str) -> None:
        subs = []
        with self.cond:
            for topic in topics:
                sub_id, self._next_sub = self._next_sub, self._next_sub + 1
                self._subs[sub_id] = topic
                subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        msg = json.dumps({"op": "subscribe", "subscriptions": subs})
        asyncio.run_coroutine_threadsafe(self._ws.send(msg), self._loop).result(WAIT_S)

    def counts(self) -> dict[str, int]:
        with self.cond:
            return {t: len(m) for t, m in self.messages.items()}

    def received(self, topic: str) -> list[tuple[int, bytes]]:
        with self.cond:
            return list(self.messages.get(topic, []))

    def close(self) -> None:
        if self._ws is not None and self._thread.is_alive():
            done = asyncio.run_coroutine_threadsafe(self._ws.close(), self._loop)
            # a server that went first: the thread ends with the socket all the same
            with contextlib.suppress(Exception):
                done.result(WAIT_S)
        self._thread.join(WAIT_S)
